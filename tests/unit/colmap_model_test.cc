// Tests for colmap_model (reconstruct/colmap_model.h): COLMAP 3.8's sparse text model and its
// dense-workspace maps. Round trips of every camera model, of images with and without
// observations and of points with tracks; the exact text COLMAP 3.8 writes (the known answers
// below are what `colmap model_converter` printed for the same model); the pose convention
// against a known rotation; dense maps byte by byte; one test per kind of malformed input, each an
// InputError naming the file and the line or byte offset; and, where the colmap binary exists, a
// round trip through COLMAP's own binary format and COLMAP's stereo_fusion reading our dense maps.

#include "phenopod/reconstruct/colmap_model.h"

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <stdlib.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "phenopod/core/error.h"

namespace phenopod {
namespace {

namespace fs = std::filesystem;

// Our text round trip is exact for every double except the quaternion, which the reader divides
// by its (parsed) norm again: that may move it by an ulp.
constexpr double kExact = 0.0;
constexpr double kQuaternionRoundTripTolerance = 1e-15;
// Through COLMAP: it parses text with std::stold (long double, then rounded to double), so a value
// may differ from ours in its last bit; values here are below 1e4 in magnitude except one 1e20.
constexpr double kColmapRelativeTolerance = 1e-15;
constexpr double kPoseTolerance = 1e-12;

// ---------------------------------------------------------------------------------------------
// Helpers

using test::ReadBytes;
using test::WriteBytes;

std::string FloatBytes(const std::vector<float>& values) {
  std::string bytes;
  for (float v : values) {
    uint32_t bits;
    std::memcpy(&bits, &v, sizeof(bits));
    for (int i = 0; i < 4; ++i) bytes += static_cast<char>((bits >> (8 * i)) & 0xFF);  // little end
  }
  return bytes;
}

uint32_t Bits(float v) {
  uint32_t bits;
  std::memcpy(&bits, &v, sizeof(bits));
  return bits;
}

class TempDirTest : public ::testing::Test {
 protected:
  test::TempDir temp_;
  fs::path dir_ = temp_.path();
};

Eigen::Quaterniond AxisAngle(double angle, const Eigen::Vector3d& axis) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle, axis.normalized()));
}

SparseCamera Camera(int id, CameraModel model, int width, int height, std::vector<double> params) {
  SparseCamera c;
  c.camera_id = id;
  c.intrinsics.model = model;
  c.intrinsics.width = width;
  c.intrinsics.height = height;
  c.intrinsics.params = std::move(params);
  return c;
}

// Every camera model, an image with observations (some without a 3-D point), one whose only
// observation has a 3-D point and one without any; points with long, short and empty tracks.
SparseModel SampleModel() {
  SparseModel m;
  for (SparseCamera c :
       {Camera(1, CameraModel::kSimplePinhole, 640, 480, {500.25, 320.5, 240.5}),
        Camera(2, CameraModel::kPinhole, 1280, 960, {1000.1, 1000.2, 640.3, 480.4}),
        Camera(3, CameraModel::kSimpleRadial, 800, 600, {700, 400, 300, -0.0123456789012345}),
        Camera(4, CameraModel::kRadial, 800, 600, {700, 400, 300, 0.1, 1.0 / 3.0}),
        Camera(5, CameraModel::kOpenCV, 1280, 960,
               {1100.5, 1101.5, 639.5, 479.5, -0.05, 0.001, 1e-5, -2e-5})})
    m.cameras[c.camera_id] = c;

  SparseImage a;
  a.image_id = 1;
  a.camera_id = 5;
  a.name = "h00/cam00.png";
  a.camera_from_world_rotation = AxisAngle(0.3, {1, 2, 3});
  a.camera_from_world_translation = {0.1, -0.2, 1.5};
  a.points2d = {{100.5, 200.25}, {300, 400}, {10.125, 20.0625}};
  a.point3d_ids = {7, -1, 8};
  SparseImage b;
  b.image_id = 2;
  b.camera_id = 2;
  b.name = "h00/cam01.png";
  b.camera_from_world_rotation = AxisAngle(-1.2, {0, 1, 0});
  b.camera_from_world_translation = {-0.5, 0.25, 2.0 / 3.0};
  b.points2d = {{50.5, 60.5}};
  b.point3d_ids = {7};
  SparseImage c;
  c.image_id = 3;
  c.camera_id = 1;
  c.name = "h01/cam00.png";
  for (const SparseImage& image : {a, b, c}) m.images[image.image_id] = image;

  SparsePoint p7;
  p7.point3d_id = 7;
  p7.xyz = {0.1, 0.2, 0.3};
  p7.r = 10, p7.g = 20, p7.b = 30;
  p7.error = 0.75;
  p7.track = {{1, 0}, {2, 0}};
  SparsePoint p8;
  p8.point3d_id = 8;
  p8.xyz = {-1.5, 2.5e-3, 12};
  p8.r = 255, p8.g = 0, p8.b = 128;
  p8.error = 1.0 / 3.0;
  p8.track = {{1, 2}};
  SparsePoint p9;
  p9.point3d_id = 9;
  p9.xyz = {1, 1, 1};
  p9.error = -1;  // COLMAP's "not computed"
  for (const SparsePoint& point : {p7, p8, p9}) m.points[point.point3d_id] = point;
  return m;
}

void ExpectNear(double expected, double actual, double relative_tolerance,
                const std::string& what) {
  EXPECT_NEAR(expected, actual, relative_tolerance * std::max(1.0, std::abs(expected))) << what;
}

