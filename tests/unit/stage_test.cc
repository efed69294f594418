// Tests for the stage framework (core/src/stage.cc): the marker, and the skip and rerun decisions.

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <spdlog/sinks/ostream_sink.h>
#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/build_info.h"
#include "phenopod/core/error.h"
#include "phenopod/core/hash.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/stage.h"

namespace phenopod {
namespace {
namespace fs = std::filesystem;

using test::MakeTempDir;

using test::WriteText;

void ExpectContains(const std::string& message, const std::vector<std::string>& parts) {
  for (const auto& part : parts)
    EXPECT_NE(message.find(part), std::string::npos)
        << "message lacks \"" << part << "\":\n  " << message;
}

class StageTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = MakeTempDir();
    // A fresh logger per test; each Prepare adds a file sink to the default logger.
    SetupLogging("stage_test", spdlog::level::off);
    work_ = root_ / "work";
    input_ = work_ / "reconstruct" / "cloud.ply";
    WriteText(input_, "cloud v1");
    spec_.name = "segment";
    spec_.out_dir = work_ / "segment";
    spec_.inputs = {input_};
    spec_.outputs = {"labels.ply"};
    spec_.config = {{"features", {{"k_normals", 15}}}, {"crf", {{"enabled", true}}}};
    spec_.command_line = {"segment", "--in", work_.string()};
  }
  void TearDown() override {
    SetupLogging("stage_test", spdlog::level::off);  // closes the stage log files
    std::error_code ec;
    fs::remove_all(root_, ec);
  }

  fs::path Marker() const { return StageMarkerPath(spec_.out_dir, "segment"); }

  // One run of the stage: Prepare, and when it says so, the work and Complete. True if it ran.
  bool RunOnce() {
    StageRun run(spec_);
    if (!run.Prepare()) return false;
    EXPECT_FALSE(fs::exists(Marker())) << "the old marker is gone before work starts";
    WriteFileAtomic(run.Output("labels.ply"), "labels");
    run.Complete({{"points", 3}, {"stem_fraction", 0.25}});
    return true;
  }

  // The reason WhyStale gives now, as Prepare would compute it.
  std::optional<std::string> Why() const {
    StageFingerprint now;
    now.binary_sha256 = CurrentBinarySha256();
    now.config = spec_.config;
    now.config_sha256 = ConfigSha256(spec_.config);
    now.inputs = Json::object();
    for (const auto& input : spec_.inputs)
      now.inputs[fs::absolute(input).lexically_normal().lexically_relative(fs::absolute(spec_.out_dir).lexically_normal()).generic_string()] =
          Sha256File(input);
    return WhyStale(Marker(), spec_.name, now, spec_.out_dir, spec_.outputs);
  }

  std::ostringstream log_;
  fs::path root_, work_, input_;
  StageSpec spec_;
};

TEST_F(StageTest, FirstRunWritesACompleteMarker) {
  {
    StageRun run(spec_);
    EXPECT_EQ(run.out_dir(), spec_.out_dir);
    EXPECT_EQ(run.Output("labels.ply"), spec_.out_dir / "labels.ply");
    ASSERT_TRUE(run.Prepare());
    EXPECT_TRUE(fs::is_directory(spec_.out_dir));
    EXPECT_TRUE(fs::exists(spec_.out_dir / "segment.log"));
    EXPECT_FALSE(fs::exists(Marker()));
    WriteFileAtomic(run.Output("labels.ply"), "labels");
    run.Complete({{"points", 3}});
  }
  const Json marker = ReadJsonArtefact(Marker(), "phenopod.segment", 1);
  EXPECT_EQ(marker["format"], "phenopod.segment");
  EXPECT_EQ(marker["version"], kStageMarkerVersion);
  EXPECT_EQ(marker["stage"], "segment");
  EXPECT_EQ(marker["tool"]["name"], "segment");
  EXPECT_EQ(marker["tool"]["version"], ToolVersion());
  EXPECT_EQ(marker["tool"]["commit"], GitCommit());
  EXPECT_EQ(marker["command_line"], Json(spec_.command_line));
  EXPECT_EQ(marker["config"], spec_.config);
  EXPECT_EQ(marker["fingerprint"]["binary_sha256"], CurrentBinarySha256());
  EXPECT_EQ(marker["fingerprint"]["config_sha256"], ConfigSha256(spec_.config));
  EXPECT_EQ(marker["fingerprint"]["config_sha256"], Sha256Hex(spec_.config.dump()));
  EXPECT_EQ(marker["fingerprint"]["inputs"], (Json{{"../reconstruct/cloud.ply", Sha256Hex("cloud v1")}}));
  EXPECT_EQ(marker["outputs"], Json::array({"labels.ply"}));
  const std::regex iso("[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9]{2}:[0-9]{2}:[0-9]{2}Z");
  EXPECT_TRUE(std::regex_match(marker["started"].get<std::string>(), iso)) << marker["started"];
  EXPECT_TRUE(std::regex_match(marker["finished"].get<std::string>(), iso)) << marker["finished"];
  EXPECT_LE(marker["started"].get<std::string>(), marker["finished"].get<std::string>());
  EXPECT_GE(marker["seconds"].get<double>(), 0.0);
  EXPECT_FALSE(marker["host"].get<std::string>().empty());
  EXPECT_EQ(marker["figures"], (Json{{"points", 3}}));
  // RequireCompleteStage accepts it.
  EXPECT_EQ(RequireCompleteStage(work_, "segment"), marker);
}

