// Tests for the options framework (core/src/config.cc): one declaration gives defaults, YAML and
// --set parsing, Check() messages, help text and the JSON dump.

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <stdlib.h>
#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "phenopod/core/config.h"
#include "phenopod/core/error.h"

namespace phenopod {
namespace {
namespace fs = std::filesystem;

enum class Classifier { kSvm, kRandomForest };

// A small options struct covering every kind of option and rule.
struct TestOptions {
  static constexpr const char* kSection = "segment";

  int k_normals = 15;
  double radius = 0.25;
  bool use_crf = true;
  std::string model_file = "svm.model";
  Classifier classifier = Classifier::kSvm;

  void Declare(OptionSet& s) {
    s.Add("features.k_normals", &k_normals, "neighbours for PCA normals", AtLeast(3));
    s.Add("features.radius", &radius, "search radius in metres", InRange(0.0, 2.0));
    s.Add("crf.enabled", &use_crf, "smooth labels with a CRF");
    s.Add("classifier.model_file", &model_file, "trained model", NonEmpty());
    s.AddChoice("classifier.kind", &classifier,
                {{"svm", Classifier::kSvm}, {"random_forest", Classifier::kRandomForest}},
                "classifier type");
  }
  void Check() const { CheckDeclared(*this); }
};

// Declares one key twice.
struct TwiceOptions {
  static constexpr const char* kSection = "segment";
  int a = 1;
  int b = 2;
  void Declare(OptionSet& s) {
    s.Add("features.k", &a, "first");
    s.Add("features.k", &b, "second");
  }
};

using test::MakeTempDir;

void ExpectContains(const std::string& message, const std::vector<std::string>& parts) {
  for (const auto& part : parts)
    EXPECT_NE(message.find(part), std::string::npos)
        << "message lacks \"" << part << "\":\n  " << message;
}

std::string UsageErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const UsageError& e) {
    EXPECT_EQ(e.code(), ExitCode::kUsage);
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected UsageError, got: " << e.what();
    return "";
  }
  ADD_FAILURE() << "expected UsageError, nothing was thrown";
  return "";
}

class ConfigTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = MakeTempDir(); }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  std::string Yaml(const std::string& text) {
    const fs::path f = dir_ / "config.yaml";
    std::ofstream(f) << text;
    return f.string();
  }
  fs::path dir_;
};

// A min/max pair declared with AddOrdered checks itself.
struct OrderedOptions {
  static constexpr const char* kSection = "simulate";
  double low = 1.0;
  double high = 2.0;
  void Declare(OptionSet& s) {
    s.Add("band.min", &low, "lower end");
    s.Add("band.max", &high, "upper end");
    s.AddOrdered("band.min", &low, "band.max", &high);
  }
  void Check() const { CheckDeclared(*this); }
};

TEST(ConfigOrdered, ReversedPairNamesBothKeysAndValues) {
  EXPECT_NO_THROW(LoadOptions<OrderedOptions>("", {"band.min=2"}));  // equal ends are allowed
  try {
    LoadOptions<OrderedOptions>("", {"band.min=3"});
    FAIL() << "expected UsageError";
  } catch (const UsageError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("'simulate.band.min' = 3"), std::string::npos) << m;
    EXPECT_NE(m.find("'simulate.band.max' = 2"), std::string::npos) << m;
    EXPECT_NE(m.find("must be at most"), std::string::npos) << m;
  }
}

TEST_F(ConfigTest, Defaults) {
  const TestOptions o = LoadOptions<TestOptions>("", {});
  EXPECT_EQ(o.k_normals, 15);
  EXPECT_DOUBLE_EQ(o.radius, 0.25);
  EXPECT_TRUE(o.use_crf);
  EXPECT_EQ(o.model_file, "svm.model");
  EXPECT_EQ(o.classifier, Classifier::kSvm);
}

TEST_F(ConfigTest, YamlFileIsApplied) {
  const std::string file = Yaml(
      "reconstruct:\n"
      "  colmap:\n"
      "    binary: /opt/colmap\n"  // another tool's section: not read here
      "segment:\n"
      "  features:\n"
      "    k_normals: 20\n"
      "    radius: 0.5\n"
      "  crf:\n"
      "    enabled: false\n"
      "  classifier:\n"
      "    model_file: rf.model\n"
      "    kind: random_forest\n");
  const TestOptions o = LoadOptions<TestOptions>(file, {});
  EXPECT_EQ(o.k_normals, 20);
  EXPECT_DOUBLE_EQ(o.radius, 0.5);
  EXPECT_FALSE(o.use_crf);
  EXPECT_EQ(o.model_file, "rf.model");
  EXPECT_EQ(o.classifier, Classifier::kRandomForest);
}