void ExpectModelsNear(const SparseModel& expected, const SparseModel& actual, double tolerance,
                      double quaternion_tolerance) {
  ASSERT_EQ(expected.cameras.size(), actual.cameras.size());
  for (const auto& [id, e] : expected.cameras) {
    ASSERT_EQ(actual.cameras.count(id), 1u) << "camera " << id;
    const SparseCamera& a = actual.cameras.at(id);
    EXPECT_EQ(a.camera_id, id);
    EXPECT_EQ(a.intrinsics.model, e.intrinsics.model) << "camera " << id;
    EXPECT_EQ(a.intrinsics.width, e.intrinsics.width);
    EXPECT_EQ(a.intrinsics.height, e.intrinsics.height);
    ASSERT_EQ(a.intrinsics.params.size(), e.intrinsics.params.size()) << "camera " << id;
    for (size_t i = 0; i < e.intrinsics.params.size(); ++i)
      ExpectNear(e.intrinsics.params[i], a.intrinsics.params[i], tolerance,
                 "camera " + std::to_string(id) + " param " + std::to_string(i));
  }
  ASSERT_EQ(expected.images.size(), actual.images.size());
  for (const auto& [id, e] : expected.images) {
    ASSERT_EQ(actual.images.count(id), 1u) << "image " << id;
    const SparseImage& a = actual.images.at(id);
    const std::string what = "image " + std::to_string(id);
    EXPECT_EQ(a.image_id, id);
    EXPECT_EQ(a.camera_id, e.camera_id) << what;
    EXPECT_EQ(a.name, e.name) << what;
    const Eigen::Vector4d eq = e.camera_from_world_rotation.normalized().coeffs();
    const Eigen::Vector4d aq = a.camera_from_world_rotation.coeffs();
    for (int i = 0; i < 4; ++i) ExpectNear(eq[i], aq[i], quaternion_tolerance, what + " q");
    for (int i = 0; i < 3; ++i)
      ExpectNear(e.camera_from_world_translation[i], a.camera_from_world_translation[i], tolerance,
                 what + " t");
    ASSERT_EQ(a.points2d.size(), e.points2d.size()) << what;
    ASSERT_EQ(a.point3d_ids.size(), e.point3d_ids.size()) << what;
    for (size_t i = 0; i < e.points2d.size(); ++i) {
      ExpectNear(e.points2d[i].x(), a.points2d[i].x(), tolerance, what + " x");
      ExpectNear(e.points2d[i].y(), a.points2d[i].y(), tolerance, what + " y");
      EXPECT_EQ(a.point3d_ids[i], e.point3d_ids[i]) << what << " point " << i;
    }
  }
  ASSERT_EQ(expected.points.size(), actual.points.size());
  for (const auto& [id, e] : expected.points) {
    ASSERT_EQ(actual.points.count(id), 1u) << "point " << id;
    const SparsePoint& a = actual.points.at(id);
    const std::string what = "point " + std::to_string(id);
    EXPECT_EQ(a.point3d_id, id);
    for (int i = 0; i < 3; ++i) ExpectNear(e.xyz[i], a.xyz[i], tolerance, what + " xyz");
    EXPECT_EQ(a.r, e.r) << what;
    EXPECT_EQ(a.g, e.g) << what;
    EXPECT_EQ(a.b, e.b) << what;
    ExpectNear(e.error, a.error, tolerance, what + " error");
    ASSERT_EQ(a.track.size(), e.track.size()) << what;
    for (size_t i = 0; i < e.track.size(); ++i) {
      EXPECT_EQ(a.track[i].image_id, e.track[i].image_id) << what;
      EXPECT_EQ(a.track[i].point2d_index, e.track[i].point2d_index) << what;
    }
  }
}

// ---------------------------------------------------------------------------------------------
// The known answer: a small model and the three files exactly as COLMAP 3.8 writes them
// (`colmap model_converter` TXT output for this model, copied verbatim, including the trailing
// space COLMAP leaves after ERROR for a point with an empty track).

const char kCamerasTxt[] =
    "# Camera list with one line of data per camera:\n"
    "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
    "# Number of cameras: 2\n"
    "1 PINHOLE 640 480 500 501 320 240\n"
    "2 OPENCV 640 480 500 501 320 240 0.10000000000000001 -0.01 0.001 0.002\n";
const char kImagesTxt[] =
    "# Image list with two lines of data per image:\n"
    "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
    "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
    "# Number of images: 2, mean observations per image: 0.5\n"
    "1 1 0 0 0 0.10000000000000001 0.20000000000000001 0.29999999999999999 1 a/img1.png\n"
    "10 20 5 11.5 21.5 -1\n"
    "2 0.70710678118654757 0 0.70710678118654757 0 1 2 3 2 img2.png\n"
    "\n";
const char kPointsTxt[] =
    "# 3D point list with one line of data per point:\n"
    "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
    "# Number of points: 2, mean track length: 0.5\n"
    "5 1 2 3 255 0 10 0.5 1 0\n"
    "6 -1.0000000000000001e-05 0 1e+20 1 2 3 -1 \n";

SparseModel KnownModel() {
  SparseModel m;
  m.cameras[1] = Camera(1, CameraModel::kPinhole, 640, 480, {500, 501, 320, 240});
  m.cameras[2] =
      Camera(2, CameraModel::kOpenCV, 640, 480, {500, 501, 320, 240, 0.1, -0.01, 0.001, 0.002});
  SparseImage a;
  a.image_id = 1;
  a.camera_id = 1;
  a.name = "a/img1.png";
  a.camera_from_world_translation = {0.1, 0.2, 0.3};
  a.points2d = {{10, 20}, {11.5, 21.5}};
  a.point3d_ids = {5, -1};
  SparseImage b;
  b.image_id = 2;
  b.camera_id = 2;
  b.name = "img2.png";
  b.camera_from_world_rotation = Eigen::Quaterniond(0.70710678118654757, 0, 0.70710678118654757, 0);
  b.camera_from_world_translation = {1, 2, 3};
  m.images[1] = a;
  m.images[2] = b;
  SparsePoint p5;
  p5.point3d_id = 5;
  p5.xyz = {1, 2, 3};
  p5.r = 255, p5.g = 0, p5.b = 10;
  p5.error = 0.5;
  p5.track = {{1, 0}};
  SparsePoint p6;
  p6.point3d_id = 6;
  p6.xyz = {-1e-5, 0, 1e20};
  p6.r = 1, p6.g = 2, p6.b = 3;
  p6.error = -1;
  m.points[5] = p5;
  m.points[6] = p6;
  return m;
}

// ---------------------------------------------------------------------------------------------
// Round trips and the exact text

class ColmapModelText : public TempDirTest {};

