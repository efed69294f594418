// Tests for scan.json and rig.json validation (core/src/scan.cc, FORMATS.md "Inputs").
//
// A valid scan folder of every kind is built in a temporary folder with tiny placeholder files
// and must load. Then each error message the validators can produce gets its own test: an
// InputError whose message names the file, the field path, what was expected and what was found.

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "phenopod/core/error.h"
#include "phenopod/core/json_io.h"
#include "phenopod/core/scan.h"

namespace phenopod {
namespace {
namespace fs = std::filesystem;

using test::MakeTempDir;

using test::WriteText;

void WriteJson(const fs::path& path, const Json& doc) { WriteText(path, doc.dump(2) + "\n"); }

Json Identity() { return Json::array({1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}); }

// A rigid transform: rotation by 90 degrees about z, then a translation.
Json RotZ90(double tx, double ty, double tz) {
  return Json::array({0, -1, 0, tx, 1, 0, 0, ty, 0, 0, 1, tz, 0, 0, 0, 1});
}

// Checks that `message` contains every one of `parts`.
void ExpectContains(const std::string& message, const std::vector<std::string>& parts) {
  for (const auto& part : parts)
    EXPECT_NE(message.find(part), std::string::npos)
        << "message lacks \"" << part << "\":\n  " << message;
}

struct Failure {
  std::string message;
  fs::path file;
};

// Runs f, which must throw InputError; returns its message and file.
Failure InputErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    EXPECT_EQ(e.code(), ExitCode::kBadInput);
    return {e.what(), e.file()};
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected InputError, got another exception: " << e.what();
    return {};
  }
  ADD_FAILURE() << "expected InputError, nothing was thrown";
  return {};
}

class ScanTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = MakeTempDir(); }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  // A placeholder file (the validators check existence, never content).
  void Touch(const std::string& relative) { WriteText(dir_ / relative, "placeholder"); }

  Json Camera(const std::string& name, const std::string& model, int params) {
    Json c = {{"name", name}, {"model", model}, {"width", 1280}, {"height", 960}};
    std::vector<double> p = {1000.0, 1001.0, 640.0, 480.0, 0.01, -0.02, 0.001, 0.002, 0.0};
    p.resize(static_cast<size_t>(params));
    c["params"] = p;
    c["pod_from_camera"] = RotZ90(0.1, 0.0, 0.05);
    return c;
  }

  // A valid pod scan: a rig of three cameras (cam02 uncalibrated), two captures, one of them
  // without world_from_pod and arm_height_m.
  void MakePod() {
    rig_ = {{"format", "phenopod.rig"}, {"version", 1}, {"cameras", Json::array()}};
    rig_["cameras"].push_back(Camera("cam00", "OPENCV", 8));
    rig_["cameras"].push_back(Camera("cam01", "PINHOLE", 4));
    rig_["cameras"].push_back({{"name", "cam02"}, {"model", "SIMPLE_RADIAL"}, {"width", 640}, {"height", 480}});
    scan_ = {{"format", "phenopod.scan"},
             {"version", 1},
             {"scan_id", "17MW0159-p03-20161205"},
             {"plot", "17MW0159"},
             {"plant", "3"},
             {"date", "2016-12-05"},
             {"crop", "sorghum"},
             {"environment", "field"},
             {"kind", "pod"},
             {"rig", "rig.json"},
             {"captures",
              {{{"id", "h00"},
                {"arm_height_m", 0.30},
                {"world_from_pod", RotZ90(0.0, 0.0, 0.3)},
                {"images", {{"cam00", "images/h00/cam00.png"}, {"cam01", "images/h00/cam01.png"}}}},
               {{"id", "h01"},
                {"images", {{"cam00", "images/h01/cam00.png"}, {"cam02", "images/h01/cam02.jpg"}}}}}},
             {"workspace", {{"min", {-0.4, -0.4, 0.0}}, {"max", {0.4, 0.4, 2.5}}}}};
    for (const char* f : {"images/h00/cam00.png", "images/h00/cam01.png", "images/h01/cam00.png",
                          "images/h01/cam02.jpg"})
      Touch(f);
  }

  void MakeTurntable() {
    rig_ = {{"format", "phenopod.rig"}, {"version", 1}, {"cameras", Json::array()}};
    Json c = Camera("kinect", "PINHOLE", 4);
    c.erase("pod_from_camera");
    rig_["cameras"].push_back(c);
    scan_ = {{"format", "phenopod.scan"}, {"version", 1},   {"scan_id", "gh-007"},
             {"plot", "GH1"},             {"plant", "7"},   {"date", "2017-03-01"},
             {"crop", "sorghum"},         {"environment", "greenhouse"},
             {"kind", "turntable"},       {"rig", "rig.json"}, {"captures", Json::array()}};
    for (int deg : {0, 30}) {
      const std::string id = "t" + std::to_string(deg);
      scan_["captures"].push_back({{"id", id},
                                   {"turntable_deg", deg},
                                   {"color", "color/" + id + ".png"},
                                   {"depth", "depth/" + id + ".png"},
                                   {"depth_scale", 0.001}});
      Touch("color/" + id + ".png");
      Touch("depth/" + id + ".png");
    }
  }

  void MakeTof() {
    rig_ = nullptr;
    scan_ = {{"format", "phenopod.scan"}, {"version", 1},  {"scan_id", "row12_pass1"},
             {"plot", "R12"},             {"plant", ""},   {"date", "2018-06-20"},
             {"crop", "maize"},           {"environment", "field"},
             {"kind", "tof"},             {"mount", {{"height_m", 1.1}, {"tilt_deg", -30}}},
             {"captures",
              {{{"id", "f0000"}, {"cloud", "frames/f0000.pcd"}},
               {{"id", "f0001"}, {"cloud", "frames/f0001.pcd"}}}}};
    Touch("frames/f0000.pcd");
    Touch("frames/f0001.pcd");
  }

  void MakeRgbd() {
    rig_ = nullptr;
    scan_ = {{"format", "phenopod.scan"}, {"version", 1}, {"scan_id", "leaf.pot4"},
             {"plot", "P4"},              {"plant", "4"}, {"date", "2019-01-31"},
             {"crop", "sorghum"},         {"environment", "greenhouse"},
             {"kind", "rgbd"},
             {"captures", {{{"id", "frame0"}, {"color", "c0.png"}, {"depth", "d0.png"}, {"depth_scale", 0.00025}}}}};
    Touch("c0.png");
    Touch("d0.png");
  }

  // Two captures: a frame pattern starting at index 1, and a video file.
  void MakeStemVideo() {
    rig_ = {{"format", "phenopod.rig"}, {"version", 1}, {"cameras", Json::array()}};
    rig_["cameras"].push_back(Camera("side", "OPENCV", 8));
    scan_ = {{"format", "phenopod.scan"}, {"version", 1}, {"scan_id", "stem-row3"},
             {"plot", "17MW0200"},        {"plant", ""},  {"date", "2017-08-15"},
             {"crop", "sorghum"},         {"environment", "field"},
             {"kind", "stem_video"},      {"rig", "rig.json"},
             {"captures",
              {{{"id", "pass1"},
                {"video", "pass1/%05d.png"},
                {"fps", 30},
                {"encoder", "pass1/encoder.csv"},
                {"lidar", "pass1/lidar.csv"},
                {"camera_from_lidar_lateral_m", 0.12}},
               {{"id", "pass2"},
                {"video", "pass2.mp4"},
                {"fps", 29.97},
                {"encoder", "pass2/encoder.csv"},
                {"lidar", "pass2/lidar.csv"},
                {"camera_from_lidar_lateral_m", -0.05}}}}};
    for (const char* f : {"pass1/00001.png", "pass1/00002.png", "pass1/00003.png",
                          "pass1/encoder.csv", "pass1/lidar.csv", "pass2.mp4",
                          "pass2/encoder.csv", "pass2/lidar.csv"})
      Touch(f);
  }

  void Write() {
    WriteJson(dir_ / "scan.json", scan_);
    if (!rig_.is_null()) WriteJson(dir_ / "rig.json", rig_);
  }
  Scan Load() {
    Write();
    return LoadScan(dir_);
  }
  // Writes the documents and expects LoadScan to fail on `file` ("scan.json" or "rig.json").
  std::string Error(const std::string& file = "scan.json") {
    Write();
    const Failure f = InputErrorOf([&] { LoadScan(dir_); });
    EXPECT_EQ(f.file.filename(), file) << f.message;
    EXPECT_EQ(f.message.rfind((f.file).string() + ": ", 0), 0u) << "starts with the file: " << f.message;
    EXPECT_EQ(f.message.find('\n'), std::string::npos) << "one line: " << f.message;
    return f.message;
  }

  fs::path dir_;
  Json scan_;
  Json rig_;
};