TEST_F(ConfigTest, YamlKeysMissingKeepDefaults) {
  const TestOptions o = LoadOptions<TestOptions>(Yaml("segment:\n  features:\n    radius: 1.0\n"), {});
  EXPECT_EQ(o.k_normals, 15);
  EXPECT_DOUBLE_EQ(o.radius, 1.0);
}

TEST_F(ConfigTest, YamlWithoutThisSectionKeepsDefaults) {
  const TestOptions o = LoadOptions<TestOptions>(Yaml("phenotype:\n  nodes:\n    radius_expansion: 0.3\n"), {});
  EXPECT_EQ(o.k_normals, 15);
}

TEST_F(ConfigTest, EmptyYamlKeepsDefaults) {
  EXPECT_EQ(LoadOptions<TestOptions>(Yaml(""), {}).k_normals, 15);
  EXPECT_EQ(LoadOptions<TestOptions>(Yaml("segment:\n"), {}).k_normals, 15);
}

TEST_F(ConfigTest, SetOverridesWithAndWithoutSectionPrefix) {
  const TestOptions o = LoadOptions<TestOptions>(
      "", {"segment.features.k_normals=30", "features.radius=1.5", "crf.enabled=off",
           "segment.classifier.kind=random_forest", "classifier.model_file=a=b.model"});
  EXPECT_EQ(o.k_normals, 30);
  EXPECT_DOUBLE_EQ(o.radius, 1.5);
  EXPECT_FALSE(o.use_crf);
  EXPECT_EQ(o.classifier, Classifier::kRandomForest);
  EXPECT_EQ(o.model_file, "a=b.model");  // only the first '=' splits
}

TEST_F(ConfigTest, SetOverridesWinOverYamlInOrder) {
  const std::string file = Yaml("segment:\n  features:\n    k_normals: 20\n");
  const TestOptions o =
      LoadOptions<TestOptions>(file, {"features.k_normals=25", "segment.features.k_normals=26"});
  EXPECT_EQ(o.k_normals, 26);
}

TEST_F(ConfigTest, BoolSpellings) {
  for (const char* yes : {"true", "yes", "on", "1"})
    EXPECT_TRUE(LoadOptions<TestOptions>("", {"crf.enabled=false", std::string("crf.enabled=") + yes}).use_crf) << yes;
  for (const char* no : {"false", "no", "off", "0"})
    EXPECT_FALSE(LoadOptions<TestOptions>("", {std::string("crf.enabled=") + no}).use_crf) << no;
}

TEST_F(ConfigTest, CheckNamesFullKeyValueAndRule) {
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.k_normals=2"}); }),
                 {"config key 'segment.features.k_normals' = 2: must be >= 3"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.radius=2.5"}); }),
                 {"config key 'segment.features.radius' = 2.5: must be in [0, 2]"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"classifier.model_file="}); }),
                 {"config key 'segment.classifier.model_file'", "must not be empty"});
  // The rule is checked for YAML values as well.
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(Yaml("segment:\n  features:\n    k_normals: 1\n"), {}); }),
                 {"config key 'segment.features.k_normals' = 1: must be >= 3"});
}

TEST_F(ConfigTest, CheckOnAStructDirectly) {
  TestOptions o;
  o.Check();  // defaults are valid
  o.radius = -0.1;
  ExpectContains(UsageErrorOf([&] { o.Check(); }), {"config key 'segment.features.radius' = -0.1: must be in [0, 2]"});
  o.radius = 0.25;
  o.classifier = static_cast<Classifier>(7);
  ExpectContains(UsageErrorOf([&] { o.Check(); }),
                 {"config key 'segment.classifier.kind'", "must be one of svm|random_forest"});
}

TEST_F(ConfigTest, UnknownKeyInYamlSuggestsNearest) {
  const std::string file = Yaml("segment:\n  features:\n    k_normal: 20\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(file, {}); }),
                 {file, "unknown config key 'segment.features.k_normal'",
                  "did you mean 'segment.features.k_normals'?"});
}

TEST_F(ConfigTest, UnknownKeyInSetSuggestsNearest) {
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"segment.features.k_normal=20"}); }),
                 {"--set: unknown config key 'segment.features.k_normal'",
                  "did you mean 'segment.features.k_normals'?", "segment --help"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"featres.k_normals=20"}); }),
                 {"unknown config key 'segment.featres.k_normals'", "did you mean 'segment.features.k_normals'?"});
}