TEST_F(StageTest, SecondRunWithSameInputsAndConfigSkips) {
  ASSERT_TRUE(RunOnce());
  const std::string marker_before = ReadFile(Marker());
  EXPECT_EQ(Why(), std::nullopt);
  EXPECT_FALSE(RunOnce());
  EXPECT_EQ(ReadFile(Marker()), marker_before);  // a skip touches nothing
  // Key order in the config does not matter: the hash is of a canonical dump.
  spec_.config = {{"crf", {{"enabled", true}}}, {"features", {{"k_normals", 15}}}};
  EXPECT_FALSE(RunOnce());
}

TEST_F(StageTest, ChangedInputContentReruns) {
  ASSERT_TRUE(RunOnce());
  WriteText(input_, "cloud v2");
  ASSERT_TRUE(Why().has_value());
  EXPECT_EQ(*Why(), "input ../reconstruct/cloud.ply changed");
  EXPECT_TRUE(RunOnce());
  EXPECT_FALSE(RunOnce());
}

TEST_F(StageTest, ChangedConfigRerunsAndNamesTheKey) {
  ASSERT_TRUE(RunOnce());
  spec_.config["features"]["k_normals"] = 20;
  ASSERT_TRUE(Why().has_value());
  ExpectContains(*Why(), {"the config changed", "features.k_normals (15 -> 20)"});
  EXPECT_EQ(Why()->find("crf"), std::string::npos) << *Why();
  EXPECT_TRUE(RunOnce());
  EXPECT_FALSE(RunOnce());
}

TEST_F(StageTest, PrepareLogsWhyItRunsOrSkips) {
  std::ostringstream* stream = &log_;  // a member: it outlives the logger, which TearDown drops
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(*stream);
  auto logger = std::make_shared<spdlog::logger>("stage_test", sink);
  logger->set_level(spdlog::level::info);
  spdlog::set_default_logger(logger);
  ASSERT_TRUE(RunOnce());
  ExpectContains(stream->str(), {"segment: running because no segment.json"});
  EXPECT_FALSE(RunOnce());
  ExpectContains(stream->str(), {"segment: up to date in", "--force redoes it"});
  spec_.config["features"]["k_normals"] = 20;
  EXPECT_TRUE(RunOnce());
  ExpectContains(stream->str(), {"segment: running because the config changed: features.k_normals (15 -> 20)"});
  spec_.force = true;
  EXPECT_TRUE(RunOnce());
  ExpectContains(stream->str(), {"segment: running because --force was given"});
}

TEST_F(StageTest, AddedOrRemovedConfigKeyIsNamed) {
  ASSERT_TRUE(RunOnce());
  spec_.config["crf"]["iterations"] = 5;
  ASSERT_TRUE(Why().has_value());
  ExpectContains(*Why(), {"the config changed", "crf.iterations"});
  spec_.config["crf"].erase("iterations");
  spec_.config.erase("features");
  ExpectContains(Why().value_or(""), {"the config changed", "features"});
}