// ---- valid scans of every kind ----

TEST_F(ScanTest, PodLoadsWithEveryFieldParsed) {
  MakePod();
  const Scan scan = Load();
  EXPECT_EQ(scan.kind, ScanKind::kPod);
  EXPECT_EQ(scan.environment, Environment::kField);
  EXPECT_EQ(scan.scan_id, "17MW0159-p03-20161205");
  EXPECT_EQ(scan.plot, "17MW0159");
  EXPECT_EQ(scan.plant, "3");
  EXPECT_EQ(scan.date, "2016-12-05");
  EXPECT_EQ(scan.crop, "sorghum");
  EXPECT_EQ(scan.file, dir_ / "scan.json");
  EXPECT_EQ(scan.folder, dir_);
  EXPECT_EQ(scan.raw, scan_);
  EXPECT_FALSE(scan.mount.has_value());

  ASSERT_TRUE(scan.rig.has_value());
  EXPECT_EQ(scan.rig->file, dir_ / "rig.json");
  ASSERT_EQ(scan.rig->cameras.size(), 3u);
  const RigCamera& cam00 = scan.rig->cameras[0];
  EXPECT_EQ(cam00.name, "cam00");
  EXPECT_EQ(cam00.model, CameraModel::kOpenCV);
  EXPECT_EQ(cam00.width, 1280);
  EXPECT_EQ(cam00.height, 960);
  ASSERT_TRUE(cam00.params.has_value());
  EXPECT_EQ(*cam00.params, (std::vector<double>{1000.0, 1001.0, 640.0, 480.0, 0.01, -0.02, 0.001, 0.002}));
  ASSERT_TRUE(cam00.pod_from_camera.has_value());
  EXPECT_DOUBLE_EQ((*cam00.pod_from_camera)(1, 0), 1.0);  // row-major: row 1 is (1, 0, 0, ty)
  EXPECT_DOUBLE_EQ((*cam00.pod_from_camera)(0, 1), -1.0);
  EXPECT_DOUBLE_EQ((*cam00.pod_from_camera)(0, 3), 0.1);
  EXPECT_DOUBLE_EQ((*cam00.pod_from_camera)(2, 3), 0.05);
  EXPECT_EQ(scan.rig->cameras[1].model, CameraModel::kPinhole);
  EXPECT_EQ(scan.rig->cameras[2].model, CameraModel::kSimpleRadial);
  EXPECT_FALSE(scan.rig->cameras[2].params.has_value());
  EXPECT_FALSE(scan.rig->cameras[2].pod_from_camera.has_value());
  EXPECT_FALSE(scan.rig->calibrated());
  EXPECT_EQ(scan.rig->Find("cam01"), &scan.rig->cameras[1]);
  EXPECT_EQ(scan.rig->Find("cam09"), nullptr);

  ASSERT_EQ(scan.captures.size(), 2u);
  const Capture& h00 = scan.captures[0];
  EXPECT_EQ(h00.id, "h00");
  ASSERT_TRUE(h00.arm_height_m.has_value());
  EXPECT_DOUBLE_EQ(*h00.arm_height_m, 0.30);
  ASSERT_TRUE(h00.world_from_pod.has_value());
  EXPECT_DOUBLE_EQ((*h00.world_from_pod)(2, 3), 0.3);
  ASSERT_EQ(h00.images.size(), 2u);
  EXPECT_EQ(h00.images.at("cam00"), dir_ / "images/h00/cam00.png");
  EXPECT_EQ(h00.images.at("cam01"), dir_ / "images/h00/cam01.png");
  const Capture& h01 = scan.captures[1];
  EXPECT_FALSE(h01.arm_height_m.has_value());
  EXPECT_FALSE(h01.world_from_pod.has_value());
  EXPECT_EQ(h01.images.at("cam02"), dir_ / "images/h01/cam02.jpg");

  ASSERT_TRUE(scan.workspace.has_value());
  EXPECT_EQ(scan.workspace->min, Eigen::Vector3d(-0.4, -0.4, 0.0));
  EXPECT_EQ(scan.workspace->max, Eigen::Vector3d(0.4, 0.4, 2.5));

  std::vector<fs::path> expected = {dir_ / "scan.json", dir_ / "rig.json",
                                    dir_ / "images/h00/cam00.png", dir_ / "images/h00/cam01.png",
                                    dir_ / "images/h01/cam00.png", dir_ / "images/h01/cam02.jpg"};
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(scan.ReferencedFiles(), expected);
}

