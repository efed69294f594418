#pragma once
// Option groups that share a tool section without declaring each other's keys: `segment crop`
// owns `segment.crop.*` while the stem/leaf stage owns the rest of `segment`, and `simulate tof`
// owns `simulate.tof.*`. A config file or --set key outside the group's prefix is left to its
// owner (ignored here); a key inside it must be declared, as everywhere else.

#include <string>
#include <vector>

#include "phenopod/core/config.h"

namespace phenopod {

// Applies `<section>.<prefix>` of the YAML file (if any) and the overrides whose key starts with
// `<section>.<prefix>.` or `<prefix>.` to `set`.
void ApplyConfigSubtree(OptionSet& set, const std::string& prefix, const std::string& config_file,
                        const std::vector<std::string>& overrides);

template <class Options>
Options LoadOptionsSubtree(const std::string& prefix, const std::string& config_file,
                           const std::vector<std::string>& overrides) {
  Options options;
  OptionSet set(Options::kSection);
  options.Declare(set);
  ApplyConfigSubtree(set, prefix, config_file, overrides);
  options.Check();
  return options;
}

}  // namespace phenopod