TEST_F(StageTest, AddedInputReruns) {
  ASSERT_TRUE(RunOnce());
  const fs::path extra = work_ / "reconstruct" / "views.json";
  WriteText(extra, "{}");
  spec_.inputs.push_back(extra);
  EXPECT_EQ(Why(), std::optional<std::string>("new input ../reconstruct/views.json"));
  EXPECT_TRUE(RunOnce());
  EXPECT_FALSE(RunOnce());
}

TEST_F(StageTest, DroppedInputReruns) {
  const fs::path extra = work_ / "reconstruct" / "views.json";
  WriteText(extra, "{}");
  spec_.inputs.push_back(extra);
  ASSERT_TRUE(RunOnce());
  spec_.inputs.pop_back();
  EXPECT_EQ(Why(), std::optional<std::string>("input ../reconstruct/views.json is no longer used"));
  EXPECT_TRUE(RunOnce());
}

TEST_F(StageTest, DeletedOutputReruns) {
  ASSERT_TRUE(RunOnce());
  fs::remove(spec_.out_dir / "labels.ply");
  EXPECT_EQ(Why(), std::optional<std::string>("output labels.ply is missing"));
  EXPECT_TRUE(RunOnce());
  EXPECT_TRUE(fs::exists(spec_.out_dir / "labels.ply"));
}

TEST_F(StageTest, TruncatedMarkerReruns) {
  ASSERT_TRUE(RunOnce());
  const std::string text = ReadFile(Marker());
  WriteText(Marker(), text.substr(0, text.size() / 2));
  ASSERT_TRUE(Why().has_value());
  ExpectContains(*Why(), {"the marker is unreadable", "segment.json", "invalid JSON"});
  EXPECT_TRUE(RunOnce());
  EXPECT_FALSE(RunOnce());
}

TEST_F(StageTest, MarkerOfAnotherFormatOrVersionReruns) {
  ASSERT_TRUE(RunOnce());
  Json marker = ReadJsonFile(Marker());
  marker["format"] = "phenopod.reconstruct";
  WriteJsonAtomic(Marker(), marker);
  ExpectContains(Why().value_or(""), {"the marker is unreadable", "expected \"phenopod.segment\""});
  marker["format"] = "phenopod.segment";
  marker["version"] = 2;
  WriteJsonAtomic(Marker(), marker);
  ExpectContains(Why().value_or(""), {"the marker is unreadable", "field 'version'"});
  EXPECT_TRUE(RunOnce());
}

TEST_F(StageTest, MarkerWithWrongTypesInsideReruns) {
  ASSERT_TRUE(RunOnce());
  const Json good = ReadJsonFile(Marker());
  // Right format and version but damaged inside: each must mean "run again", not a crash.
  std::vector<std::function<void(Json&)>> damage = {
      [](Json& m) { m["fingerprint"] = "garbage"; },
      [](Json& m) { m["fingerprint"]["binary_sha256"] = 12; },
      [](Json& m) { m["fingerprint"]["config_sha256"] = nullptr; },
      [](Json& m) { m["fingerprint"]["inputs"] = Json::array({1, 2}); },
      [](Json& m) { m.erase("fingerprint"); },
      [](Json& m) {
        m["fingerprint"]["config_sha256"] = "different";
        m["config"] = 5;
      },
  };
  for (size_t i = 0; i < damage.size(); ++i) {
    Json marker = good;
    damage[i](marker);
    WriteJsonAtomic(Marker(), marker);
    std::optional<std::string> why;
    EXPECT_NO_THROW(why = Why()) << "damage " << i;
    EXPECT_TRUE(why.has_value()) << "damage " << i;
    StageRun run(spec_);
    bool ran = false;
    EXPECT_NO_THROW(ran = run.Prepare()) << "damage " << i;
    EXPECT_TRUE(ran) << "damage " << i;
  }
}

TEST_F(StageTest, ForceRerunsAnUpToDateStage) {
  ASSERT_TRUE(RunOnce());
  spec_.force = true;
  EXPECT_TRUE(RunOnce());
  spec_.force = false;
  EXPECT_FALSE(RunOnce());
}