TEST_F(ScanTest, CalibratedRigSaysSo) {
  MakePod();
  rig_["cameras"].erase(2);
  scan_["captures"][1]["images"].erase("cam02");
  const Scan scan = Load();
  EXPECT_TRUE(scan.rig->calibrated());
}

TEST_F(ScanTest, LoadsFromTheScanJsonPathToo) {
  MakePod();
  Write();
  const Scan scan = LoadScan(dir_ / "scan.json");
  EXPECT_EQ(scan.folder, dir_);
  EXPECT_EQ(scan.captures.size(), 2u);
}

TEST_F(ScanTest, RelativeScanPathGivesAbsolutePaths) {
  MakePod();
  Write();
  const fs::path before = fs::current_path();
  fs::current_path(dir_.parent_path());
  Scan scan;
  try {
    scan = LoadScan(dir_.filename());
  } catch (...) {
    fs::current_path(before);
    throw;
  }
  fs::current_path(before);
  EXPECT_TRUE(scan.folder.is_absolute());
  EXPECT_TRUE(scan.file.is_absolute());
  EXPECT_EQ(scan.folder, dir_);
  EXPECT_TRUE(scan.rig->file.is_absolute());
  for (const auto& f : scan.ReferencedFiles()) {
    EXPECT_TRUE(f.is_absolute()) << f;
    EXPECT_TRUE(fs::exists(f)) << f;
  }
}

TEST_F(ScanTest, TurntableLoads) {
  MakeTurntable();
  const Scan scan = Load();
  EXPECT_EQ(scan.kind, ScanKind::kTurntable);
  EXPECT_EQ(scan.environment, Environment::kGreenhouse);
  ASSERT_TRUE(scan.rig.has_value());
  ASSERT_EQ(scan.rig->cameras.size(), 1u);
  EXPECT_FALSE(scan.rig->cameras[0].pod_from_camera.has_value());
  ASSERT_EQ(scan.captures.size(), 2u);
  EXPECT_DOUBLE_EQ(*scan.captures[1].turntable_deg, 30.0);
  EXPECT_EQ(scan.captures[1].color, dir_ / "color/t30.png");
  EXPECT_EQ(scan.captures[1].depth, dir_ / "depth/t30.png");
  EXPECT_DOUBLE_EQ(scan.captures[1].depth_scale, 0.001);
  EXPECT_FALSE(scan.workspace.has_value());
  std::vector<fs::path> expected = {dir_ / "scan.json",       dir_ / "rig.json",
                                    dir_ / "color/t0.png",    dir_ / "depth/t0.png",
                                    dir_ / "color/t30.png",   dir_ / "depth/t30.png"};
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(scan.ReferencedFiles(), expected);
}

TEST_F(ScanTest, TofLoads) {
  MakeTof();
  const Scan scan = Load();
  EXPECT_EQ(scan.kind, ScanKind::kTof);
  EXPECT_FALSE(scan.rig.has_value());
  ASSERT_TRUE(scan.mount.has_value());
  EXPECT_DOUBLE_EQ(scan.mount->height_m, 1.1);
  EXPECT_DOUBLE_EQ(scan.mount->tilt_deg, -30.0);
  EXPECT_EQ(scan.plant, "");
  ASSERT_EQ(scan.captures.size(), 2u);
  EXPECT_EQ(scan.captures[0].cloud, dir_ / "frames/f0000.pcd");
  std::vector<fs::path> expected = {dir_ / "frames/f0000.pcd", dir_ / "frames/f0001.pcd",
                                    dir_ / "scan.json"};
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(scan.ReferencedFiles(), expected);
}

TEST_F(ScanTest, RgbdLoadsWithoutRig) {
  MakeRgbd();
  const Scan scan = Load();
  EXPECT_EQ(scan.kind, ScanKind::kRgbd);
  EXPECT_FALSE(scan.rig.has_value());
  ASSERT_EQ(scan.captures.size(), 1u);
  EXPECT_FALSE(scan.captures[0].turntable_deg.has_value());
  EXPECT_EQ(scan.captures[0].color, dir_ / "c0.png");
  EXPECT_DOUBLE_EQ(scan.captures[0].depth_scale, 0.00025);
  std::vector<fs::path> expected = {dir_ / "c0.png", dir_ / "d0.png", dir_ / "scan.json"};
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(scan.ReferencedFiles(), expected);
}