TEST_F(ColmapModelText, RoundTripsEveryCameraModel) {
  const SparseModel model = SampleModel();
  WriteSparseModelText(dir_, model);
  const SparseModel read = ReadSparseModelText(dir_);
  ASSERT_EQ(read.cameras.size(), 5u);
  const CameraModel expected_models[] = {CameraModel::kSimplePinhole, CameraModel::kPinhole,
                                         CameraModel::kSimpleRadial, CameraModel::kRadial,
                                         CameraModel::kOpenCV};
  for (int id = 1; id <= 5; ++id) {
    const SparseCamera& c = read.cameras.at(id);
    EXPECT_EQ(c.intrinsics.model, expected_models[id - 1]);
    EXPECT_EQ(c.intrinsics.params, model.cameras.at(id).intrinsics.params) << "bit-exact params";
    EXPECT_EQ(c.intrinsics.width, model.cameras.at(id).intrinsics.width);
    EXPECT_EQ(c.intrinsics.height, model.cameras.at(id).intrinsics.height);
  }
  // The lines name COLMAP's models.
  const std::string text = ReadBytes(dir_ / "cameras.txt");
  for (const char* line :
       {"\n1 SIMPLE_PINHOLE 640 480 500.25 320.5 240.5\n",
        "\n4 RADIAL 800 600 700 400 300 0.10000000000000001 0.33333333333333331\n"})
    EXPECT_NE(text.find(line), std::string::npos) << line << " in\n" << text;
}

TEST_F(ColmapModelText, RoundTripsImagesWithAndWithoutObservations) {
  const SparseModel model = SampleModel();
  WriteSparseModelText(dir_, model);
  const SparseModel read = ReadSparseModelText(dir_);
  ExpectModelsNear(model, read, kExact, kQuaternionRoundTripTolerance);
  EXPECT_EQ(read.images.at(1).point3d_ids, (std::vector<int64_t>{7, -1, 8}));
  EXPECT_TRUE(read.images.at(3).points2d.empty());
  EXPECT_TRUE(read.images.at(3).point3d_ids.empty());
  // The image without observations has an empty second line.
  const std::string text = ReadBytes(dir_ / "images.txt");
  EXPECT_NE(text.find(" 1 h01/cam00.png\n\n"), std::string::npos) << text;
}

TEST_F(ColmapModelText, RoundTripsPointsWithTracks) {
  const SparseModel model = SampleModel();
  WriteSparseModelText(dir_, model);
  const SparseModel read = ReadSparseModelText(dir_);
  ASSERT_EQ(read.points.size(), 3u);
  EXPECT_EQ(read.points.at(7).track.size(), 2u);
  EXPECT_EQ(read.points.at(8).track.size(), 1u);
  EXPECT_TRUE(read.points.at(9).track.empty());
  EXPECT_EQ(read.points.at(8).error, 1.0 / 3.0);
  EXPECT_EQ(read.points.at(9).error, -1.0);
  ExpectModelsNear(model, read, kExact, kQuaternionRoundTripTolerance);
}

TEST_F(ColmapModelText, WritesExactlyWhatColmapWrites) {
  WriteSparseModelText(dir_, KnownModel());
  EXPECT_EQ(ReadBytes(dir_ / "cameras.txt"), kCamerasTxt);
  EXPECT_EQ(ReadBytes(dir_ / "images.txt"), kImagesTxt);
  EXPECT_EQ(ReadBytes(dir_ / "points3D.txt"), kPointsTxt);
  // Written atomically: no temporary is left behind.
  size_t files = 0;
  for (const auto& entry : fs::directory_iterator(dir_)) {
    (void)entry;
    ++files;
  }
  EXPECT_EQ(files, 3u);
}

TEST_F(ColmapModelText, ReadsColmapsTextIntoKnownValues) {
  WriteBytes(dir_ / "cameras.txt", kCamerasTxt);
  WriteBytes(dir_ / "images.txt", kImagesTxt);
  WriteBytes(dir_ / "points3D.txt", kPointsTxt);
  const SparseModel read = ReadSparseModelText(dir_);
  ExpectModelsNear(KnownModel(), read, kExact, kQuaternionRoundTripTolerance);
  EXPECT_EQ(read.images.at(2).camera_from_world_rotation.w(), 0.70710678118654757);
  EXPECT_EQ(read.images.at(2).camera_from_world_rotation.y(), 0.70710678118654757);
  EXPECT_EQ(read.points.at(6).xyz.z(), 1e20);
}

TEST_F(ColmapModelText, AcceptsCommentsBlankLinesTabsAndCrlf) {
  WriteBytes(dir_ / "cameras.txt",
             "# comment\r\n\r\n  1\tPINHOLE 640 480 500 501 320 240  \r\n# end\r\n");
  WriteBytes(
      dir_ / "images.txt",
      "# c\n\n1 1 0 0 0 0 0 0 1 a.png\r\n1 2 -1\r\n\n# between\n2 1 0 0 0 0 0 0 1 b.png\n\r\n");
  WriteBytes(dir_ / "points3D.txt", "");
  const SparseModel read = ReadSparseModelText(dir_);
  ASSERT_EQ(read.cameras.size(), 1u);
  EXPECT_EQ(read.cameras.at(1).intrinsics.params, (std::vector<double>{500, 501, 320, 240}));
  ASSERT_EQ(read.images.size(), 2u);
  EXPECT_EQ(read.images.at(1).points2d.size(), 1u);
  EXPECT_EQ(read.images.at(2).name, "b.png");
  EXPECT_TRUE(read.images.at(2).points2d.empty());  // its second line holds only "\r"
}

TEST_F(ColmapModelText, NormalisesANearlyUnitQuaternion) {
  WriteBytes(dir_ / "cameras.txt", kCamerasTxt);
  // Norm 1.000002: within kColmapQuaternionNormTolerance.
  WriteBytes(dir_ / "images.txt", "1 0.6000012 0.8000016 0 0 0 0 0 1 a.png\n\n");
  WriteBytes(dir_ / "points3D.txt", "");
  const SparseModel read = ReadSparseModelText(dir_);
  const Eigen::Quaterniond q = read.images.at(1).camera_from_world_rotation;
  EXPECT_NEAR(q.norm(), 1.0, kQuaternionRoundTripTolerance);
  EXPECT_NEAR(q.w(), 0.6, kQuaternionRoundTripTolerance);
  EXPECT_NEAR(q.x(), 0.8, kQuaternionRoundTripTolerance);
}