TEST_F(StageTest, InterruptedRunIsNeverTakenAsComplete) {
  ASSERT_TRUE(RunOnce());
  WriteText(input_, "cloud v2");
  {
    StageRun run(spec_);
    ASSERT_TRUE(run.Prepare());
    EXPECT_FALSE(fs::exists(Marker()));  // removed before any work
    // ... killed here: no Complete.
  }
  WriteText(input_, "cloud v1");  // even back at the inputs of the last complete run
  EXPECT_TRUE(fs::exists(spec_.out_dir / "labels.ply"));
  ASSERT_TRUE(Why().has_value());
  ExpectContains(*Why(), {"no segment.json"});
  EXPECT_THROW(RequireCompleteStage(work_, "segment"), InputError);  // downstream refuses it
  EXPECT_TRUE(RunOnce());
  EXPECT_NO_THROW(RequireCompleteStage(work_, "segment"));
}

TEST_F(StageTest, MissingInputThrowsInputErrorNamingIt) {
  ASSERT_TRUE(RunOnce());
  const std::string marker_before = ReadFile(Marker());
  fs::remove(input_);
  StageRun run(spec_);
  try {
    run.Prepare();
    FAIL() << "Prepare must refuse a missing input";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), input_);
    EXPECT_EQ(e.code(), ExitCode::kBadInput);
    ExpectContains(e.what(), {input_.string(), "input file does not exist"});
  }
  EXPECT_EQ(ReadFile(Marker()), marker_before);  // refused before touching the stage folder
}

TEST_F(StageTest, CompleteFailsWhenADeclaredOutputIsMissing) {
  StageRun run(spec_);
  ASSERT_TRUE(run.Prepare());
  try {
    run.Complete(Json::object());
    FAIL() << "Complete must refuse when labels.ply was not written";
  } catch (const InternalError& e) {
    ExpectContains(e.what(), {"labels.ply"});
  }
  EXPECT_FALSE(fs::exists(Marker()));
}

TEST_F(StageTest, CompleteWithoutPrepareThrows) {
  StageRun run(spec_);
  EXPECT_THROW(run.Complete(Json::object()), InternalError);
  EXPECT_FALSE(fs::exists(Marker()));
}

TEST_F(StageTest, CommandLineAndConfigWithInvalidUtf8) {
  spec_.command_line = {"segment", "--in", "/data/r\xe9" "colte"};  // Latin-1 bytes from argv
  spec_.config["name"] = "r\xe9" "colte";
  EXPECT_TRUE(RunOnce());
  EXPECT_TRUE(fs::exists(Marker()));
  EXPECT_FALSE(RunOnce());
}

TEST_F(StageTest, StageWithoutInputsOrOutputs) {
  spec_.inputs.clear();
  spec_.outputs.clear();
  {
    StageRun run(spec_);
    ASSERT_TRUE(run.Prepare());
    run.Complete(Json::object());
  }
  StageRun again(spec_);
  EXPECT_FALSE(again.Prepare());
}

// ---- WhyStale directly ----

class WhyStaleTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = MakeTempDir();
    now_.binary_sha256 = "b1";
    now_.config = {{"k", 1}};
    now_.config_sha256 = ConfigSha256(now_.config);
    now_.inputs = {{"../reconstruct/cloud.ply", "h1"}};
    WriteText(dir_ / "labels.ply", "x");
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  void WriteMarker(const StageFingerprint& f) {
    WriteJsonAtomic(dir_ / "segment.json",
                    {{"format", "phenopod.segment"},
                     {"version", 1},
                     {"config", f.config},
                     {"fingerprint",
                      {{"binary_sha256", f.binary_sha256}, {"config_sha256", f.config_sha256}, {"inputs", f.inputs}}}});
  }
  std::optional<std::string> Why() const {
    return WhyStale(dir_ / "segment.json", "segment", now_, dir_, {"labels.ply"});
  }
  fs::path dir_;
  StageFingerprint now_;
};

TEST_F(WhyStaleTest, NoMarker) {
  EXPECT_EQ(Why(), std::optional<std::string>("no segment.json (first run, or the last run did not complete)"));
}

TEST_F(WhyStaleTest, MatchingMarkerIsUpToDate) {
  WriteMarker(now_);
  EXPECT_EQ(Why(), std::nullopt);
}

TEST_F(WhyStaleTest, RebuiltTool) {
  StageFingerprint old = now_;
  old.binary_sha256 = "b0";
  WriteMarker(old);
  EXPECT_EQ(Why(), std::optional<std::string>("the segment tool was rebuilt since the last run"));
}

