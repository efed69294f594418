#include "phenopod/core/config_subtree.h"

#include <yaml-cpp/yaml.h>

#include <fstream>
#include <sstream>

namespace phenopod {

void ApplyConfigSubtree(OptionSet& set, const std::string& prefix, const std::string& config_file,
                        const std::vector<std::string>& overrides) {
  const std::string& section = set.section();
  if (!config_file.empty()) {
    std::ifstream in(config_file);
    if (!in) throw UsageError(config_file + ": cannot open the config file");
    std::stringstream text;
    text << in.rdbuf();
    YAML::Node root;
    try {
      root = YAML::Load(text.str());
    } catch (const YAML::Exception& e) {
      throw UsageError(config_file + ": line " + std::to_string(e.mark.line + 1) + ": invalid YAML: " + e.msg);
    }
    if (root && !root.IsNull()) {
      if (!root.IsMap()) throw UsageError(config_file + ": expected a mapping of tool sections");
      const YAML::Node tool = root[section];
      if (tool && tool.IsMap() && tool[prefix]) {
        YAML::Node sub;
        sub[section][prefix] = tool[prefix];
        ApplyConfigText(set, YAML::Dump(sub), config_file);
      }
    }
  }
  const std::string full = section + "." + prefix + ".", bare = prefix + ".";
  for (const auto& assignment : overrides) {
    if (assignment.rfind(full, 0) == 0 || assignment.rfind(bare, 0) == 0) set.SetOverride(assignment);
  }
}

}  // namespace phenopod