TEST_F(ConfigTest, UnrelatedUnknownKeyHasNoSuggestion) {
  const std::string m = UsageErrorOf([] { LoadOptions<TestOptions>("", {"completely.different=1"}); });
  ExpectContains(m, {"unknown config key 'segment.completely.different'"});
  EXPECT_EQ(m.find("did you mean"), std::string::npos) << m;
}

TEST_F(ConfigTest, UnknownTopLevelSectionSuggestsNearest) {
  const std::string file = Yaml("segmnt:\n  features:\n    k_normals: 20\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(file, {}); }),
                 {file, "unknown config section 'segmnt'", "did you mean 'segment'?"});
  const std::string other = Yaml("weather:\n  rain: true\n");
  const std::string m = UsageErrorOf([&] { LoadOptions<TestOptions>(other, {}); });
  ExpectContains(m, {"unknown config section 'weather'"});
  EXPECT_EQ(m.find("did you mean"), std::string::npos) << m;
}

TEST_F(ConfigTest, BadValueTypeNamesTheKey) {
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.k_normals=abc"}); }),
                 {"config key 'segment.features.k_normals' = 'abc': expected an integer"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.k_normals=12abc"}); }),
                 {"'segment.features.k_normals' = '12abc': expected an integer"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.k_normals=99999999999"}); }),
                 {"'segment.features.k_normals' = '99999999999': expected an integer"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.k_normals="}); }),
                 {"'segment.features.k_normals' = '': expected an integer"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.radius=wide"}); }),
                 {"config key 'segment.features.radius' = 'wide': expected a finite number"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.radius=nan"}); }),
                 {"'segment.features.radius' = 'nan': expected a finite number"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"crf.enabled=maybe"}); }),
                 {"config key 'segment.crf.enabled' = 'maybe': expected true or false"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"classifier.kind=knn"}); }),
                 {"config key 'segment.classifier.kind' = 'knn': must be one of svm|random_forest"});
}

TEST_F(ConfigTest, BadValueTypeInYamlNamesFileAndKey) {
  const std::string file = Yaml("segment:\n  features:\n    k_normals: abc\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(file, {}); }),
                 {file, "config key 'segment.features.k_normals' = 'abc': expected an integer"});
}

TEST_F(ConfigTest, YamlListOrMapWhereAValueBelongs) {
  const std::string list = Yaml("segment:\n  features:\n    k_normals: [1, 2]\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(list, {}); }),
                 {list, "config key 'segment.features.k_normals' must be a single value, found a list"});
  const std::string null_value = Yaml("segment:\n  features:\n    k_normals:\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(null_value, {}); }),
                 {"config key 'segment.features.k_normals' must be a single value, found a null"});
}

TEST_F(ConfigTest, SectionThatIsNotAMap) {
  const std::string file = Yaml("segment: 5\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(file, {}); }),
                 {file, "section 'segment' must be a map of keys"});
}

TEST_F(ConfigTest, InvalidYamlNamesTheLine) {
  const std::string file = Yaml("segment:\n  features:\n    k_normals: [1, 2\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(file, {}); }), {file, "invalid YAML"});
  const std::string tabs = Yaml("segment:\n  a: 1\n b: 2\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(tabs, {}); }), {tabs, "line 3", "invalid YAML"});
}

TEST_F(ConfigTest, TopLevelThatIsNotAMap) {
  const std::string file = Yaml("- segment\n- reconstruct\n");
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(file, {}); }), {file, "expected a map of sections"});
}

TEST_F(ConfigTest, MissingConfigFile) {
  const std::string file = (dir_ / "nope.yaml").string();
  ExpectContains(UsageErrorOf([&] { LoadOptions<TestOptions>(file, {}); }), {file, "cannot open the config file"});
}

TEST_F(ConfigTest, SetWithoutEquals) {
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"features.k_normals"}); }),
                 {"--set 'features.k_normals': expected KEY=VALUE, e.g. --set segment.features.k_normals=15"});
  ExpectContains(UsageErrorOf([] { LoadOptions<TestOptions>("", {"=3"}); }), {"expected KEY=VALUE"});
}

TEST_F(ConfigTest, HelpListsEveryKeyWithItsRealDefault) {
  const std::string help = OptionsHelp<TestOptions>();
  ExpectContains(help, {"segment.features.k_normals = 15", "neighbours for PCA normals (must be >= 3)",
                        "segment.features.radius = 0.25", "search radius in metres (must be in [0, 2])",
                        "segment.crf.enabled = true", "smooth labels with a CRF",
                        "segment.classifier.model_file = svm.model", "(must not be empty)",
                        "segment.classifier.kind = svm", "classifier type (must be one of svm|random_forest)"});
  // One line per key, in declaration order.
  size_t lines = 0;
  for (char c : help) lines += c == '\n';
  EXPECT_EQ(lines, 5u);
  EXPECT_LT(help.find("k_normals"), help.find("radius"));
  EXPECT_LT(help.find("crf.enabled"), help.find("classifier.kind"));
}

