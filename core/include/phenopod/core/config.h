#pragma once
// Options, declared once. An options struct holds its fields with their defaults and one
// Declare(OptionSet&) method; from that single declaration come the YAML key, the --set override,
// the help line with the real default, the JSON dump for provenance, and Check()'s messages:
//
//   struct FeatureOptions {
//     int k_normals = 15;  // neighbours for PCA normals
//     void Declare(OptionSet& s) {
//       s.Add("features.k_normals", &k_normals, "neighbours for PCA normals", AtLeast(3));
//     }
//     void Check() const { CheckDeclared(*this); }
//   };
//
// Config files are YAML with one top-level section per tool (`reconstruct:`, `segment:`, ...).
// A stage reads only its own section, so its config hash changes only when its own settings do.

#include <functional>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "phenopod/core/error.h"
#include "phenopod/core/json_io.h"

namespace YAML {
class Node;
}

namespace phenopod {

// A validity rule: a predicate and the phrase a message quotes ("must be >= 1").
template <class T>
struct Rule {
  std::function<bool(const T&)> ok;
  std::string text;
};

template <class T>
Rule<T> AnyValue() {
  return {[](const T&) { return true; }, ""};
}
template <class T>
Rule<T> AtLeast(T lo) {
  std::ostringstream s;
  s << "must be >= " << lo;
  return {[lo](const T& v) { return v >= lo; }, s.str()};
}
template <class T>
Rule<T> GreaterThan(T lo) {
  std::ostringstream s;
  s << "must be > " << lo;
  return {[lo](const T& v) { return v > lo; }, s.str()};
}
template <class T>
Rule<T> InRange(T lo, T hi) {
  std::ostringstream s;
  s << "must be in [" << lo << ", " << hi << "]";
  return {[lo, hi](const T& v) { return v >= lo && v <= hi; }, s.str()};
}
Rule<std::string> NonEmpty();

// One declared option, type-erased.
struct OptionEntry {
  std::string key;           // dotted, inside the section: "features.k_normals"
  std::string help;          // one line
  std::string type_name;     // "int", "float", "bool", "string", "one of a|b"
  std::string rule_text;     // "" when any value is valid
  std::function<void(const std::string&)> set_from_text;  // throws UsageError
  std::function<void(const YAML::Node&)> set_from_yaml;   // throws UsageError
  std::function<std::string()> value_text;
  std::function<Json()> value_json;
  std::function<bool()> valid;
};

class OptionSet {
 public:
  explicit OptionSet(std::string section) : section_(std::move(section)) {}

  void Add(const std::string& key, int* field, const std::string& help,
           Rule<int> rule = AnyValue<int>());
  void Add(const std::string& key, double* field, const std::string& help,
           Rule<double> rule = AnyValue<double>());
  void Add(const std::string& key, bool* field, const std::string& help);
  void Add(const std::string& key, std::string* field, const std::string& help,
           Rule<std::string> rule = AnyValue<std::string>());

  // A rule between two declared options, key_low <= key_high (or < when strict): ranges and
  // min/max pairs check themselves wherever they are declared.
  template <class T>
  void AddOrdered(const std::string& key_low, const T* low, const std::string& key_high,
                  const T* high, bool strict = false);

  // An enum option with named values: no magic integer modes.
  template <class E>
  void AddChoice(const std::string& key, E* field, std::vector<std::pair<std::string, E>> names,
                 const std::string& help);

  const std::string& section() const { return section_; }
  const std::vector<OptionEntry>& entries() const { return entries_; }
  const OptionEntry* Find(const std::string& key) const;

  // "section.key" as a user writes it in YAML and in --set.
  std::string FullKey(const OptionEntry& e) const { return section_ + "." + e.key; }

  // Applies "key=value" (key with or without the section prefix). Unknown keys are errors.
  void SetOverride(const std::string& assignment);
  // Applies the section's YAML map; `file` names the source in messages.
  void ApplyYaml(const YAML::Node& section_node, const std::string& file);
  // Throws UsageError naming key, value and rule for the first invalid option.
  void Check() const;
  Json ToJson() const;  // nested by dotted key
  // Help lines "  section.key = value   help (rule)".
  std::string Help() const;