TEST_F(ColmapModelText, WriterRefusesModelsTheReaderWouldReject) {
  const fs::path out = dir_ / "sparse";
  const auto expect_refused = [&](const std::function<void(SparseModel&)>& spoil,
                                  const std::string& reason) {
    SparseModel m = SampleModel();
    spoil(m);
    try {
      WriteSparseModelText(out, m);
      ADD_FAILURE() << "no error for: " << reason;
    } catch (const InternalError& e) {
      EXPECT_NE(std::string(e.what()).find(reason), std::string::npos) << e.what();
    }
    EXPECT_FALSE(fs::exists(out / "cameras.txt")) << reason;
  };
  expect_refused([](SparseModel& m) { m.images.at(1).name = "h00/cam 00.png"; }, "whitespace");
  expect_refused([](SparseModel& m) { m.images.at(1).name.clear(); }, "whitespace");
  expect_refused([](SparseModel& m) { m.images.at(2).camera_id = 42; }, "uses camera 42");
  expect_refused([](SparseModel& m) { m.cameras.at(5).intrinsics.params.pop_back(); },
                 "takes 8 parameters, got 7");
  expect_refused([](SparseModel& m) { m.cameras.at(2).camera_id = 3; }, "has camera_id 3");
  expect_refused([](SparseModel& m) { m.points.at(7).xyz.x() = std::nan(""); }, "non-finite");
  expect_refused(
      [](SparseModel& m) { m.images.at(1).camera_from_world_rotation.coeffs().setZero(); },
      "zero or non-finite quaternion");
  expect_refused(
      [](SparseModel& m) {
        m.points.at(8).track.push_back({3, 0});
      },
      "is not a 2-D point of that image");
  expect_refused([](SparseModel& m) { m.points.at(8).track.clear(); },
                 "whose track does not list it");
  expect_refused([](SparseModel& m) { m.images.at(2).point3d_ids.push_back(-1); }, "point3d_ids");
}

// ---------------------------------------------------------------------------------------------
// Malformed text, one test each: the valid known files with one line replaced.

class ColmapModelMalformed : public TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    WriteBytes(dir_ / "cameras.txt", kCamerasTxt);
    WriteBytes(dir_ / "images.txt", kImagesTxt);
    WriteBytes(dir_ / "points3D.txt", kPointsTxt);
  }

  // Replaces line `line` (1-based) of `file` with `text`.
  void ReplaceLine(const std::string& file, int line, const std::string& text) {
    std::istringstream in(ReadBytes(dir_ / file));
    std::string out, l;
    for (int n = 1; std::getline(in, l); ++n) out += (n == line ? text : l) + "\n";
    WriteBytes(dir_ / file, out);
  }

  // Reading must fail with an InputError that starts "<folder>/<file>: line <line>: " and
  // contains `reason`.
  void ExpectFails(const std::string& file, int line, const std::string& reason) {
    try {
      ReadSparseModelText(dir_);
      ADD_FAILURE() << "no error; expected " << file << " line " << line << ": " << reason;
    } catch (const InputError& e) {
      const std::string message = e.what();
      EXPECT_EQ(e.file(), dir_ / file) << message;
      const std::string prefix = (dir_ / file).string() + ": line " + std::to_string(line) + ": ";
      EXPECT_EQ(message.rfind(prefix, 0), 0u) << message << "\nexpected prefix " << prefix;
      EXPECT_NE(message.find(reason), std::string::npos) << message << "\nexpected " << reason;
    }
  }
};

TEST_F(ColmapModelMalformed, CameraWithTooFewFields) {
  ReplaceLine("cameras.txt", 4, "1 PINHOLE 640");
  ExpectFails("cameras.txt", 4, "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[], found 3 fields");
}

TEST_F(ColmapModelMalformed, CameraParameterNotANumber) {
  ReplaceLine("cameras.txt", 4, "1 PINHOLE 640 480 500 5O1 320 240");
  ExpectFails("cameras.txt", 4, "PARAMS[1] must be a finite number, found '5O1'");
}

TEST_F(ColmapModelMalformed, CameraParameterNotFinite) {
  ReplaceLine("cameras.txt", 4, "1 PINHOLE 640 480 500 nan 320 240");
  ExpectFails("cameras.txt", 4, "PARAMS[1] must be a finite number, found 'nan'");
}

TEST_F(ColmapModelMalformed, CameraWidthNotAPositiveInteger) {
  ReplaceLine("cameras.txt", 5, "2 OPENCV 640.5 480 500 501 320 240 0.1 -0.01 0.001 0.002");
  ExpectFails("cameras.txt", 5, "WIDTH must be an integer in [1, 2147483647], found '640.5'");
}

TEST_F(ColmapModelMalformed, UnknownCameraModel) {
  ReplaceLine("cameras.txt", 4, "1 FULL_OPENCV 640 480 500 501 320 240 0 0 0 0 0 0 0 0");
  ExpectFails("cameras.txt", 4, "unsupported camera model 'FULL_OPENCV'");
}

TEST_F(ColmapModelMalformed, WrongParameterCount) {
  ReplaceLine("cameras.txt", 5, "2 OPENCV 640 480 500 501 320 240 0.1");
  ExpectFails("cameras.txt", 5, "camera model OPENCV takes 8 parameters, found 5");
}

TEST_F(ColmapModelMalformed, DuplicateCameraId) {
  ReplaceLine("cameras.txt", 5, "1 OPENCV 640 480 500 501 320 240 0.1 -0.01 0.001 0.002");
  ExpectFails("cameras.txt", 5, "duplicate CAMERA_ID 1 (first on line 4)");
}

TEST_F(ColmapModelMalformed, ImageNameWithASpace) {
  ReplaceLine("images.txt", 5, "1 1 0 0 0 0.1 0.2 0.3 1 a/img 1.png");
  ExpectFails("images.txt", 5, "found 11 fields (COLMAP image names cannot contain spaces)");
}

TEST_F(ColmapModelMalformed, ImagePoseNotANumber) {
  ReplaceLine("images.txt", 5, "1 1 0 0 0 0.1 0.2 0,3 1 a/img1.png");
  ExpectFails("images.txt", 5, "TZ must be a finite number, found '0,3'");
}