TEST_F(ConfigTest, ToJsonNestsDottedKeys) {
  TestOptions o;
  o.k_normals = 21;
  o.classifier = Classifier::kRandomForest;
  const Json expected = {
      {"features", {{"k_normals", 21}, {"radius", 0.25}}},
      {"crf", {{"enabled", true}}},
      {"classifier", {{"model_file", "svm.model"}, {"kind", "random_forest"}}},
  };
  EXPECT_EQ(OptionsJson(o), expected);
  // The JSON is taken from a copy: the struct itself is unchanged.
  EXPECT_EQ(o.k_normals, 21);
}

TEST_F(ConfigTest, DeclaringAKeyTwiceThrows) {
  TwiceOptions o;
  OptionSet set("segment");
  try {
    o.Declare(set);
    FAIL() << "declaring a key twice must throw";
  } catch (const InternalError& e) {
    ExpectContains(e.what(), {"config key 'segment.features.k' declared twice"});
  }
}

TEST_F(ConfigTest, OptionSetBasics) {
  TestOptions o;
  OptionSet set("segment");
  o.Declare(set);
  EXPECT_EQ(set.section(), "segment");
  ASSERT_EQ(set.entries().size(), 5u);
  const OptionEntry* e = set.Find("features.k_normals");
  ASSERT_NE(e, nullptr);
  EXPECT_EQ(set.FullKey(*e), "segment.features.k_normals");
  EXPECT_EQ(e->type_name, "int");
  EXPECT_EQ(e->rule_text, "must be >= 3");
  EXPECT_EQ(set.Find("segment.features.k_normals"), nullptr);  // Find takes the key inside the section
  EXPECT_EQ(set.Find("classifier.kind")->type_name, "one of svm|random_forest");
  EXPECT_EQ(set.Suggest("features.k_normal"), "did you mean 'segment.features.k_normals'?");
  EXPECT_EQ(set.Suggest("segment.crf.enable"), "did you mean 'segment.crf.enabled'?");
  EXPECT_EQ(set.Suggest("zzz"), "");
  set.SetOverride("features.k_normals=40");
  EXPECT_EQ(o.k_normals, 40);
  YAML::Node node = YAML::Load("features:\n  radius: 1.25\n");
  set.ApplyYaml(node, "inline.yaml");
  EXPECT_DOUBLE_EQ(o.radius, 1.25);
  set.Check();
}

TEST(ConfigRulesTest, RulesAndTheirText) {
  EXPECT_TRUE(AtLeast(3).ok(3));
  EXPECT_FALSE(AtLeast(3).ok(2));
  EXPECT_EQ(AtLeast(3).text, "must be >= 3");
  EXPECT_TRUE(GreaterThan(0.0).ok(1e-9));
  EXPECT_FALSE(GreaterThan(0.0).ok(0.0));
  EXPECT_EQ(GreaterThan(0.5).text, "must be > 0.5");
  EXPECT_TRUE(InRange(0.0, 2.0).ok(2.0));
  EXPECT_FALSE(InRange(0.0, 2.0).ok(2.0001));
  EXPECT_EQ(InRange(1, 9).text, "must be in [1, 9]");
  EXPECT_FALSE(NonEmpty().ok(""));
  EXPECT_TRUE(NonEmpty().ok("x"));
  EXPECT_TRUE(AnyValue<int>().ok(-5));
  EXPECT_EQ(AnyValue<int>().text, "");
}

TEST(ConfigRulesTest, EditDistance) {
  EXPECT_EQ(EditDistance("kitten", "sitting"), 3u);
  EXPECT_EQ(EditDistance("", "abc"), 3u);
  EXPECT_EQ(EditDistance("abc", ""), 3u);
  EXPECT_EQ(EditDistance("same", "same"), 0u);
  EXPECT_EQ(EditDistance("k_normal", "k_normals"), 1u);
}

TEST(ConfigRulesTest, KnownSections) {
  const auto& s = KnownConfigSections();
  for (const char* name : {"reconstruct", "segment", "phenotype", "simulate", "workflow"})
    EXPECT_NE(std::find(s.begin(), s.end(), name), s.end()) << name;
}

}  // namespace
}  // namespace phenopod