TEST_F(WhyStaleTest, ChangedConfig) {
  StageFingerprint old = now_;
  old.config = {{"k", 2}};
  old.config_sha256 = ConfigSha256(old.config);
  WriteMarker(old);
  EXPECT_EQ(Why(), std::optional<std::string>("the config changed: k (2 -> 1)"));
}

TEST_F(WhyStaleTest, ChangedInputs) {
  StageFingerprint old = now_;
  old.inputs = {{"../reconstruct/cloud.ply", "h0"}};
  WriteMarker(old);
  EXPECT_EQ(Why(), std::optional<std::string>("input ../reconstruct/cloud.ply changed"));
  old.inputs = Json::object();
  WriteMarker(old);
  EXPECT_EQ(Why(), std::optional<std::string>("new input ../reconstruct/cloud.ply"));
  old.inputs = {{"../reconstruct/cloud.ply", "h1"}, {"old.txt", "h2"}};
  WriteMarker(old);
  EXPECT_EQ(Why(), std::optional<std::string>("input old.txt is no longer used"));
}

TEST_F(WhyStaleTest, MissingOutput) {
  WriteMarker(now_);
  fs::remove(dir_ / "labels.ply");
  EXPECT_EQ(Why(), std::optional<std::string>("output labels.ply is missing"));
}

TEST_F(WhyStaleTest, UnreadableMarker) {
  WriteText(dir_ / "segment.json", "{\"format\": \"phenopod.segment\", ");
  ExpectContains(Why().value_or(""), {"the marker is unreadable", "invalid JSON"});
  WriteText(dir_ / "segment.json", "");
  ExpectContains(Why().value_or(""), {"the marker is unreadable"});
}

// ---- RequireCompleteStage and helpers ----

TEST_F(WhyStaleTest, RequireCompleteStageMissingMarker) {
  const fs::path work = dir_ / "work";
  try {
    RequireCompleteStage(work, "reconstruct");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), work / "reconstruct" / "reconstruct.json");
    ExpectContains(e.what(), {(work / "reconstruct" / "reconstruct.json").string(), "missing",
                              "the reconstruct stage has not completed"});
  }
}

TEST_F(WhyStaleTest, RequireCompleteStageWrongFormat) {
  const fs::path work = dir_ / "work";
  WriteText(work / "reconstruct" / "reconstruct.json", R"({"format": "phenopod.segment", "version": 1})");
  try {
    RequireCompleteStage(work, "reconstruct");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), work / "reconstruct" / "reconstruct.json");
    ExpectContains(e.what(), {"reconstruct.json", "field 'format'", "expected \"phenopod.reconstruct\"",
                              "found \"phenopod.segment\""});
  }
  WriteText(work / "reconstruct" / "reconstruct.json", R"({"format": "phenopod.reconstruct", "version": 9})");
  EXPECT_THROW(RequireCompleteStage(work, "reconstruct"), InputError);
  WriteText(work / "reconstruct" / "reconstruct.json", "{");
  EXPECT_THROW(RequireCompleteStage(work, "reconstruct"), InputError);
  WriteText(work / "reconstruct" / "reconstruct.json", R"({"format": "phenopod.reconstruct", "version": 1})");
  EXPECT_EQ(RequireCompleteStage(work, "reconstruct")["version"], 1);
}

TEST(StageHelpersTest, NamesAndTimes) {
  EXPECT_EQ(StageMarkerFormat("phenotype"), "phenopod.phenotype");
  EXPECT_EQ(StageMarkerPath("/w/segment", "segment"), fs::path("/w/segment/segment.json"));
  EXPECT_EQ(IsoTimeUtc(std::chrono::system_clock::from_time_t(0)), "1970-01-01T00:00:00Z");
  EXPECT_EQ(IsoTimeUtc(std::chrono::system_clock::from_time_t(1700000000)), "2023-11-14T22:13:20Z");
  EXPECT_EQ(ConfigSha256(Json::object()), Sha256Hex("{}"));
  EXPECT_EQ(CurrentBinarySha256().size(), 64u);
  EXPECT_EQ(CurrentBinarySha256(), CurrentBinarySha256());
}

}  // namespace
}  // namespace phenopod