TEST_F(ColmapModelMalformed, NonUnitQuaternion) {
  ReplaceLine("images.txt", 5, "1 2 0 0 0 0.1 0.2 0.3 1 a/img1.png");
  ExpectFails("images.txt", 5,
              "the quaternion (QW QX QY QZ) has norm 2; expected a unit quaternion");
}

TEST_F(ColmapModelMalformed, DuplicateImageId) {
  ReplaceLine("images.txt", 7, "1 0.70710678118654757 0 0.70710678118654757 0 1 2 3 2 img2.png");
  ExpectFails("images.txt", 7, "duplicate IMAGE_ID 1 (first on line 5)");
}

TEST_F(ColmapModelMalformed, DuplicateImageName) {
  ReplaceLine("images.txt", 7, "2 0.70710678118654757 0 0.70710678118654757 0 1 2 3 2 a/img1.png");
  ExpectFails("images.txt", 7, "duplicate image NAME 'a/img1.png' (first on line 5)");
}

TEST_F(ColmapModelMalformed, ImageWithUnknownCamera) {
  ReplaceLine("images.txt", 7, "2 0.70710678118654757 0 0.70710678118654757 0 1 2 3 9 img2.png");
  ExpectFails("images.txt", 7, "CAMERA_ID 9 is not in cameras.txt");
}

TEST_F(ColmapModelMalformed, ImageWithoutItsSecondLine) {
  std::string text = kImagesTxt;
  text.pop_back();  // the empty POINTS2D line of image 2 (line 8)
  WriteBytes(dir_ / "images.txt", text);
  ExpectFails("images.txt", 7, "image 2 has no second line");
}

TEST_F(ColmapModelMalformed, Points2DNotInTriples) {
  ReplaceLine("images.txt", 6, "10 20 5 11.5");
  ExpectFails("images.txt", 6, "expected POINTS2D[] as X Y POINT3D_ID triples, found 4 fields");
}

TEST_F(ColmapModelMalformed, NegativePoint3DIdOtherThanMinusOne) {
  ReplaceLine("images.txt", 6, "10 20 5 11.5 21.5 -2");
  ExpectFails("images.txt", 6, "point 1 POINT3D_ID (-1 for none) must be an integer in [-1, ");
}

TEST_F(ColmapModelMalformed, ObservationOfAPointThatDoesNotExist) {
  ReplaceLine("images.txt", 6, "10 20 5 11.5 21.5 99");
  ExpectFails("images.txt", 6,
              "point 1 of image 1 observes POINT3D_ID 99, which is not in points3D.txt");
}

TEST_F(ColmapModelMalformed, ObservationMissingFromThePointsTrack) {
  ReplaceLine("images.txt", 6, "10 20 5 11.5 21.5 6");  // point 6 has an empty track
  ExpectFails("images.txt", 6,
              "observes POINT3D_ID 6, but that point's track in points3D.txt does not list this "
              "observation");
}

TEST_F(ColmapModelMalformed, PointWithAnOddTrack) {
  ReplaceLine("points3D.txt", 4, "5 1 2 3 255 0 10 0.5 1");
  ExpectFails("points3D.txt", 4, "found 9 fields");
}

TEST_F(ColmapModelMalformed, PointCoordinateNotANumber) {
  ReplaceLine("points3D.txt", 4, "5 1,5 2 3 255 0 10 0.5 1 0");
  ExpectFails("points3D.txt", 4, "X must be a finite number, found '1,5'");
}

TEST_F(ColmapModelMalformed, PointColourOutOfRange) {
  ReplaceLine("points3D.txt", 4, "5 1 2 3 256 0 10 0.5 1 0");
  ExpectFails("points3D.txt", 4, "R must be an integer in [0, 255], found '256'");
}

TEST_F(ColmapModelMalformed, DuplicatePointId) {
  ReplaceLine("points3D.txt", 5, "5 -1.0000000000000001e-05 0 1e+20 1 2 3 -1");
  ExpectFails("points3D.txt", 5, "duplicate POINT3D_ID 5 (first on line 4)");
}

TEST_F(ColmapModelMalformed, TrackReferencingAnUnknownImage) {
  ReplaceLine("points3D.txt", 4, "5 1 2 3 255 0 10 0.5 3 0");
  ExpectFails("points3D.txt", 4,
              "track element 0 refers to IMAGE_ID 3, which is not in images.txt");
}

TEST_F(ColmapModelMalformed, TrackReferencingAPointIndexOutOfRange) {
  ReplaceLine("points3D.txt", 4, "5 1 2 3 255 0 10 0.5 1 2");
  ExpectFails("points3D.txt", 4, "refers to POINT2D_IDX 2 of image 1, which has 2 2-D points");
}

TEST_F(ColmapModelMalformed, TrackDisagreeingWithTheImage) {
  ReplaceLine("points3D.txt", 4, "5 1 2 3 255 0 10 0.5 1 1");
  ExpectFails("points3D.txt", 4, "images.txt gives that 2-D point no 3-D point, not 5");
}

TEST_F(ColmapModelMalformed, TrackListingAnObservationTwice) {
  ReplaceLine("points3D.txt", 4, "5 1 2 3 255 0 10 0.5 1 0 1 0");
  ExpectFails("points3D.txt", 4, "track element 1 (image 1, point 0) is listed twice");
}

TEST_F(ColmapModelMalformed, MissingFile) {
  fs::remove(dir_ / "points3D.txt");
  try {
    ReadSparseModelText(dir_);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), dir_ / "points3D.txt") << e.what();
  }
}

// ---------------------------------------------------------------------------------------------
// Poses

TEST(ColmapModelPose, WorldFromCameraOfAKnownRotation) {
  // camera_from_world: 90 degrees about z, then t = (1, 2, 3).
  SparseImage image;
  image.camera_from_world_rotation = Eigen::Quaterniond(std::sqrt(0.5), 0, 0, std::sqrt(0.5));
  image.camera_from_world_translation = {1, 2, 3};
  // x_camera = R x_world + t: world (1, 0, 0) -> R gives (0, 1, 0) -> camera (1, 3, 3).
  const Eigen::Matrix4d world_from_camera = image.WorldFromCamera();
  Eigen::Matrix4d expected;
  expected << 0, 1, 0, -2,  //
      -1, 0, 0, 1,          //
      0, 0, 1, -3,          //
      0, 0, 0, 1;
  EXPECT_TRUE(world_from_camera.isApprox(expected, kPoseTolerance)) << world_from_camera;
  EXPECT_LT((world_from_camera * Eigen::Vector4d(1, 3, 3, 1) - Eigen::Vector4d(1, 0, 0, 1)).norm(),
            kPoseTolerance);
}