TEST_F(ScanTest, RgbdLoadsWithOptionalRig) {
  MakeRgbd();
  rig_ = {{"format", "phenopod.rig"}, {"version", 1}, {"cameras", Json::array()}};
  rig_["cameras"].push_back(Camera("kinect", "PINHOLE", 4));
  scan_["rig"] = "rig.json";
  const Scan scan = Load();
  ASSERT_TRUE(scan.rig.has_value());
  EXPECT_EQ(scan.rig->cameras[0].name, "kinect");
  const auto files = scan.ReferencedFiles();
  EXPECT_NE(std::find(files.begin(), files.end(), dir_ / "rig.json"), files.end());
}

TEST_F(ScanTest, StemVideoLoadsPatternAndFile) {
  MakeStemVideo();
  const Scan scan = Load();
  EXPECT_EQ(scan.kind, ScanKind::kStemVideo);
  ASSERT_EQ(scan.captures.size(), 2u);
  const Capture& p1 = scan.captures[0];
  EXPECT_EQ(p1.video, (dir_ / "pass1/%05d.png").string());
  EXPECT_DOUBLE_EQ(p1.fps, 30.0);
  EXPECT_EQ(p1.encoder, dir_ / "pass1/encoder.csv");
  EXPECT_EQ(p1.lidar, dir_ / "pass1/lidar.csv");
  EXPECT_DOUBLE_EQ(p1.camera_from_lidar_lateral_m, 0.12);
  EXPECT_EQ(scan.captures[1].video, (dir_ / "pass2.mp4").string());
  EXPECT_DOUBLE_EQ(scan.captures[1].fps, 29.97);
  std::vector<fs::path> expected = {
      dir_ / "scan.json",         dir_ / "rig.json",          dir_ / "pass1/00001.png",
      dir_ / "pass1/00002.png",   dir_ / "pass1/00003.png",   dir_ / "pass1/encoder.csv",
      dir_ / "pass1/lidar.csv",   dir_ / "pass2.mp4",         dir_ / "pass2/encoder.csv",
      dir_ / "pass2/lidar.csv"};
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(scan.ReferencedFiles(), expected);
}

TEST_F(ScanTest, StemVideoPatternFromIndexZeroStopsAtFirstGap) {
  MakeStemVideo();
  Touch("pass1/00000.png");
  Touch("pass1/00005.png");  // after the gap at 4: not a frame of this video
  const Scan scan = Load();
  const auto files = scan.ReferencedFiles();
  EXPECT_NE(std::find(files.begin(), files.end(), dir_ / "pass1/00000.png"), files.end());
  EXPECT_NE(std::find(files.begin(), files.end(), dir_ / "pass1/00003.png"), files.end());
  EXPECT_EQ(std::find(files.begin(), files.end(), dir_ / "pass1/00005.png"), files.end());
}

TEST_F(ScanTest, NamesOfEnums) {
  EXPECT_STREQ(ScanKindName(ScanKind::kStemVideo), "stem_video");
  EXPECT_STREQ(ScanKindName(ScanKind::kTof), "tof");
  EXPECT_STREQ(EnvironmentName(Environment::kGreenhouse), "greenhouse");
  EXPECT_STREQ(CameraModelName(CameraModel::kOpenCV), "OPENCV");
  EXPECT_EQ(CameraModelParamCount(CameraModel::kOpenCV), 8);
  EXPECT_EQ(CameraModelParamCount(CameraModel::kPinhole), 4);
  EXPECT_EQ(CameraModelParamCount(CameraModel::kSimplePinhole), 3);
  EXPECT_EQ(CameraModelParamCount(CameraModel::kSimpleRadial), 4);
  EXPECT_EQ(CameraModelParamCount(CameraModel::kRadial), 5);
}

// ---- scan.json: format, version, syntax ----

TEST_F(ScanTest, MissingScanJson) {
  const Failure f = InputErrorOf([&] { LoadScan(dir_); });
  EXPECT_EQ(f.file, dir_ / "scan.json");
  ExpectContains(f.message, {(dir_ / "scan.json").string(), "no scan.json here", "not a scan folder"});
}

TEST_F(ScanTest, ScanJsonThatIsAFolder) {
  fs::create_directories(dir_ / "scan.json");
  const Failure f = InputErrorOf([&] { LoadScan(dir_); });
  EXPECT_EQ(f.file, dir_ / "scan.json");
  ExpectContains(f.message, {"scan.json", "is a folder, expected a file"});
}

TEST_F(ScanTest, UnknownFormat) {
  MakePod();
  scan_["format"] = "phenopod.rig";
  ExpectContains(Error(), {"scan.json", "field 'format'", "expected \"phenopod.scan\"", "found \"phenopod.rig\""});
}

TEST_F(ScanTest, FormatNotAString) {
  MakePod();
  scan_["format"] = 1;
  ExpectContains(Error(), {"field 'format'", "expected \"phenopod.scan\"", "found 1"});
}

TEST_F(ScanTest, MissingFormat) {
  MakePod();
  scan_.erase("format");
  ExpectContains(Error(), {"field 'format'", "missing", "expected \"phenopod.scan\""});
}

TEST_F(ScanTest, WrongVersion) {
  MakePod();
  scan_["version"] = 2;
  ExpectContains(Error(), {"scan.json", "field 'version'", "expected 1", "found 2"});
}

TEST_F(ScanTest, VersionNotAnInteger) {
  MakePod();
  scan_["version"] = "1";
  ExpectContains(Error(), {"field 'version'", "expected 1", "found \"1\""});
}

