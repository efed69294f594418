#include "phenopod/core/config.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <sstream>

namespace phenopod {

Rule<std::string> NonEmpty() {
  return {[](const std::string& v) { return !v.empty(); }, "must not be empty"};
}

const std::vector<std::string>& KnownConfigSections() {
  static const std::vector<std::string> kSections = {"reconstruct", "segment", "phenotype",
                                                     "simulate", "workflow"};
  return kSections;
}

const std::vector<std::string>& KnownConfigSubsections() {
  // Each is owned by its own option set (phenotype stem-width, segment crop, segment leaves,
  // simulate tof), loaded with LoadOptionsSubtree; the section's main set leaves them alone.
  static const std::vector<std::string> kSubsections = {"phenotype.stem_width", "segment.crop",
                                                        "segment.leaves", "simulate.tof"};
  return kSubsections;
}

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

namespace {

std::string FormatDouble(double v) {
  std::ostringstream s;
  s << std::setprecision(10) << v;
  return s.str();
}

std::string YamlScalarText(const YAML::Node& node, const std::string& full_key,
                           const std::string& file) {
  if (!node.IsScalar())
    throw UsageError(file + ": config key '" + full_key + "' must be a single value, found a " +
                     (node.IsMap() ? "map" : node.IsSequence() ? "list" : "null"));
  return node.Scalar();
}

// Flattens nested maps into dotted keys; lists and scalars are leaves.
void Flatten(const YAML::Node& node, const std::string& prefix,
             std::vector<std::pair<std::string, YAML::Node>>* out) {
  if (node.IsMap()) {
    for (const auto& item : node) {
      const std::string key = item.first.as<std::string>();
      Flatten(item.second, prefix.empty() ? key : prefix + "." + key, out);
    }
    return;
  }
  out->emplace_back(prefix, node);
}

std::string NearestOf(const std::string& unknown, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_distance = std::string::npos;
  for (const auto& c : candidates) {
    const size_t d = EditDistance(unknown, c);
    if (d < best_distance) {
      best_distance = d;
      best = c;
    }
  }
  // Close means at most a third of the longer name differs: typos, not unrelated keys.
  if (best.empty() || best_distance > std::max<size_t>(2, std::max(best.size(), unknown.size()) / 3))
    return "";
  return "did you mean '" + best + "'?";
}

}  // namespace

void OptionSet::AddEntry(OptionEntry entry) {
  for (const auto& e : entries_)
    if (e.key == entry.key) throw InternalError("config key '" + FullKey(e) + "' declared twice");
  if (!entry.set_from_yaml) {
    auto from_text = entry.set_from_text;
    const std::string full = section_ + "." + entry.key;
    entry.set_from_yaml = [from_text, full](const YAML::Node& node) {
      from_text(YamlScalarText(node, full, "config"));
    };
  }
  entries_.push_back(std::move(entry));
}

void OptionSet::Add(const std::string& key, int* field, const std::string& help, Rule<int> rule) {
  OptionEntry e;
  e.key = key;
  e.help = help;
  e.type_name = "int";
  e.rule_text = rule.text;
  const std::string full = section_ + "." + key;
  e.set_from_text = [field, full](const std::string& text) {
    char* end = nullptr;
    errno = 0;
    const long v = std::strtol(text.c_str(), &end, 10);
    if (text.empty() || *end != '\0' || errno != 0 || v < INT32_MIN || v > INT32_MAX)
      throw UsageError("config key '" + full + "' = '" + text + "': expected an integer");
    *field = static_cast<int>(v);
  };
  e.value_text = [field]() { return std::to_string(*field); };
  e.value_json = [field]() { return Json(*field); };
  e.valid = [field, rule]() { return rule.ok(*field); };
  AddEntry(std::move(e));
}

void OptionSet::Add(const std::string& key, double* field, const std::string& help,
                    Rule<double> rule) {
  OptionEntry e;
  e.key = key;
  e.help = help;
  e.type_name = "float";
  e.rule_text = rule.text;
  const std::string full = section_ + "." + key;
  e.set_from_text = [field, full](const std::string& text) {
    char* end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0' || !std::isfinite(v))
      throw UsageError("config key '" + full + "' = '" + text + "': expected a finite number");
    *field = v;
  };
  e.value_text = [field]() { return FormatDouble(*field); };
  e.value_json = [field]() { return Json(*field); };
  e.valid = [field, rule]() { return std::isfinite(*field) && rule.ok(*field); };
  AddEntry(std::move(e));
}

void OptionSet::Add(const std::string& key, bool* field, const std::string& help) {
  OptionEntry e;
  e.key = key;
  e.help = help;
  e.type_name = "bool";
  const std::string full = section_ + "." + key;
  e.set_from_text = [field, full](const std::string& text) {
    std::string lower = text;
    std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
    if (lower == "true" || lower == "yes" || lower == "on" || lower == "1") *field = true;
    else if (lower == "false" || lower == "no" || lower == "off" || lower == "0") *field = false;
    else throw UsageError("config key '" + full + "' = '" + text + "': expected true or false");
  };
  e.value_text = [field]() { return std::string(*field ? "true" : "false"); };
  e.value_json = [field]() { return Json(*field); };
  e.valid = []() { return true; };
  AddEntry(std::move(e));
}

void OptionSet::Add(const std::string& key, std::string* field, const std::string& help,
                    Rule<std::string> rule) {
  OptionEntry e;
  e.key = key;
  e.help = help;
  e.type_name = "string";
  e.rule_text = rule.text;
  e.set_from_text = [field](const std::string& text) { *field = text; };
  e.value_text = [field]() { return *field; };
  e.value_json = [field]() { return Json(*field); };
  e.valid = [field, rule]() { return rule.ok(*field); };
  AddEntry(std::move(e));
}

const OptionEntry* OptionSet::Find(const std::string& key) const {
  for (const auto& e : entries_)
    if (e.key == key) return &e;
  return nullptr;
}

std::string OptionSet::Suggest(const std::string& unknown) const {
  std::vector<std::string> keys;
  for (const auto& e : entries_) keys.push_back(FullKey(e));
  std::string full = unknown.rfind(section_ + ".", 0) == 0 ? unknown : section_ + "." + unknown;
  return NearestOf(full, keys);
}

void OptionSet::SetOverride(const std::string& assignment) {
  const size_t eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw UsageError("--set '" + assignment + "': expected KEY=VALUE, e.g. --set " +
                     (entries_.empty() ? section_ + ".key" : FullKey(entries_.front())) + "=" +
                     (entries_.empty() ? "value" : entries_.front().value_text()));
  std::string key = assignment.substr(0, eq);
  const std::string value = assignment.substr(eq + 1);
  if (key.rfind(section_ + ".", 0) == 0) key = key.substr(section_.size() + 1);
  const OptionEntry* e = Find(key);
  if (e == nullptr) {
    const std::string hint = Suggest(key);
    throw UsageError("--set: unknown config key '" + section_ + "." + key + "'" +
                     (hint.empty() ? "" : "; " + hint) + " (" + section_ + " --help lists them)");
  }
  e->set_from_text(value);
}

void OptionSet::ApplyYaml(const YAML::Node& section_node, const std::string& file) {
  if (!section_node || section_node.IsNull()) return;
  if (!section_node.IsMap())
    throw UsageError(file + ": section '" + section_ + "' must be a map of keys");
  std::vector<std::pair<std::string, YAML::Node>> leaves;
  Flatten(section_node, "", &leaves);
  for (const auto& [key, node] : leaves) {
    const OptionEntry* e = Find(key);
    // A subsection another option set owns (phenotype.stem_width inside phenotype) is its business.
    const std::string full = section_ + "." + key;
    const auto& subsections = KnownConfigSubsections();
    if (e == nullptr && std::any_of(subsections.begin(), subsections.end(), [&](const std::string& sub) {
          return sub != section_ && full.rfind(sub + ".", 0) == 0;
        }))
      continue;
    if (e == nullptr) {
      const std::string hint = Suggest(key);
      throw UsageError(file + ": unknown config key '" + section_ + "." + key + "'" +
                       (hint.empty() ? "" : "; " + hint));
    }
    try {
      e->set_from_text(YamlScalarText(node, section_ + "." + key, file));
    } catch (const UsageError& error) {
      throw UsageError(file + ": " + error.what());
    }
  }
}

void OptionSet::Check() const {
  for (const auto& e : entries_) {
    if (!e.valid())
      throw UsageError("config key '" + FullKey(e) + "' = " +
                       (e.type_name == "string" ? "'" + e.value_text() + "'" : e.value_text()) + ": " +
                       (e.rule_text.empty() ? "invalid value" : e.rule_text));
  }
  for (const auto& constraint : constraints_) {
    const std::string why = constraint();
    if (!why.empty()) throw UsageError(why);
  }
}

Json OptionSet::ToJson() const {
  Json out = Json::object();
  for (const auto& e : entries_) {
    Json* node = &out;
    std::string rest = e.key;
    size_t dot;
    while ((dot = rest.find('.')) != std::string::npos) {
      node = &(*node)[rest.substr(0, dot)];
      rest = rest.substr(dot + 1);
    }
    (*node)[rest] = e.value_json();
  }
  return out;
}

std::string OptionSet::Help() const {
  size_t width = 0;
  for (const auto& e : entries_) width = std::max(width, FullKey(e).size() + 3 + e.value_text().size());
  std::ostringstream s;
  for (const auto& e : entries_) {
    const std::string left = FullKey(e) + " = " + e.value_text();
    s << "  " << left << std::string(width - left.size() + 2, ' ') << e.help;
    if (!e.rule_text.empty()) s << " (" << e.rule_text << ")";
    s << "\n";
  }
  return s.str();
}

namespace {

// Applies the set's section of a parsed config document; `name` names it in messages.
void ApplyConfigRoot(OptionSet& set, const YAML::Node& root, const std::string& name) {
  if (!root || root.IsNull()) return;
  if (!root.IsMap()) throw UsageError(name + ": expected a map of sections (" + set.section() + ": ...)");
  for (const auto& item : root) {
    const std::string section = item.first.as<std::string>();
    const auto& known = KnownConfigSections();
    if (std::find(known.begin(), known.end(), section) == known.end()) {
      const std::string hint = NearestOf(section, known);
      throw UsageError(name + ": unknown config section '" + section + "'" + (hint.empty() ? "" : "; " + hint));
    }
  }
  // A dotted section ("phenotype.stem_width") is a subsection: walk down to it. reset(), not
  // operator=, which in yaml-cpp would assign into the tree.
  YAML::Node node;
  node.reset(root);
  std::stringstream parts(set.section());
  for (std::string part; std::getline(parts, part, '.');) {
    if (!node.IsMap()) return;
    const YAML::Node child = static_cast<const YAML::Node&>(node)[part];
    if (!child) return;
    node.reset(child);
  }
  set.ApplyYaml(node, name);
}

YAML::Node ParseYaml(const std::string& text, const std::string& name) {
  try {
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw UsageError(name + ": line " + std::to_string(e.mark.line + 1) + ": invalid YAML: " + e.msg);
  }
}

}  // namespace

void ApplyConfigText(OptionSet& set, const std::string& yaml_text, const std::string& name) {
  ApplyConfigRoot(set, ParseYaml(yaml_text, name), name);
}

void ApplyConfig(OptionSet& set, const std::string& config_file,
                 const std::vector<std::string>& overrides) {
  if (!config_file.empty()) {
    std::ifstream in(config_file);
    if (!in) throw UsageError(config_file + ": cannot open the config file");
    std::stringstream text;
    text << in.rdbuf();
    ApplyConfigText(set, text.str(), config_file);
  }
  for (const auto& assignment : overrides) set.SetOverride(assignment);
}

}  // namespace phenopod