TEST(ColmapModelPose, SetWorldFromCameraRoundTrips) {
  Eigen::Matrix4d world_from_camera = Eigen::Matrix4d::Identity();
  world_from_camera.topLeftCorner<3, 3>() = AxisAngle(2.5, {-1, 0.5, 2}).toRotationMatrix();
  world_from_camera.topRightCorner<3, 1>() = Eigen::Vector3d(0.3, -1.25, 1.8);
  SparseImage image;
  image.SetWorldFromCamera(world_from_camera);
  EXPECT_NEAR(image.camera_from_world_rotation.norm(), 1.0, kPoseTolerance);
  // The camera centre in the world is world_from_camera's translation: R c + t = 0.
  const Eigen::Vector3d centre(0.3, -1.25, 1.8);
  EXPECT_LT(
      (image.camera_from_world_rotation * centre + image.camera_from_world_translation).norm(),
      kPoseTolerance);
  EXPECT_LT((image.WorldFromCamera() - world_from_camera).cwiseAbs().maxCoeff(), kPoseTolerance);
}

TEST(ColmapModelPose, SetWorldFromCameraRefusesANonRigidMatrix) {
  Eigen::Matrix4d scaled = Eigen::Matrix4d::Identity();
  scaled(0, 0) = 2;
  SparseImage image;
  EXPECT_THROW(image.SetWorldFromCamera(scaled), InternalError);
}

// ---------------------------------------------------------------------------------------------
// Through the real COLMAP binary: our text -> COLMAP binary -> COLMAP text -> our reader, and
// COLMAP's text compared with ours record by record (COLMAP's order follows its hash maps).

bool ColmapAvailable() {
  return std::system("command -v colmap >/dev/null 2>&1") == 0;
}

// Header comment lines, and the data records (lines_per_record lines each) sorted.
std::pair<std::vector<std::string>, std::vector<std::string>> Records(const std::string& text,
                                                                      int lines_per_record) {
  std::vector<std::string> header, records;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line[0] == '#') {
      header.push_back(line);
      continue;
    }
    std::string record = line;
    for (int i = 1; i < lines_per_record && std::getline(in, line); ++i) record += "\n" + line;
    records.push_back(record);
  }
  std::sort(records.begin(), records.end());
  return {header, records};
}

class ColmapModelColmapBinary : public TempDirTest {};

TEST_F(ColmapModelColmapBinary, ModelConverterRoundTrip) {
  if (!ColmapAvailable()) GTEST_SKIP() << "colmap binary not on PATH";
  const SparseModel model = SampleModel();
  const fs::path a = dir_ / "A", b = dir_ / "B", c = dir_ / "C";
  WriteSparseModelText(a, model);
  fs::create_directories(b);
  fs::create_directories(c);
  const auto convert = [&](const fs::path& in, const fs::path& out, const char* type) {
    const std::string command = "QT_QPA_PLATFORM=offscreen colmap model_converter --input_path '" +
                                in.string() + "' --output_path '" + out.string() +
                                "' --output_type " + type + " >'" + (dir_ / "log.txt").string() +
                                "' 2>&1";
    ASSERT_EQ(std::system(command.c_str()), 0) << command << "\n" << ReadBytes(dir_ / "log.txt");
  };
  convert(a, b, "BIN");
  ASSERT_TRUE(fs::exists(b / "images.bin"));
  convert(b, c, "TXT");
  const SparseModel read = ReadSparseModelText(c);
  ExpectModelsNear(model, read, kColmapRelativeTolerance, kColmapRelativeTolerance);
  // COLMAP's text is ours, header and every record (in COLMAP's order, which follows its hash
  // maps, hence the sorting); quaternions included, since COLMAP's renormalisation of our
  // normalised quaternions and its long-double parsing leave these values unchanged.
  const std::pair<const char*, int> files[] = {
      {"cameras.txt", 1}, {"images.txt", 2}, {"points3D.txt", 1}};
  for (const auto& [file, lines] : files)
    EXPECT_EQ(Records(ReadBytes(a / file), lines), Records(ReadBytes(c / file), lines)) << file;
}

// ---------------------------------------------------------------------------------------------
// Dense maps

class DenseMapIo : public TempDirTest {};

TEST_F(DenseMapIo, RoundTripsOneChannelExactly) {
  DenseMap map;
  map.width = 5;
  map.height = 4;
  map.channels = 1;
  for (int i = 0; i < 20; ++i) map.values.push_back(0.1f * static_cast<float>(i) - 0.7f);
  map.values[0] = -0.0f;
  map.values[1] = std::numeric_limits<float>::denorm_min();
  map.values[2] = std::numeric_limits<float>::max();
  map.values[3] = std::numeric_limits<float>::lowest();
  map.values[4] = std::numeric_limits<float>::infinity();
  map.values[5] = std::numeric_limits<float>::quiet_NaN();
  map.values[6] = 1.0f / 3.0f;
  const fs::path path = dir_ / "depth_maps" / "h00" / "cam00.png.geometric.bin";
  WriteDenseMap(path, map);
  const DenseMap read = ReadDenseMap(path);
  EXPECT_EQ(read.width, 5);
  EXPECT_EQ(read.height, 4);
  EXPECT_EQ(read.channels, 1);
  ASSERT_EQ(read.values.size(), map.values.size());
  for (size_t i = 0; i < map.values.size(); ++i)
    EXPECT_EQ(Bits(read.values[i]), Bits(map.values[i])) << "value " << i;
}