TEST_F(ScanTest, VersionThatWrapsToOne) {
  MakePod();
  scan_["version"] = 4294967297LL;  // 2^32 + 1: must not be read as 1 through a narrowing cast
  ExpectContains(Error(), {"field 'version'", "expected 1", "found 4294967297"});
}

TEST_F(ScanTest, MissingVersion) {
  MakePod();
  scan_.erase("version");
  ExpectContains(Error(), {"scan.json", "field 'version'", "missing", "expected 1"});
}

TEST_F(ScanTest, InvalidJsonReportsLine) {
  WriteText(dir_ / "scan.json",
            "{\n  \"format\": \"phenopod.scan\",\n  \"version\": 1,\n  \"scan_id\": \"a\",,\n}\n");
  const Failure f = InputErrorOf([&] { LoadScan(dir_); });
  EXPECT_EQ(f.file.filename(), "scan.json");
  ExpectContains(f.message, {"scan.json", "line 4", "invalid JSON"});
}

TEST_F(ScanTest, InvalidJsonOnFirstLine) {
  WriteText(dir_ / "scan.json", "{\"format\" \"phenopod.scan\"}\n");
  ExpectContains(InputErrorOf([&] { LoadScan(dir_); }).message, {"scan.json", "line 1", "invalid JSON"});
}

TEST_F(ScanTest, NumberOverflowIsBadInputNotAnInternalError) {
  MakePod();
  Write();
  // JSON has no NaN or infinity; a number too large for a double is the closest a file gets.
  std::string text = scan_.dump(2);
  const std::string needle = "\"arm_height_m\": 0.3";
  ASSERT_NE(text.find(needle), std::string::npos);
  text.replace(text.find(needle), needle.size(), "\"arm_height_m\": 1e999");
  WriteText(dir_ / "scan.json", text);
  const Failure f = InputErrorOf([&] { LoadScan(dir_); });
  EXPECT_EQ(f.file.filename(), "scan.json");
  ExpectContains(f.message, {"scan.json", "invalid JSON", "1e999"});
}

TEST_F(ScanTest, DocumentNotAnObject) {
  WriteText(dir_ / "scan.json", "[1, 2]\n");
  ExpectContains(InputErrorOf([&] { LoadScan(dir_); }).message,
                 {"scan.json", "expected a JSON object", "found a list of 2"});
}

// ---- scan.json: fields ----

TEST_F(ScanTest, MissingRequiredField) {
  MakePod();
  scan_.erase("plot");
  ExpectContains(Error(), {"scan.json", "field 'plot'", "expected a value", "found nothing (the field is missing)"});
}

TEST_F(ScanTest, NullCountsAsMissing) {
  MakePod();
  scan_["crop"] = nullptr;
  ExpectContains(Error(), {"field 'crop'", "found nothing (the field is missing)"});
}

TEST_F(ScanTest, MissingCaptureField) {
  MakeTof();
  scan_["captures"][1].erase("cloud");
  ExpectContains(Error(), {"field 'captures[1].cloud'", "found nothing (the field is missing)"});
}

TEST_F(ScanTest, WrongTypeString) {
  MakePod();
  scan_["plot"] = 17;
  ExpectContains(Error(), {"scan.json", "field 'plot'", "expected a string", "found 17"});
}

TEST_F(ScanTest, WrongTypeNumber) {
  MakePod();
  scan_["captures"][0]["arm_height_m"] = "high";
  ExpectContains(Error(), {"field 'captures[0].arm_height_m'", "expected a number", "found \"high\""});
}

TEST_F(ScanTest, WrongTypeCapturesNotAList) {
  MakePod();
  scan_["captures"] = Json::object();
  ExpectContains(Error(), {"field 'captures'", "expected a list", "found an object"});
}

TEST_F(ScanTest, WrongTypeCaptureNotAnObject) {
  MakePod();
  scan_["captures"][1] = 5;
  ExpectContains(Error(), {"field 'captures[1]'", "expected an object", "found 5"});
}

TEST_F(ScanTest, WrongTypeImagesNotAnObject) {
  MakePod();
  scan_["captures"][0]["images"] = Json::array({"a.png"});
  ExpectContains(Error(), {"field 'captures[0].images'", "expected an object", "found a list of 1"});
}

TEST_F(ScanTest, BadScanIdCharacters) {
  MakePod();
  scan_["scan_id"] = "17MW0159/p03 x";
  ExpectContains(Error(), {"scan.json", "field 'scan_id'", "expected letters, digits", "found \"17MW0159/p03 x\""});
}

TEST_F(ScanTest, EmptyScanId) {
  MakePod();
  scan_["scan_id"] = "";
  ExpectContains(Error(), {"field 'scan_id'", "expected letters, digits", "found \"\""});
}

TEST_F(ScanTest, BadCaptureIdCharacters) {
  MakePod();
  scan_["captures"][0]["id"] = "../h00";
  ExpectContains(Error(), {"field 'captures[0].id'", "expected letters, digits", "found \"../h00\""});
}

TEST_F(ScanTest, BadDateShape) {
  MakePod();
  scan_["date"] = "2016-12-5";
  ExpectContains(Error(), {"scan.json", "field 'date'", "expected a date YYYY-MM-DD", "found \"2016-12-5\""});
}

TEST_F(ScanTest, BadDateNotOnTheCalendar) {
  MakePod();
  scan_["date"] = "2016-13-05";
  ExpectContains(Error(), {"field 'date'", "expected a date YYYY-MM-DD", "found \"2016-13-05\""});
  scan_["date"] = "2017-02-29";  // not a leap year
  ExpectContains(Error(), {"field 'date'", "found \"2017-02-29\""});
  scan_["date"] = "2016-02-29";  // a leap year
  EXPECT_EQ(Load().date, "2016-02-29");
}