  // "did you mean 'x'?" for an unknown key, or "" when nothing is close.
  std::string Suggest(const std::string& unknown) const;

 private:
  void AddEntry(OptionEntry entry);
  std::string section_;
  std::vector<OptionEntry> entries_;
  // Cross-option rules: each returns "" when satisfied, else the message.
  std::vector<std::function<std::string()>> constraints_;
};

// Edit distance, for suggestions.
size_t EditDistance(const std::string& a, const std::string& b);

// Runs the declared rules of an options struct. Declare() takes a mutable reference, so it runs
// on a copy.
template <class Options>
void CheckDeclared(const Options& options) {
  Options copy = options;
  OptionSet set(Options::kSection);
  copy.Declare(set);
  set.Check();
}

// Help text for an options struct, built from a default-constructed one so defaults are real.
template <class Options>
std::string OptionsHelp() {
  Options defaults;
  OptionSet set(Options::kSection);
  defaults.Declare(set);
  return set.Help();
}

template <class Options>
Json OptionsJson(const Options& options) {
  Options copy = options;
  OptionSet set(Options::kSection);
  copy.Declare(set);
  return set.ToJson();
}

// The top-level sections a phenopod config may have. Anything else is an unknown key.
const std::vector<std::string>& KnownConfigSections();
// Dotted subsections ("phenotype.stem_width") read by their own option set; the enclosing
// section's set skips their keys.
const std::vector<std::string>& KnownConfigSubsections();

// Loads options for `Options::kSection`: defaults, then the YAML file (if any), then each
// --set override, then Options::Check().
template <class Options>
Options LoadOptions(const std::string& config_file, const std::vector<std::string>& overrides);

// Non-template core of LoadOptions, applying file and overrides to an already-declared set.
void ApplyConfig(OptionSet& set, const std::string& config_file,
                 const std::vector<std::string>& overrides);

// Applies the set's section of a YAML document given as text (an embedded preset, say).
void ApplyConfigText(OptionSet& set, const std::string& yaml_text, const std::string& name);

// ---- template definitions ----

template <class E>
void OptionSet::AddChoice(const std::string& key, E* field,
                          std::vector<std::pair<std::string, E>> names, const std::string& help) {
  auto table = std::make_shared<std::vector<std::pair<std::string, E>>>(std::move(names));
  std::string choices;
  for (const auto& n : *table) choices += (choices.empty() ? "" : "|") + n.first;
  auto name_of = [field, table]() -> std::string {
    for (const auto& n : *table)
      if (n.second == *field) return n.first;
    return "<invalid>";
  };
  OptionEntry e;
  e.key = key;
  e.help = help;
  e.type_name = "one of " + choices;
  e.rule_text = "must be one of " + choices;
  std::string full = section_ + "." + key;
  e.set_from_text = [field, table, full, choices](const std::string& text) {
    for (const auto& n : *table) {
      if (n.first == text) {
        *field = n.second;
        return;
      }
    }
    throw UsageError("config key '" + full + "' = '" + text + "': must be one of " + choices);
  };
  e.set_from_yaml = nullptr;  // filled by AddEntry from set_from_text
  e.value_text = name_of;
  e.value_json = [name_of]() { return Json(name_of()); };
  e.valid = [name_of]() { return name_of() != "<invalid>"; };
  AddEntry(std::move(e));
}

template <class T>
void OptionSet::AddOrdered(const std::string& key_low, const T* low, const std::string& key_high,
                           const T* high, bool strict) {
  const std::string lo = section_ + "." + key_low, hi = section_ + "." + key_high;
  constraints_.push_back([=]() -> std::string {
    if (strict ? *low < *high : !(*high < *low)) return "";
    std::ostringstream m;
    m << "config keys '" << lo << "' = " << *low << " and '" << hi << "' = " << *high << ": '"
      << key_low << "' must be " << (strict ? "below" : "at most") << " '" << key_high << "'";
    return m.str();
  });
}

template <class Options>
Options LoadOptions(const std::string& config_file, const std::vector<std::string>& overrides) {
  Options options;
  OptionSet set(Options::kSection);
  options.Declare(set);
  ApplyConfig(set, config_file, overrides);
  options.Check();
  return options;
}

}  // namespace phenopod