TEST_F(DenseMapIo, RoundTripsThreeChannelsExactly) {
  DenseMap map;
  map.width = 4;
  map.height = 3;
  map.channels = 3;
  map.values.resize(4 * 3 * 3);
  for (int row = 0; row < 3; ++row)
    for (int col = 0; col < 4; ++col)
      for (int ch = 0; ch < 3; ++ch)
        map.At(row, col, ch) = static_cast<float>(ch) + 0.01f * static_cast<float>(row * 4 + col);
  const fs::path path = dir_ / "normal_maps" / "cam.png.geometric.bin";
  WriteDenseMap(path, map);
  const DenseMap read = ReadDenseMap(path);
  ASSERT_EQ(read.channels, 3);
  ASSERT_EQ(read.values.size(), map.values.size());
  for (int row = 0; row < 3; ++row)
    for (int col = 0; col < 4; ++col)
      for (int ch = 0; ch < 3; ++ch)
        EXPECT_EQ(Bits(read.At(row, col, ch)), Bits(map.At(row, col, ch)));
}

TEST_F(DenseMapIo, HeaderAndValuePositionByteByByte) {
  // width 3, height 2, channels 2; one value set at row 1, col 2, channel 1. COLMAP's Mat::Get
  // reads data_[slice * width * height + row * width + col] = 1 * 6 + 1 * 3 + 2 = 11.
  DenseMap map;
  map.width = 3;
  map.height = 2;
  map.channels = 2;
  map.values.assign(12, 0.0f);
  map.At(1, 2, 1) = 1.5f;  // 0x3FC00000
  const fs::path path = dir_ / "map.bin";
  WriteDenseMap(path, map);
  const std::string bytes = ReadBytes(path);
  const std::string header = "3&2&2&";
  ASSERT_EQ(bytes.size(), header.size() + 12 * sizeof(float));
  EXPECT_EQ(bytes.substr(0, header.size()), header);
  const size_t offset = header.size() + 11 * sizeof(float);
  EXPECT_EQ(offset, 50u);
  EXPECT_EQ(bytes.substr(offset, 4), std::string("\x00\x00\xC0\x3F", 4));  // little-endian 1.5f
  for (size_t i = header.size(); i < bytes.size(); ++i) {
    if (i < offset || i >= offset + 4) {
      EXPECT_EQ(bytes[i], '\0') << "byte " << i;
    }
  }
}

TEST_F(DenseMapIo, ReadsAHandMadeFileChannelMajor) {
  // width 2, height 1, channels 2: planar data (channel 0 of both pixels, then channel 1).
  // Interleaved data would put 3.0 at (0, 1, 0) instead.
  const fs::path path = dir_ / "hand.bin";
  WriteBytes(path, "2&1&2&" + FloatBytes({1.0f, 2.0f, 3.0f, 4.0f}));
  const DenseMap map = ReadDenseMap(path);
  EXPECT_EQ(map.width, 2);
  EXPECT_EQ(map.height, 1);
  EXPECT_EQ(map.channels, 2);
  EXPECT_EQ(map.At(0, 0, 0), 1.0f);
  EXPECT_EQ(map.At(0, 1, 0), 2.0f);
  EXPECT_EQ(map.At(0, 0, 1), 3.0f);
  EXPECT_EQ(map.At(0, 1, 1), 4.0f);
  // Rows: width 2, height 3, 1 channel; (row 2, col 1) is value 2 * 2 + 1 = 5.
  WriteBytes(path, "2&3&1&" + FloatBytes({0, 1, 2, 3, 4, 5.5f}));
  EXPECT_EQ(ReadDenseMap(path).At(2, 1), 5.5f);
}

TEST_F(DenseMapIo, WriterRefusesAWrongValueCount) {
  DenseMap map;
  map.width = 2;
  map.height = 2;
  map.values.assign(3, 0.0f);
  EXPECT_THROW(WriteDenseMap(dir_ / "bad.bin", map), InternalError);
  map.values.assign(4, 0.0f);
  map.channels = 0;
  EXPECT_THROW(WriteDenseMap(dir_ / "bad.bin", map), InternalError);
  EXPECT_FALSE(fs::exists(dir_ / "bad.bin"));
}

// COLMAP's own stereo_fusion reads our depth and normal maps (and our sparse text): a one-image
// workspace, a 4 x 3 pinhole camera with f = 1 and c = 0 at the identity pose, depth
// 1 + row * 4 + col and a normal that varies with row and col. With min_num_pixels 1 every pixel
// becomes one fused point; COLMAP 3.8 back-projects pixel (row, col) to (col * d, row * d, d),
// so each point tells which pixel it came from and which depth and normal COLMAP read there.
class DenseMapColmapBinary : public TempDirTest {};