TEST_F(ScanTest, UnknownEnvironment) {
  MakePod();
  scan_["environment"] = "lab";
  ExpectContains(Error(), {"scan.json", "field 'environment'", "expected one of \"field\", \"greenhouse\"", "found \"lab\""});
}

TEST_F(ScanTest, UnknownKind) {
  MakePod();
  scan_["kind"] = "lidar";
  ExpectContains(Error(), {"scan.json", "field 'kind'",
                           "expected one of \"pod\", \"turntable\", \"tof\", \"rgbd\", \"stem_video\"",
                           "found \"lidar\""});
}

TEST_F(ScanTest, MissingRigForPod) {
  MakePod();
  scan_.erase("rig");
  ExpectContains(Error(), {"scan.json", "field 'rig'", "expected a rig.json path (kind \"pod\"", "found nothing"});
}

TEST_F(ScanTest, MissingRigForStemVideo) {
  MakeStemVideo();
  scan_.erase("rig");
  ExpectContains(Error(), {"field 'rig'", "kind \"stem_video\"", "found nothing"});
}

TEST_F(ScanTest, RigPathDoesNotExist) {
  MakePod();
  scan_["rig"] = "calib/rig.json";
  ExpectContains(Error(), {"scan.json", "field 'rig'", "expected an existing file",
                           "found \"calib/rig.json\", which does not exist",
                           (dir_ / "calib/rig.json").string()});
}

TEST_F(ScanTest, RigPathIsAFolder) {
  MakePod();
  fs::create_directories(dir_ / "calib");
  scan_["rig"] = "calib";
  ExpectContains(Error(), {"field 'rig'", "expected a file", "found \"calib\", which is not a regular file"});
}

TEST_F(ScanTest, EmptyPath) {
  MakeTof();
  scan_["captures"][0]["cloud"] = "";
  ExpectContains(Error(), {"field 'captures[0].cloud'", "expected a file path", "found an empty string"});
}

TEST_F(ScanTest, ImagePathDoesNotExist) {
  MakePod();
  scan_["captures"][1]["images"]["cam00"] = "images/h01/missing.png";
  ExpectContains(Error(), {"scan.json", "field 'captures[1].images.cam00'", "expected an existing file",
                           "found \"images/h01/missing.png\", which does not exist"});
}

TEST_F(ScanTest, ImageForCameraTheRigLacks) {
  MakePod();
  Touch("images/h00/cam03.png");
  scan_["captures"][0]["images"]["cam03"] = "images/h00/cam03.png";
  ExpectContains(Error(), {"scan.json", "field 'captures[0].images.cam03'", "expected a camera named in rig.json",
                           "found a camera that the rig does not have"});
}

TEST_F(ScanTest, EmptyImages) {
  MakePod();
  scan_["captures"][0]["images"] = Json::object();
  const std::string message = Error();
  ExpectContains(message, {"scan.json", "field 'captures[0].images'", "expected at least one camera image",
                           "found an empty object"});
  EXPECT_EQ(message.find("images.'"), std::string::npos) << "no dangling dot in the path: " << message;
}

TEST_F(ScanTest, ImagesOnANonPodKind) {
  MakeTof();
  scan_["captures"][0]["images"] = {{"cam00", "x.png"}};
  ExpectContains(Error(), {"field 'captures[0].images'", "expected no such field for kind \"tof\"", "found an object"});
}

TEST_F(ScanTest, DuplicateCaptureId) {
  MakePod();
  scan_["captures"][1]["id"] = "h00";
  ExpectContains(Error(), {"scan.json", "field 'captures[1].id'", "expected an id no other capture has",
                           "found \"h00\" again"});
}

TEST_F(ScanTest, EmptyCaptures) {
  MakePod();
  scan_["captures"] = Json::array();
  ExpectContains(Error(), {"scan.json", "field 'captures'", "expected at least one capture", "found an empty list"});
}

TEST_F(ScanTest, WorldFromPodScaled) {
  MakePod();
  scan_["captures"][0]["world_from_pod"] = {2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1};
  ExpectContains(Error(), {"scan.json", "field 'captures[0].world_from_pod'", "expected a rigid transform",
                           "found a matrix where its rotation part is not orthonormal"});
}

TEST_F(ScanTest, WorldFromPodSheared) {
  MakePod();
  scan_["captures"][0]["world_from_pod"] = {1, 0.3, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  ExpectContains(Error(), {"field 'captures[0].world_from_pod'", "expected a rigid transform",
                           "rotation part is not orthonormal"});
}

TEST_F(ScanTest, WorldFromPodReflected) {
  MakePod();
  scan_["captures"][0]["world_from_pod"] = {-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  ExpectContains(Error(), {"field 'captures[0].world_from_pod'", "expected a rigid transform",
                           "determinant -1", "reflection"});
}

TEST_F(ScanTest, WorldFromPodBadLastRow) {
  MakePod();
  scan_["captures"][0]["world_from_pod"] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0.5, 1};
  ExpectContains(Error(), {"field 'captures[0].world_from_pod'", "its last row is (0, 0, 0.5, 1)",
                           "expected (0, 0, 0, 1)"});
}

TEST_F(ScanTest, WorldFromPodWrongCount) {
  MakePod();
  Json m = Identity();
  m.erase(15);
  scan_["captures"][0]["world_from_pod"] = m;
  ExpectContains(Error(), {"field 'captures[0].world_from_pod'", "expected a list of 16 numbers", "found a list of 15"});
}

TEST_F(ScanTest, WorldFromPodNaN) {
  MakePod();
  Json m = Identity();
  m[5] = "NaN";  // JSON cannot hold a NaN number; this is how one reaches a file
  scan_["captures"][0]["world_from_pod"] = m;
  ExpectContains(Error(), {"field 'captures[0].world_from_pod[5]'", "expected a finite number", "found \"NaN\""});
}

TEST_F(ScanTest, WorldFromPodNotAList) {
  MakePod();
  scan_["captures"][0]["world_from_pod"] = "identity";
  ExpectContains(Error(), {"field 'captures[0].world_from_pod'", "expected a list of 16 numbers", "found \"identity\""});
}

TEST_F(ScanTest, WorkspaceMinNotBelowMax) {
  MakePod();
  scan_["workspace"]["max"] = {0.4, 0.4, 0.0};
  ExpectContains(Error(), {"scan.json", "field 'workspace.max'", "expected each coordinate above the one in 'min'",
                           "max[2] = 0"});
}

TEST_F(ScanTest, WorkspaceWrongCount) {
  MakePod();
  scan_["workspace"]["min"] = {0.0, 0.0};
  ExpectContains(Error(), {"field 'workspace.min'", "expected a list of 3 numbers", "found a list of 2"});
}

// ---- kind-specific fields ----

TEST_F(ScanTest, TurntableRigWithTwoCameras) {
  MakeTurntable();
  Json second = rig_["cameras"][0];
  second["name"] = "kinect2";
  rig_["cameras"].push_back(second);
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras'", "expected exactly one camera for a turntable scan", "found 2"});
}

TEST_F(ScanTest, TurntableMissingDepthScale) {
  MakeTurntable();
  scan_["captures"][1].erase("depth_scale");
  ExpectContains(Error(), {"scan.json", "field 'captures[1].depth_scale'", "expected a value", "found nothing"});
}

TEST_F(ScanTest, TurntableNonPositiveDepthScale) {
  MakeTurntable();
  scan_["captures"][0]["depth_scale"] = 0;
  ExpectContains(Error(), {"field 'captures[0].depth_scale'", "expected a positive number", "found 0"});
}

TEST_F(ScanTest, TurntableMissingAngle) {
  MakeTurntable();
  scan_["captures"][0].erase("turntable_deg");
  ExpectContains(Error(), {"field 'captures[0].turntable_deg'", "found nothing"});
}

TEST_F(ScanTest, RgbdNegativeDepthScale) {
  MakeRgbd();
  scan_["captures"][0]["depth_scale"] = -0.001;
  ExpectContains(Error(), {"field 'captures[0].depth_scale'", "expected a positive number", "found -0.001"});
}

TEST_F(ScanTest, TofMissingMount) {
  MakeTof();
  scan_.erase("mount");
  ExpectContains(Error(), {"scan.json", "field 'mount'", "expected {\"height_m\", \"tilt_deg\"} for a tof scan",
                           "found nothing"});
}

TEST_F(ScanTest, TofTiltOutOfRange) {
  MakeTof();
  scan_["mount"]["tilt_deg"] = 120;
  ExpectContains(Error(), {"scan.json", "field 'mount.tilt_deg'", "expected an angle in [-90, 90]", "found 120"});
}

TEST_F(ScanTest, TofNonPositiveMountHeight) {
  MakeTof();
  scan_["mount"]["height_m"] = 0;
  ExpectContains(Error(), {"field 'mount.height_m'", "expected a positive number", "found 0"});
}

TEST_F(ScanTest, StemVideoPatternMatchingNoFrame) {
  MakeStemVideo();
  scan_["captures"][0]["video"] = "pass1/frame_%04d.png";
  ExpectContains(Error(), {"scan.json", "field 'captures[0].video'",
                           "expected a frame pattern matching files from index 0 or 1",
                           "found \"pass1/frame_%04d.png\", which matches no file"});
}

TEST_F(ScanTest, StemVideoPatternThatIsNotOneIntegerConversion) {
  MakeStemVideo();
  // A pattern goes to printf; anything but one integer conversion must be refused, not run.
  for (const std::string pattern : {"pass1/%s.png", "pass1/%05d_%d.png", "pass1/%n.png", "pass1/100%.png"}) {
    scan_["captures"][0]["video"] = pattern;
    ExpectContains(Error(), {"field 'captures[0].video'", "found \"" + pattern + "\""});
  }
  // A literal percent sign written as %% is fine.
  Touch("pass1/50%_00001.png");
  scan_["captures"][0]["video"] = "pass1/50%%_%05d.png";
  const Scan scan = Load();
  EXPECT_EQ(scan.captures[0].video, (dir_ / "pass1/50%%_%05d.png").string());
  const auto files = scan.ReferencedFiles();
  EXPECT_NE(std::find(files.begin(), files.end(), dir_ / "pass1/50%_00001.png"), files.end());
}

TEST_F(ScanTest, StemVideoInAFolderWhosePathHasPercentSigns) {
  const fs::path root = dir_;
  dir_ = root / "moisture 50%s %d";  // printf would read these if the folder joined unescaped
  MakeStemVideo();
  const Scan scan = Load();
  const auto files = scan.ReferencedFiles();
  EXPECT_NE(std::find(files.begin(), files.end(), dir_ / "pass1/00001.png"), files.end());
  EXPECT_NE(std::find(files.begin(), files.end(), dir_ / "pass1/00003.png"), files.end());
  EXPECT_NE(std::find(files.begin(), files.end(), dir_ / "pass2.mp4"), files.end());
  EXPECT_EQ(files.size(), 10u);
  dir_ = root;
}

TEST_F(ScanTest, StemVideoFileDoesNotExist) {
  MakeStemVideo();
  scan_["captures"][1]["video"] = "pass3.mp4";
  ExpectContains(Error(), {"field 'captures[1].video'", "expected an existing file", "found \"pass3.mp4\""});
}

TEST_F(ScanTest, StemVideoNonPositiveFps) {
  MakeStemVideo();
  scan_["captures"][0]["fps"] = 0;
  ExpectContains(Error(), {"field 'captures[0].fps'", "expected a positive number", "found 0"});
}

TEST_F(ScanTest, StemVideoMissingEncoderLog) {
  MakeStemVideo();
  scan_["captures"][0]["encoder"] = "pass1/none.csv";
  ExpectContains(Error(), {"field 'captures[0].encoder'", "expected an existing file"});
}

// ---- rig.json ----

TEST_F(ScanTest, RigWrongFormat) {
  MakePod();
  rig_["format"] = "phenopod.scan";
  ExpectContains(Error("rig.json"), {"rig.json", "field 'format'", "expected \"phenopod.rig\"", "found \"phenopod.scan\""});
}

TEST_F(ScanTest, RigWrongVersion) {
  MakePod();
  rig_["version"] = 0;
  ExpectContains(Error("rig.json"), {"rig.json", "field 'version'", "expected 1", "found 0"});
}

TEST_F(ScanTest, RigInvalidJson) {
  MakePod();
  Write();
  WriteText(dir_ / "rig.json", "{\n\"format\": \"phenopod.rig\"\n\"version\": 1}\n");
  const Failure f = InputErrorOf([&] { LoadScan(dir_); });
  EXPECT_EQ(f.file.filename(), "rig.json");
  ExpectContains(f.message, {"rig.json", "line 3", "invalid JSON"});
}

TEST_F(ScanTest, RigEmptyCameras) {
  MakePod();
  rig_["cameras"] = Json::array();
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras'", "expected at least one camera", "found an empty list"});
}

TEST_F(ScanTest, RigMissingCameras) {
  MakePod();
  rig_.erase("cameras");
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras'", "found nothing"});
}

TEST_F(ScanTest, RigDuplicateCameraName) {
  MakePod();
  rig_["cameras"][2]["name"] = "cam00";
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras[2].name'", "expected a name no other camera has",
                                     "found \"cam00\" again"});
}