TEST_F(DenseMapColmapBinary, StereoFusionReadsOurMaps) {
  if (!ColmapAvailable()) GTEST_SKIP() << "colmap binary not on PATH";
  constexpr int kWidth = 4, kHeight = 3;
  constexpr float kFusionTolerance = 1e-5f;  // COLMAP computes in float
  const fs::path ws = dir_ / "ws";
  fs::create_directories(ws / "images");
  fs::create_directories(ws / "stereo");
  std::string pgm = "P5\n4 3\n255\n";
  for (int i = 0; i < kWidth * kHeight; ++i) pgm += static_cast<char>(10 * i);
  WriteBytes(ws / "images" / "img.pgm", pgm);
  SparseModel model;
  model.cameras[1] = Camera(1, CameraModel::kPinhole, kWidth, kHeight, {1, 1, 0, 0});
  SparseImage image;
  image.image_id = 1;
  image.camera_id = 1;
  image.name = "img.pgm";
  model.images[1] = image;
  WriteSparseModelText(ws / "sparse", model);
  WriteBytes(ws / "stereo" / "fusion.cfg", "img.pgm\n");

  DenseMap depth, normals;
  depth.width = normals.width = kWidth;
  depth.height = normals.height = kHeight;
  depth.channels = 1;
  normals.channels = 3;
  depth.values.resize(kWidth * kHeight);
  normals.values.resize(3 * kWidth * kHeight);
  const auto normal_at = [](int row, int col) {
    return Eigen::Vector3f(0.1f * static_cast<float>(col), 0.1f * static_cast<float>(row), -1.0f)
        .normalized();
  };
  for (int row = 0; row < kHeight; ++row) {
    for (int col = 0; col < kWidth; ++col) {
      depth.At(row, col) = static_cast<float>(1 + row * kWidth + col);
      for (int ch = 0; ch < 3; ++ch) normals.At(row, col, ch) = normal_at(row, col)[ch];
    }
  }
  WriteDenseMap(ws / "stereo" / "depth_maps" / "img.pgm.geometric.bin", depth);
  WriteDenseMap(ws / "stereo" / "normal_maps" / "img.pgm.geometric.bin", normals);

  const fs::path ply = dir_ / "fused.ply";
  const std::string command = "QT_QPA_PLATFORM=offscreen colmap stereo_fusion --workspace_path '" +
                              ws.string() + "' --output_path '" + ply.string() +
                              "' --StereoFusion.min_num_pixels 1 >'" + (dir_ / "log.txt").string() +
                              "' 2>&1";
  ASSERT_EQ(std::system(command.c_str()), 0) << command << "\n" << ReadBytes(dir_ / "log.txt");

  // COLMAP's binary PLY: x y z nx ny nz (float) red green blue (uchar), 27 bytes a vertex.
  const std::string bytes = ReadBytes(ply);
  const std::string end = "end_header\n";
  const size_t body = bytes.find(end);
  ASSERT_NE(body, std::string::npos);
  const std::string header = bytes.substr(0, body);
  ASSERT_NE(header.find("format binary_little_endian 1.0\nelement vertex 12\n"
                        "property float x\nproperty float y\nproperty float z\n"
                        "property float nx\nproperty float ny\nproperty float nz\n"
                        "property uchar red\nproperty uchar green\nproperty uchar blue\n"),
            std::string::npos)
      << header;
  constexpr size_t kVertexBytes = 6 * sizeof(float) + 3;
  ASSERT_EQ(bytes.size() - body - end.size(), 12 * kVertexBytes);
  std::vector<int> seen(kWidth * kHeight, 0);
  for (size_t v = 0; v < 12; ++v) {
    const char* p = bytes.data() + body + end.size() + v * kVertexBytes;
    float f[6];
    for (int i = 0; i < 6; ++i) {
      uint32_t bits = 0;
      for (int k = 0; k < 4; ++k)
        bits |= static_cast<uint32_t>(static_cast<unsigned char>(p[4 * i + k])) << (8 * k);
      std::memcpy(&f[i], &bits, sizeof(float));
    }
    const int col = static_cast<int>(std::lround(f[0] / f[2]));
    const int row = static_cast<int>(std::lround(f[1] / f[2]));
    ASSERT_TRUE(row >= 0 && row < kHeight && col >= 0 && col < kWidth) << f[0] << " " << f[1];
    ++seen[static_cast<size_t>(row * kWidth + col)];
    EXPECT_NEAR(f[2], depth.At(row, col), kFusionTolerance) << "row " << row << " col " << col;
    for (int ch = 0; ch < 3; ++ch)
      EXPECT_NEAR(f[3 + ch], normal_at(row, col)[ch], kFusionTolerance)
          << "row " << row << " col " << col << " channel " << ch;
    EXPECT_EQ(static_cast<unsigned char>(p[24]), 10 * (row * kWidth + col)) << "grey value";
  }
  EXPECT_EQ(seen, std::vector<int>(kWidth * kHeight, 1));
}

class DenseMapMalformed : public TempDirTest {
 protected:
  // Reading `bytes` must fail with an InputError "<path>: byte offset <offset>: ..." containing
  // `reason`.
  void ExpectFails(const std::string& bytes, size_t offset, const std::string& reason) {
    const fs::path path = dir_ / "map.bin";
    WriteBytes(path, bytes);
    try {
      ReadDenseMap(path);
      ADD_FAILURE() << "no error; expected " << reason;
    } catch (const InputError& e) {
      const std::string message = e.what();
      EXPECT_EQ(e.file(), path);
      const std::string prefix = path.string() + ": byte offset " + std::to_string(offset) + ": ";
      EXPECT_EQ(message.rfind(prefix, 0), 0u) << message << "\nexpected prefix " << prefix;
      EXPECT_NE(message.find(reason), std::string::npos) << message << "\nexpected " << reason;
    }
  }
};

TEST_F(DenseMapMalformed, BadSeparator) {
  ExpectFails("4x3&1&" + FloatBytes(std::vector<float>(12)), 1,
              "bad header: expected a digit or '&', found 'x' (0x78)");
}

TEST_F(DenseMapMalformed, HeaderNotStartingWithADigit) {
  ExpectFails(FloatBytes({1.0f, 2.0f}) + "1&1&1&", 0, "expected a digit of the width");
}

TEST_F(DenseMapMalformed, ZeroDimension) {
  ExpectFails("4&0&1&", 2, "the height in the header is 0");
}

TEST_F(DenseMapMalformed, TooManyDigits) {
  ExpectFails("99999999999&1&1&", 0, "the width in the header has more than 10 digits");
}

TEST_F(DenseMapMalformed, FileEndsInsideTheHeader) {
  ExpectFails("12&3", 4, "the file ends inside its header");
}

TEST_F(DenseMapMalformed, EmptyFile) {
  ExpectFails("", 0, "the file ends inside its header");
}

TEST_F(DenseMapMalformed, DimensionsTooLargeForTheFile) {
  // Would be 120 GB; refused from the file size, before any allocation.
  ExpectFails("100000&100000&3&" + FloatBytes({1, 2, 3, 4}), 16,
              "declares 100000 x 100000 x 3 float32 values (120000000000 bytes from byte offset 16)"
              ", but the file has only 16 bytes after the header");
}

TEST_F(DenseMapMalformed, DimensionsOverflowing) {
  ExpectFails("2147483647&2147483647&2147483647&" + FloatBytes({1}), 33,
              "more bytes than any file holds");
}

TEST_F(DenseMapMalformed, TruncatedData) {
  ExpectFails("4&3&1&" + FloatBytes(std::vector<float>(10)), 6,
              "4 x 3 x 1 float32 values (48 bytes from byte offset 6), but the file has only 40 "
              "bytes after the header");
}

TEST_F(DenseMapMalformed, TrailingBytes) {
  ExpectFails("4&3&1&" + FloatBytes(std::vector<float>(12)) + "abc", 54,
              "3 unexpected bytes after the 4 x 3 x 1 float32 values");
}

TEST_F(DenseMapMalformed, MissingFile) {
  try {
    ReadDenseMap(dir_ / "nothing.bin");
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), dir_ / "nothing.bin");
  }
}

}  // namespace
}  // namespace phenopod