TEST_F(ScanTest, RigEmptyCameraName) {
  MakePod();
  rig_["cameras"][1]["name"] = "";
  ExpectContains(Error("rig.json"), {"field 'cameras[1].name'", "expected a camera name", "found an empty string"});
}

TEST_F(ScanTest, RigUnknownModel) {
  MakePod();
  rig_["cameras"][0]["model"] = "FISHEYE";
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras[0].model'", "expected a COLMAP camera model",
                                     "\"OPENCV\"", "found \"FISHEYE\""});
}

TEST_F(ScanTest, RigWrongParamsCountForOpenCV) {
  MakePod();
  rig_["cameras"][0]["params"] = {1000, 1000, 640, 480};
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras[0].params'", "expected a list of 8 numbers",
                                     "found a list of 4"});
}

TEST_F(ScanTest, RigWrongParamsCountForPinhole) {
  MakePod();
  rig_["cameras"][1]["params"] = {1000, 1000, 640, 480, 0.1};
  ExpectContains(Error("rig.json"), {"field 'cameras[1].params'", "expected a list of 4 numbers", "found a list of 5"});
}

TEST_F(ScanTest, RigNonPositiveWidth) {
  MakePod();
  rig_["cameras"][0]["width"] = 0;
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras[0].width'", "expected a positive image width", "found 0"});
}

TEST_F(ScanTest, RigNonPositiveHeight) {
  MakePod();
  rig_["cameras"][1]["height"] = -960;
  ExpectContains(Error("rig.json"), {"field 'cameras[1].height'", "expected a positive image height", "found -960"});
}

TEST_F(ScanTest, RigWidthNotAnInteger) {
  MakePod();
  rig_["cameras"][0]["width"] = 1280.5;
  ExpectContains(Error("rig.json"), {"field 'cameras[0].width'", "expected an integer", "found 1280.5"});
}

TEST_F(ScanTest, RigWidthOutOfIntRange) {
  MakePod();
  rig_["cameras"][0]["width"] = 4294967297LL;  // would narrow to 1
  ExpectContains(Error("rig.json"), {"field 'cameras[0].width'", "found 4294967297"});
}

TEST_F(ScanTest, RigNonPositiveFocalLength) {
  MakePod();
  rig_["cameras"][0]["params"][0] = 0;
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras[0].params[0]'", "expected a positive focal length", "found 0"});
}

TEST_F(ScanTest, RigNonPositiveSecondFocalLength) {
  MakePod();
  rig_["cameras"][1]["params"][1] = -1000;  // PINHOLE: fx fy cx cy
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras[1].params[1]'", "expected a positive focal length", "found -1000"});
}

TEST_F(ScanTest, RigSimpleModelsHaveOneFocalLength) {
  MakePod();
  // SIMPLE_RADIAL is f cx cy k: params[1] is cx, and 0 is a legal (if odd) principal point.
  rig_["cameras"][2]["params"] = {800, 0, 240, 0.01};
  EXPECT_EQ(Load().rig->cameras[2].params->size(), 4u);
}

TEST_F(ScanTest, RigNonRigidPodFromCamera) {
  MakePod();
  rig_["cameras"][1]["pod_from_camera"] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1.5, 0, 0, 0, 0, 1};
  ExpectContains(Error("rig.json"), {"rig.json", "field 'cameras[1].pod_from_camera'", "expected a rigid transform",
                                     "not orthonormal"});
}

TEST_F(ScanTest, LoadRigDirectly) {
  MakePod();
  Write();
  const Rig rig = LoadRig(dir_ / "rig.json");
  EXPECT_EQ(rig.cameras.size(), 3u);
  EXPECT_EQ(rig.file, dir_ / "rig.json");
  const Failure f = InputErrorOf([&] { LoadRig(dir_ / "nope.json"); });
  ExpectContains(f.message, {"nope.json", "does not exist"});
}

}  // namespace
}  // namespace phenopod
