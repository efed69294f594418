// Tests for the PLY codec (core/ply.h): round trips of every scalar type in both encodings,
// hand-written big-endian input, hostile and malformed files (each must fail with an InputError
// that names the file and the reason), the writer's range checks and header form, and files
// exchanged with PCL's own PLY reader and writer.

#include "phenopod/core/ply.h"

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <pcl/PolygonMesh.h>
#include <pcl/conversions.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <new>
#include <random>
#include <sstream>
#include <typeinfo>
#include <string>
#include <vector>

#include "phenopod/core/build_info.h"
#include "phenopod/core/error.h"

namespace phenopod {
namespace {

namespace fs = std::filesystem;

// float32 storage rounds to nearest: the relative change is at most half a unit in the last
// place, 2^-24 ~= 5.96e-8. Round trips of float columns must stay within this.
constexpr double kFloatRelTolerance = 5.97e-8;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

// A fresh folder per test, removed afterwards.
class PlyTest : public test::TempDirTest {
};

using test::ReadBytes;
using test::WriteBytes;

// Header text up to and including "end_header\n".
std::string HeaderOf(const std::string& bytes) {
  const std::string marker = "end_header\n";
  const size_t at = bytes.find(marker);
  return at == std::string::npos ? std::string() : bytes.substr(0, at + marker.size());
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) lines.push_back(line);
  return lines;
}

// Passes when ReadPly throws an InputError for `path` whose message starts with the file and
// contains every one of `reasons`.
::testing::AssertionResult ReadFailsWith(const fs::path& path, const std::vector<std::string>& reasons,
                                         const PlyReadOptions& options = {}) {
  return test::FailsWithInputError([&] { ReadPly(path, options); }, path, reasons);
}

using test::ReadUnderAddressSpaceCap;

// Big-endian encoding of one value, for files written by hand.
template <typename T>
void AppendBigEndian(std::string* out, T value) {
  char raw[sizeof(T)];
  std::memcpy(raw, &value, sizeof(T));
  std::reverse(raw, raw + sizeof(T));
  out->append(raw, sizeof(T));
}

template <typename T>
void AppendLittleEndian(std::string* out, T value) {
  char raw[sizeof(T)];
  std::memcpy(raw, &value, sizeof(T));
  out->append(raw, sizeof(T));
}

// ---------------------------------------------------------------------------------------------
// Type table

TEST(PlyTypes, NamesSizesAndAliases) {
  struct Expected {
    PlyType type;
    const char* classic;
    const char* sized;
    size_t size;
  };
  const Expected table[] = {
      {PlyType::kInt8, "char", "int8", 1},      {PlyType::kUInt8, "uchar", "uint8", 1},
      {PlyType::kInt16, "short", "int16", 2},   {PlyType::kUInt16, "ushort", "uint16", 2},
      {PlyType::kInt32, "int", "int32", 4},     {PlyType::kUInt32, "uint", "uint32", 4},
      {PlyType::kFloat32, "float", "float32", 4}, {PlyType::kFloat64, "double", "float64", 8},
  };
  for (const auto& t : table) {
    EXPECT_STREQ(PlyTypeName(t.type), t.classic);
    EXPECT_EQ(PlyTypeSize(t.type), t.size);
    EXPECT_EQ(PlyTypeFromName(t.classic), t.type);
    EXPECT_EQ(PlyTypeFromName(t.sized), t.type);
  }
  EXPECT_FALSE(PlyTypeFromName("float128").has_value());
  EXPECT_FALSE(PlyTypeFromName("").has_value());
  EXPECT_FALSE(PlyTypeFromName("Float").has_value());
}

// ---------------------------------------------------------------------------------------------
// Round trips, both encodings

class PlyRoundTrip : public PlyTest, public ::testing::WithParamInterface<PlyEncoding> {};

// One column of every scalar type, including each integer type's extremes.
PlyCloud EveryTypeCloud() {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {0.0, 1.5, -2.25, 1e-3, 123456.789});
  cloud.SetColumn("y", PlyType::kFloat32, {0.1, -0.2, 3.3, -4.4, 5.5});
  cloud.SetColumn("z", PlyType::kFloat32, {10.0, -1e5, 7e-7, 0.333333, 2.0});
  cloud.SetColumn("label", PlyType::kUInt8, {0, 1, 7, 254, 255});
  cloud.SetColumn("offset8", PlyType::kInt8, {-128, -1, 0, 1, 127});
  cloud.SetColumn("depth16", PlyType::kInt16, {-32768, -1, 0, 12345, 32767});
  cloud.SetColumn("views", PlyType::kUInt16, {0, 1, 3, 40000, 65535});
  cloud.SetColumn("segment", PlyType::kInt32, {-2147483648.0, -1, 0, 7, 2147483647.0});
  cloud.SetColumn("plant_id", PlyType::kUInt32, {0, 1, 65536, 3000000000.0, 4294967295.0});
  cloud.SetColumn("prob_stem", PlyType::kFloat32, {0.0, 0.25, 0.5, 0.999, 1.0});
  cloud.SetColumn("gps_time", PlyType::kFloat64, {kPi, -1e-300, 1e300, 0.1, 1.0 / 3.0});
  return cloud;
}

void ExpectSameColumns(const PlyCloud& expected, const PlyCloud& actual) {
  ASSERT_EQ(actual.size(), expected.size());
  ASSERT_EQ(actual.columns().size(), expected.columns().size());
  for (size_t c = 0; c < expected.columns().size(); ++c) {
    const PlyColumn& e = expected.columns()[c];
    const PlyColumn& a = actual.columns()[c];
    SCOPED_TRACE("column " + e.name);
    EXPECT_EQ(a.name, e.name);  // order is kept
    EXPECT_EQ(a.type, e.type);
    ASSERT_EQ(a.values.size(), e.values.size());
    for (size_t i = 0; i < e.values.size(); ++i) {
      if (e.type == PlyType::kFloat32) {
        EXPECT_LE(std::abs(a.values[i] - e.values[i]), kFloatRelTolerance * std::abs(e.values[i]))
            << "row " << i << ": " << a.values[i] << " vs " << e.values[i];
      } else {
        EXPECT_EQ(a.values[i], e.values[i]) << "row " << i;  // integers and doubles: exact
      }
    }
  }
}

TEST_P(PlyRoundTrip, EveryScalarTypeSurvives) {
  const PlyCloud cloud = EveryTypeCloud();
  const fs::path path = Path("every_type.ply");
  WritePly(path, cloud, GetParam());
  PlyReadReport report;
  const PlyCloud read = ReadPly(path, {}, &report);
  EXPECT_EQ(report.encoding, GetParam());
  EXPECT_EQ(report.non_finite_dropped, 0u);
  EXPECT_TRUE(read.faces.empty());
  ExpectSameColumns(cloud, read);
  EXPECT_EQ(read.Column("label").values[4], 255.0);
  EXPECT_EQ(read.Column("plant_id").values[3], 3000000000.0);
}

TEST_P(PlyRoundTrip, FloatColumnsReadBackAsTheSameFloat) {
  // A float column reads back as exactly the float the writer stored (ASCII prints 9 digits).
  const PlyCloud cloud = EveryTypeCloud();
  const fs::path path = Path("floats.ply");
  WritePly(path, cloud, GetParam());
  const PlyCloud read = ReadPly(path);
  for (const char* name : {"x", "y", "z", "prob_stem"}) {
    const auto& e = cloud.Column(name).values;
    const auto& a = read.Column(name).values;
    for (size_t i = 0; i < e.size(); ++i)
      EXPECT_EQ(static_cast<float>(a[i]), static_cast<float>(e[i])) << name << " row " << i;
  }
}

TEST_P(PlyRoundTrip, MeshWithFaces) {
  PlyCloud mesh;
  mesh.SetColumn("x", PlyType::kFloat32, {0, 1, 1, 0, 0.5});
  mesh.SetColumn("y", PlyType::kFloat32, {0, 0, 1, 1, 0.5});
  mesh.SetColumn("z", PlyType::kFloat32, {0, 0, 0, 0, 1});
  mesh.SetColumn("label", PlyType::kUInt8, {1, 1, 2, 2, 3});
  mesh.faces = {{0, 1, 4}, {1, 2, 4}, {2, 3, 4}, {3, 0, 4}, {0, 3, 2, 1}};
  const fs::path path = Path("mesh.ply");
  WritePly(path, mesh, GetParam());
  const PlyCloud read = ReadPly(path);
  ExpectSameColumns(mesh, read);
  EXPECT_EQ(read.faces, mesh.faces);
}

TEST_P(PlyRoundTrip, CommentsSurvive) {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {1});
  cloud.SetColumn("y", PlyType::kFloat32, {2});
  cloud.SetColumn("z", PlyType::kFloat32, {3});
  cloud.comments = {"plot 7, row 3", "units: metres", "  leading spaces kept", ""};
  const fs::path path = Path("comments.ply");
  WritePly(path, cloud, GetParam());
  const PlyCloud read = ReadPly(path);
  // The writer adds its own provenance comment first, then the cloud's, in order.
  ASSERT_EQ(read.comments.size(), cloud.comments.size() + 1);
  EXPECT_EQ(read.comments[0], std::string("phenopod ") + ToolVersion());
  for (size_t i = 0; i < cloud.comments.size(); ++i) EXPECT_EQ(read.comments[i + 1], cloud.comments[i]);
}

TEST_P(PlyRoundTrip, NonFiniteValuesInOtherColumnsAreKept) {
  // Only x, y and z are checked for finiteness; a NaN probability is data.
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {1, 2});
  cloud.SetColumn("y", PlyType::kFloat32, {1, 2});
  cloud.SetColumn("z", PlyType::kFloat32, {1, 2});
  cloud.SetColumn("prob_stem", PlyType::kFloat32, {kNaN, 0.5});
  cloud.SetColumn("curvature", PlyType::kFloat64, {0.25, kInf});
  const fs::path path = Path("nan_scalar.ply");
  WritePly(path, cloud, GetParam());
  const PlyCloud read = ReadPly(path);
  EXPECT_TRUE(std::isnan(read.Column("prob_stem").values[0]));
  EXPECT_EQ(read.Column("prob_stem").values[1], 0.5);
  EXPECT_EQ(read.Column("curvature").values[1], kInf);
}

INSTANTIATE_TEST_SUITE_P(PlyEncodings, PlyRoundTrip,
                         ::testing::Values(PlyEncoding::kBinaryLittleEndian, PlyEncoding::kAscii),
                         [](const ::testing::TestParamInfo<PlyEncoding>& info) {
                           return info.param == PlyEncoding::kAscii ? "Ascii" : "BinaryLittleEndian";
                         });

// ---------------------------------------------------------------------------------------------
// Header form and hand-written input

TEST_F(PlyTest, WrittenHeaderIsTheClassicForm) {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {0, 1, 0});
  cloud.SetColumn("y", PlyType::kFloat32, {0, 0, 1});
  cloud.SetColumn("z", PlyType::kFloat32, {0, 0, 0});
  cloud.SetColumn("label", PlyType::kUInt8, {4, 5, 6});
  cloud.SetColumn("prob_stem", PlyType::kFloat32, {0.5, 0.25, 1});
  cloud.faces = {{0, 1, 2}};
  cloud.comments = {"my comment"};
  const fs::path path = Path("classic.ply");
  WritePly(path, cloud);
  const std::string bytes = ReadBytes(path);
  const std::string header = HeaderOf(bytes);
  const std::vector<std::string> expected = {
      "ply",
      "format binary_little_endian 1.0",
      std::string("comment phenopod ") + ToolVersion(),
      "comment my comment",
      "element vertex 3",
      "property float x",
      "property float y",
      "property float z",
      "property uchar label",
      "property float prob_stem",
      "element face 1",
      "property list uchar int vertex_indices",
      "end_header",
  };
  EXPECT_EQ(Lines(header), expected);
  // Body: 3 vertices of 3 floats + uchar + float, then one face: uchar count + 3 int32.
  constexpr size_t kVertexBytes = 3 * 4 + 1 + 4;
  constexpr size_t kFaceBytes = 1 + 3 * 4;
  ASSERT_EQ(bytes.size(), header.size() + 3 * kVertexBytes + kFaceBytes);
  std::string body;
  for (int i = 0; i < 3; ++i) {
    AppendLittleEndian<float>(&body, static_cast<float>(cloud.Column("x").values[i]));
    AppendLittleEndian<float>(&body, static_cast<float>(cloud.Column("y").values[i]));
    AppendLittleEndian<float>(&body, static_cast<float>(cloud.Column("z").values[i]));
    AppendLittleEndian<uint8_t>(&body, static_cast<uint8_t>(cloud.Column("label").values[i]));
    AppendLittleEndian<float>(&body, static_cast<float>(cloud.Column("prob_stem").values[i]));
  }
  AppendLittleEndian<uint8_t>(&body, 3);
  for (int32_t v : {0, 1, 2}) AppendLittleEndian<int32_t>(&body, v);
  EXPECT_EQ(bytes.substr(header.size()), body);
}

TEST_F(PlyTest, AsciiHeaderAndBody) {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {0.5, -1});
  cloud.SetColumn("y", PlyType::kFloat32, {2, 3});
  cloud.SetColumn("z", PlyType::kFloat32, {4, 5});
  cloud.SetColumn("views", PlyType::kUInt16, {3, 65535});
  cloud.SetColumn("weight", PlyType::kFloat64, {0.125, 1});
  cloud.faces = {{0, 1, 1}};
  const fs::path path = Path("ascii.ply");
  WritePly(path, cloud, PlyEncoding::kAscii);
  const std::vector<std::string> lines = Lines(ReadBytes(path));
  ASSERT_GE(lines.size(), 2u);
  EXPECT_EQ(lines[1], "format ascii 1.0");
  EXPECT_NE(std::find(lines.begin(), lines.end(), "property ushort views"), lines.end());
  EXPECT_NE(std::find(lines.begin(), lines.end(), "property double weight"), lines.end());
  EXPECT_NE(std::find(lines.begin(), lines.end(), "property list uchar int vertex_indices"), lines.end());
  const std::vector<std::string> tail(lines.end() - 3, lines.end());
  EXPECT_EQ(tail, (std::vector<std::string>{"0.5 2 4 3 0.125", "-1 3 5 65535 1", "3 0 1 1"}));
}

TEST_F(PlyTest, ReadsHandWrittenBigEndianFile) {
  std::string bytes =
      "ply\n"
      "format binary_big_endian 1.0\n"
      "comment written by hand\n"
      "element vertex 3\n"
      "property float x\n"
      "property float y\n"
      "property float z\n"
      "property short depth16\n"
      "property uint plant_id\n"
      "property double gps_time\n"
      "property uchar label\n"
      "element face 1\n"
      "property list uchar int vertex_indices\n"
      "end_header\n";
  const float xyz[3][3] = {{1.5f, -2.0f, 3.25f}, {0.1f, 0.2f, 0.3f}, {-100.0f, 1e-3f, 7.0f}};
  const int16_t depth[3] = {-32768, 258, 32767};
  const uint32_t plant[3] = {0, 0x01020304u, 4294967295u};
  const double time[3] = {kPi, -1e-300, 1e300};
  const uint8_t label[3] = {0, 128, 255};
  for (int i = 0; i < 3; ++i) {
    for (int k = 0; k < 3; ++k) AppendBigEndian(&bytes, xyz[i][k]);
    AppendBigEndian(&bytes, depth[i]);
    AppendBigEndian(&bytes, plant[i]);
    AppendBigEndian(&bytes, time[i]);
    AppendBigEndian(&bytes, label[i]);
  }
  AppendBigEndian<uint8_t>(&bytes, 3);
  for (int32_t v : {2, 0, 1}) AppendBigEndian(&bytes, v);
  const fs::path path = Path("big.ply");
  WriteBytes(path, bytes);

  const PlyCloud read = ReadPly(path);
  ASSERT_EQ(read.size(), 3u);
  EXPECT_EQ(read.comments, std::vector<std::string>{"written by hand"});
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(read.Column("x").values[i], xyz[i][0]);
    EXPECT_EQ(read.Column("y").values[i], xyz[i][1]);
    EXPECT_EQ(read.Column("z").values[i], xyz[i][2]);
    EXPECT_EQ(read.Column("depth16").values[i], depth[i]);
    EXPECT_EQ(read.Column("plant_id").values[i], plant[i]);
    EXPECT_EQ(read.Column("gps_time").values[i], time[i]);
    EXPECT_EQ(read.Column("label").values[i], label[i]);
  }
  EXPECT_EQ(read.Column("depth16").type, PlyType::kInt16);
  EXPECT_EQ(read.Column("plant_id").type, PlyType::kUInt32);
  EXPECT_EQ(read.faces, (std::vector<std::vector<uint32_t>>{{2, 0, 1}}));
}

TEST_F(PlyTest, ReadsSizedTypeNamesAndSkipsOtherElements) {
  // Sized type names ("float32", "uint8"), CRLF line ends, an unknown element with a list before
  // the vertices and one after them: all parsed and the extra elements skipped.
  const std::string text =
      "ply\r\n"
      "format ascii 1.0\r\n"
      "obj_info scanner 7\r\n"
      "element material 2\r\n"
      "property uint8 red\r\n"
      "property list uint8 float32 weights\r\n"
      "element vertex 2\r\n"
      "property float32 x\r\n"
      "property float32 y\r\n"
      "property float32 z\r\n"
      "property uint8 label\r\n"
      "element camera 1\r\n"
      "property float64 focal\r\n"
      "end_header\r\n"
      "255 2 0.5 0.5\r\n"
      "0 0\r\n"
      "1 2 3 9\r\n"
      "4 5 6 10\r\n"
      "1000.5\r\n";
  const fs::path path = Path("sized.ply");
  WriteBytes(path, text);
  PlyReadReport report;
  const PlyCloud read = ReadPly(path, {}, &report);
  EXPECT_EQ(report.encoding, PlyEncoding::kAscii);
  ASSERT_EQ(read.size(), 2u);
  EXPECT_EQ(read.columns().size(), 4u);
  EXPECT_EQ(read.Column("z").values, (std::vector<double>{3, 6}));
  EXPECT_EQ(read.Column("label").values, (std::vector<double>{9, 10}));
  EXPECT_EQ(read.Column("label").type, PlyType::kUInt8);
  EXPECT_FALSE(read.Has("red"));
  EXPECT_FALSE(read.Has("focal"));
}

TEST_F(PlyTest, AsciiBodyWithoutFinalNewline) {
  // A valid file whose last line has no newline, with one-character values: the smallest
  // possible body ("1 2 3" for three values) must pass the declared-count size check.
  const fs::path path = Path("no_newline.ply");
  WriteBytes(path,
             "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
             "property float z\nend_header\n1 2 3\n4 5 6");
  const PlyCloud read = ReadPly(path);
  ASSERT_EQ(read.size(), 2u);
  EXPECT_EQ(read.Column("z").values, (std::vector<double>{3, 6}));
}

TEST_F(PlyTest, RequireXyzCanBeTurnedOff) {
  const fs::path path = Path("labels_only.ply");
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 2\nproperty uchar label\nend_header\n3\n4\n");
  PlyReadOptions options;
  options.require_xyz = false;
  const PlyCloud read = ReadPly(path, options);
  EXPECT_EQ(read.Column("label").values, (std::vector<double>{3, 4}));
  EXPECT_TRUE(ReadFailsWith(path, {"no 'x' property"}));
}

TEST_F(PlyTest, RequireColumnsNamesTheMissingOne) {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {1});
  cloud.SetColumn("label", PlyType::kUInt8, {1});
  const fs::path path = Path("segmented.ply");
  EXPECT_NO_THROW(RequireColumns(cloud, path, {"x", "label"}));
  try {
    RequireColumns(cloud, path, {"x", "prob_stem", "views"});
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), path.string() + ": vertex element has no 'prob_stem' property");
  }
}

// ---------------------------------------------------------------------------------------------
// Malformed input: every failure is an InputError naming the file and why.

const char kXyzHeaderPrefix[] = "ply\nformat binary_little_endian 1.0\nelement vertex ";
const char kXyzHeaderSuffix[] = "\nproperty float x\nproperty float y\nproperty float z\nend_header\n";

std::string BinaryXyz(const std::string& declared_count, size_t actual_points) {
  std::string bytes = std::string(kXyzHeaderPrefix) + declared_count + kXyzHeaderSuffix;
  for (size_t i = 0; i < actual_points; ++i)
    for (int k = 0; k < 3; ++k) AppendLittleEndian<float>(&bytes, static_cast<float>(i + k));
  return bytes;
}

TEST_F(PlyTest, MissingFile) {
  EXPECT_TRUE(ReadFailsWith(Path("absent.ply"), {}));
}

TEST_F(PlyTest, EmptyFile) {
  const fs::path path = Path("empty.ply");
  WriteBytes(path, "");
  EXPECT_TRUE(ReadFailsWith(path, {"empty file"}));
}

TEST_F(PlyTest, BadFirstLine) {
  const fs::path path = Path("bad_magic.ply");
  WriteBytes(path, "PLY\nformat ascii 1.0\nelement vertex 0\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 1:", "not a PLY file"}));
  WriteBytes(path, "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 1:", "not a PLY file"}));
}

TEST_F(PlyTest, MissingEndHeader) {
  const fs::path path = Path("no_end.ply");
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 4:", "no 'end_header'"}));
}

TEST_F(PlyTest, MissingFormatLine) {
  const fs::path path = Path("no_format.ply");
  WriteBytes(path, "ply\nelement vertex 1\nproperty float x\nend_header\n1\n");
  EXPECT_TRUE(ReadFailsWith(path, {"missing 'format' line"}));
}

TEST_F(PlyTest, UnknownEncodingAndVersion) {
  const fs::path path = Path("format.ply");
  WriteBytes(path, "ply\nformat binary_middle_endian 1.0\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 2:", "unknown encoding 'binary_middle_endian'"}));
  WriteBytes(path, "ply\nformat ascii 2.0\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 2:", "unsupported PLY version '2.0'"}));
}

TEST_F(PlyTest, UnknownPropertyType) {
  const fs::path path = Path("bad_type.ply");
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float128 y\n"
                   "property float z\nend_header\n1 2 3\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 5:", "unknown type 'float128'", "'y'"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int24 vertex_indices\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 4:", "unknown type 'int24'"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement face 1\nproperty list float int vertex_indices\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 4:", "list count type must be an integer"}));
}

TEST_F(PlyTest, UnknownHeaderKeywordAndPropertyOutsideElement) {
  const fs::path path = Path("keyword.ply");
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 1\nproprety float x\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 4:", "unknown header keyword 'proprety'"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nproperty float x\nelement vertex 1\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "property before any element"}));
}

TEST_F(PlyTest, InvalidElementCount) {
  const fs::path path = Path("count.ply");
  WriteBytes(path, std::string(kXyzHeaderPrefix) + "-3" + kXyzHeaderSuffix);
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "invalid count '-3'"}));
  WriteBytes(path, std::string(kXyzHeaderPrefix) + "12abc" + kXyzHeaderSuffix);
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "invalid count '12abc'"}));
  WriteBytes(path, std::string(kXyzHeaderPrefix) + "99999999999999999999999" + kXyzHeaderSuffix);
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "invalid count"}));
}

TEST_F(PlyTest, DuplicateProperty) {
  const fs::path path = Path("duplicate.ply");
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                   "property float z\nproperty double x\nend_header\n1 2 3 4\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 7:", "property 'x' declared twice"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 0\nelement vertex 0\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 4:", "element 'vertex' declared twice"}));
}

TEST_F(PlyTest, MissingXyz) {
  const fs::path path = Path("xy.ply");
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                   "property uchar label\nend_header\n1 2 3\n4 5 6\n");
  EXPECT_TRUE(ReadFailsWith(path, {"vertex element has no 'z' property"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"vertex element has no 'x' property"}));
}

TEST_F(PlyTest, TruncatedBinaryVertexBody) {
  // 10 vertices declared, the body ends 5 bytes short: refused from the header's counts.
  std::string bytes = BinaryXyz("10", 10);
  bytes.resize(bytes.size() - 5);
  const fs::path path = Path("truncated.ply");
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "declares 10 items", "115 bytes", "truncated"}));
}

TEST_F(PlyTest, TruncatedBinaryFaceList) {
  // The vertex table is complete and the face count fits, but the second face's list runs past
  // the end of the file: refused at the byte offset of that list.
  PlyCloud mesh;
  mesh.SetColumn("x", PlyType::kFloat32, {0, 1, 0, 1});
  mesh.SetColumn("y", PlyType::kFloat32, {0, 0, 1, 1});
  mesh.SetColumn("z", PlyType::kFloat32, {0, 0, 0, 0});
  mesh.faces = {{0, 1, 2}, {1, 3, 2}};
  const fs::path path = Path("mesh.ply");
  WritePly(path, mesh);
  std::string bytes = ReadBytes(path);
  const size_t header = HeaderOf(bytes).size();
  bytes.resize(bytes.size() - 2);  // cut inside the last index of face #1
  WriteBytes(path, bytes);
  const size_t second_face_at = header + 4 * 12 + (1 + 3 * 4);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(second_face_at) + ":", "truncated body",
                                   "list of 3 items", "element 'face' #1"}));
}

TEST_F(PlyTest, TruncatedBinaryScalarInsideRow) {
  // An extra element after the vertices makes the per-element size check pass; the reader still
  // stops at the exact byte where the file ends inside a value.
  std::string bytes =
      "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
      "property float z\nelement camera 1\nproperty double focal\nproperty double k1\nend_header\n";
  const size_t body = bytes.size();
  for (int i = 0; i < 6; ++i) AppendLittleEndian<float>(&bytes, 1.0f);
  AppendLittleEndian<double>(&bytes, 500.0);
  bytes.append("\0\0\0", 3);  // k1 cut after 3 of its 8 bytes
  const fs::path path = Path("camera.ply");
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body + 24 + 8) + ":", "truncated body",
                                   "element 'camera' #0, property 'k1'"}));
}

TEST_F(PlyTest, TruncatedAsciiBody) {
  const std::string header =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "end_header\n";  // 7 lines
  const fs::path path = Path("truncated_ascii.ply");
  // Ends inside vertex #1, after its y.
  WriteBytes(path, header + "10.5 20.5 30.5\n11.5 21.5\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line ", "truncated body", "element 'vertex' #1, property 'z'"}));
  // Too short for three vertices at all: refused from the header's count, at its line.
  WriteBytes(path, header + "1 2 3\n4 5");
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "declares 3 items", "truncated"}));
}

TEST_F(PlyTest, AsciiGarbageNamesTheLine) {
  const fs::path path = Path("garbage.ply");
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nproperty uchar label\nend_header\n1 2 3 0\n4 five 6 0\n7 8 9 0\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 10:", "'five' is not a number", "element 'vertex' #1, property 'y'"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nproperty uchar label\nend_header\n1 2 3 0\n4 5 6 0\n7 8 9 256\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 11:", "'256' is not a valid uchar"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nproperty uchar label\nend_header\n1 2 3 0\n4 5 6 0.5\n7 8 9 1\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 10:", "'0.5' is not a valid uchar"}));
}

TEST_F(PlyTest, HugeDeclaredVertexCountFailsBeforeAllocating) {
  // 4e9 vertices of 12 bytes would need 48 GB of columns; the file holds one vertex. Either cap
  // rejects it before anything is allocated (a bad_alloc here would fail the InputError check).
  const fs::path path = Path("huge.ply");
  WriteBytes(path, BinaryXyz("4000000000", 1));
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "4000000000", "above the cap"}));
  PlyReadOptions no_cap;
  no_cap.max_elements = std::numeric_limits<uint64_t>::max();
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "declares 4000000000 items", "only 12 bytes", "truncated"}, no_cap));
  // Below the default cap, the file size alone refuses it.
  WriteBytes(path, BinaryXyz("500000000", 1));
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "declares 500000000 items", "truncated"}));
  // The same in ASCII.
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 900000000\nproperty float x\nproperty float y\n"
                   "property float z\nend_header\n1 2 3\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 3:", "declares 900000000 items", "truncated"}));
}

TEST_F(PlyTest, HugeDeclaredListLengthFailsBeforeAllocating) {
  // One face whose list claims 4e9 indices (16 GB as uint32) in a file of a few bytes.
  const std::string header =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uint int vertex_indices\nend_header\n";
  const fs::path path = Path("huge_list.ply");
  WriteBytes(path, header + "0 0 0\n1 0 0\n0 1 0\n4000000000 0 1 2\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 13:", "truncated body", "list of 4000000000 items", "element 'face' #0"}));

  std::string binary =
      "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uint int vertex_indices\nend_header\n";
  const size_t list_at = binary.size() + 12;
  for (int k = 0; k < 3; ++k) AppendLittleEndian<float>(&binary, 0.0f);
  AppendLittleEndian<uint32_t>(&binary, 4000000000u);
  AppendLittleEndian<int32_t>(&binary, 0);
  WriteBytes(path, binary);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(list_at) + ":", "truncated body",
                                   "list of 4000000000 items"}));
}

TEST_F(PlyTest, HugeDeclaredCountsNeedNoMemory) {
  // Huge declared counts read with the address space capped: each must still end in an
  // InputError (exit 3), not std::bad_alloc (exit 4).
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const std::string xyz = "property float x\nproperty float y\nproperty float z\n";
  const std::vector<std::string> files = {
      "ply\nformat binary_little_endian 1.0\nelement vertex 999999999\n" + xyz + "end_header\n" +
          std::string(12, '\0'),
      "ply\nformat ascii 1.0\nelement vertex 999999999\n" + xyz + "end_header\n1 2 3\n",
      "ply\nformat ascii 1.0\nelement vertex 3\n" + xyz +
          "element face 1\nproperty list uint int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
          "4000000000 0 1 2\n",
  };
  for (size_t i = 0; i < files.size(); ++i) {
    SCOPED_TRACE(i);
    const fs::path path = Path("huge_" + std::to_string(i) + ".ply");
    WriteBytes(path, files[i]);
    EXPECT_EXIT(ReadUnderAddressSpaceCap([&] { ReadPly(path); }, dir_), ::testing::ExitedWithCode(3), "");
  }
}

TEST_F(PlyTest, FaceIndexOutOfRange) {
  const std::string header =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  const fs::path path = Path("faces.ply");
  WriteBytes(path, header + "3 0 1 3\n");
  EXPECT_TRUE(ReadFailsWith(path, {"face refers to vertex 3 of 3"}));
  WriteBytes(path, header + "3 0 -1 2\n");
  EXPECT_TRUE(ReadFailsWith(path, {"invalid vertex index", "element 'face' #1"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty uchar flags\nend_header\n0 0 0\n1\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 7:", "no 'vertex_indices' list"}));
}

TEST_F(PlyTest, ZeroVerticesRejectedUnlessAllowed) {
  const fs::path path = Path("zero.ply");
  WriteBytes(path, BinaryXyz("0", 0));
  EXPECT_TRUE(ReadFailsWith(path, {"no vertices"}));
  PlyReadOptions options;
  options.allow_empty = true;
  const PlyCloud read = ReadPly(path, options);
  EXPECT_TRUE(read.empty());
  EXPECT_EQ(read.size(), 0u);
  EXPECT_TRUE(read.Has("x") && read.Has("y") && read.Has("z"));
  // Our own writer's empty cloud reads back the same way.
  PlyCloud empty;
  empty.SetColumn("x", PlyType::kFloat32, {});
  empty.SetColumn("y", PlyType::kFloat32, {});
  empty.SetColumn("z", PlyType::kFloat32, {});
  WritePly(path, empty, PlyEncoding::kAscii);
  EXPECT_TRUE(ReadFailsWith(path, {"no vertices"}));
  EXPECT_TRUE(ReadPly(path, options).empty());
}

// A cloud of 6 points; vertex 1 has a NaN x and vertex 4 an infinite y (or -inf z).
PlyCloud CloudWithNonFinite(double bad_y) {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {0, kNaN, 2, 3, 4, 5});
  cloud.SetColumn("y", PlyType::kFloat32, {10, 11, 12, 13, bad_y, 15});
  cloud.SetColumn("z", PlyType::kFloat32, {20, 21, 22, 23, 24, 25});
  cloud.SetColumn("label", PlyType::kUInt8, {0, 1, 2, 3, 4, 5});
  cloud.SetColumn("prob_stem", PlyType::kFloat64, {0.0, 0.1, 0.2, 0.3, 0.4, 0.5});
  return cloud;
}

class PlyNonFinite : public PlyTest, public ::testing::WithParamInterface<PlyEncoding> {};

TEST_P(PlyNonFinite, RejectNamesTheVertex) {
  const fs::path path = Path("nan.ply");
  WritePly(path, CloudWithNonFinite(13), GetParam());
  EXPECT_TRUE(ReadFailsWith(path, {"vertex 1 has a non-finite coordinate"}));
  PlyCloud only_inf = CloudWithNonFinite(kInf);
  only_inf.Column("x").values[1] = 1;
  WritePly(path, only_inf, GetParam());
  EXPECT_TRUE(ReadFailsWith(path, {"vertex 4 has a non-finite coordinate", "inf"}));
  only_inf.Column("y").values[4] = 14;
  only_inf.Column("z").values[5] = -kInf;
  WritePly(path, only_inf, GetParam());
  EXPECT_TRUE(ReadFailsWith(path, {"vertex 5 has a non-finite coordinate", "-inf"}));
}

TEST_P(PlyNonFinite, DropCountsAndKeepsTheRest) {
  const fs::path path = Path("nan.ply");
  WritePly(path, CloudWithNonFinite(kInf), GetParam());
  PlyReadOptions options;
  options.non_finite = NonFinitePolicy::kDrop;
  PlyReadReport report;
  const PlyCloud read = ReadPly(path, options, &report);
  EXPECT_EQ(report.non_finite_dropped, 2u);
  ASSERT_EQ(read.size(), 4u);
  // Rows 0, 2, 3 and 5 remain, every column still aligned.
  EXPECT_EQ(read.Column("x").values, (std::vector<double>{0, 2, 3, 5}));
  EXPECT_EQ(read.Column("y").values, (std::vector<double>{10, 12, 13, 15}));
  EXPECT_EQ(read.Column("z").values, (std::vector<double>{20, 22, 23, 25}));
  EXPECT_EQ(read.Column("label").values, (std::vector<double>{0, 2, 3, 5}));
  EXPECT_EQ(read.Column("prob_stem").values, (std::vector<double>{0.0, 0.2, 0.3, 0.5}));
}

TEST_P(PlyNonFinite, DropNeverEmptiesSilently) {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {kNaN, 1});
  cloud.SetColumn("y", PlyType::kFloat32, {0, kNaN});
  cloud.SetColumn("z", PlyType::kFloat32, {0, 0});
  const fs::path path = Path("all_nan.ply");
  WritePly(path, cloud, GetParam());
  PlyReadOptions options;
  options.non_finite = NonFinitePolicy::kDrop;
  EXPECT_TRUE(ReadFailsWith(path, {"no vertices with finite coordinates"}, options));
  options.allow_empty = true;
  PlyReadReport report;
  EXPECT_TRUE(ReadPly(path, options, &report).empty());
  EXPECT_EQ(report.non_finite_dropped, 2u);
}

TEST_P(PlyNonFinite, DropRefusesMeshes) {
  // Dropping vertices would renumber them under the faces.
  PlyCloud mesh;
  mesh.SetColumn("x", PlyType::kFloat32, {0, 1, kNaN});
  mesh.SetColumn("y", PlyType::kFloat32, {0, 0, 1});
  mesh.SetColumn("z", PlyType::kFloat32, {0, 0, 0});
  mesh.faces = {{0, 1, 2}};
  const fs::path path = Path("nan_mesh.ply");
  WritePly(path, mesh, GetParam());
  PlyReadOptions options;
  options.non_finite = NonFinitePolicy::kDrop;
  EXPECT_TRUE(ReadFailsWith(path, {"1 vertices of a mesh have non-finite coordinates"}, options));
}

INSTANTIATE_TEST_SUITE_P(PlyEncodings, PlyNonFinite,
                         ::testing::Values(PlyEncoding::kBinaryLittleEndian, PlyEncoding::kAscii),
                         [](const ::testing::TestParamInfo<PlyEncoding>& info) {
                           return info.param == PlyEncoding::kAscii ? "Ascii" : "BinaryLittleEndian";
                         });

// ---------------------------------------------------------------------------------------------
// Writer checks

TEST_F(PlyTest, WriterRefusesIntegerValuesOutOfRange) {
  struct Case {
    PlyType type;
    double value;
  };
  const Case cases[] = {
      {PlyType::kUInt8, 256},        {PlyType::kUInt8, -1},        {PlyType::kInt8, -129},
      {PlyType::kInt8, 128},         {PlyType::kInt16, 32768},     {PlyType::kUInt16, -1},
      {PlyType::kUInt16, 65536},     {PlyType::kInt32, 2147483648.0}, {PlyType::kInt32, -2147483649.0},
      {PlyType::kUInt32, 4294967296.0}, {PlyType::kUInt32, -1},    {PlyType::kInt32, 1.5},
      {PlyType::kUInt8, kNaN},       {PlyType::kUInt16, kInf},
  };
  const fs::path path = Path("refused.ply");
  for (const auto& c : cases) {
    SCOPED_TRACE(std::string(PlyTypeName(c.type)) + " " + std::to_string(c.value));
    PlyCloud cloud;
    cloud.SetColumn("x", PlyType::kFloat32, {0, 1});
    cloud.SetColumn("y", PlyType::kFloat32, {0, 1});
    cloud.SetColumn("z", PlyType::kFloat32, {0, 1});
    cloud.SetColumn("label", c.type, {0, c.value});
    for (PlyEncoding encoding : {PlyEncoding::kBinaryLittleEndian, PlyEncoding::kAscii}) {
      try {
        WritePly(path, cloud, encoding);
        ADD_FAILURE() << "expected InternalError";
      } catch (const InternalError& e) {
        EXPECT_NE(std::string(e.what()).find("'label'"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find(PlyTypeName(c.type)), std::string::npos) << e.what();
      }
      EXPECT_FALSE(fs::exists(path));  // nothing written, not even a temporary
    }
  }
  EXPECT_TRUE(fs::is_empty(dir_));
}

TEST_F(PlyTest, WriterRefusesBadColumnNamesAndComments) {
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, {0});
  cloud.SetColumn("prob stem", PlyType::kFloat32, {0});
  EXPECT_THROW(WritePly(Path("a.ply"), cloud), InternalError);
  cloud.RemoveColumn("prob stem");
  cloud.comments = {"two\nlines"};
  EXPECT_THROW(WritePly(Path("a.ply"), cloud), InternalError);
  EXPECT_FALSE(fs::exists(Path("a.ply")));
}

TEST(PlyCloudTest, ColumnsAndRows) {
  PlyCloud cloud;
  EXPECT_TRUE(cloud.empty());
  cloud.SetColumn("x", PlyType::kFloat32, {1, 2, 3});
  EXPECT_EQ(cloud.size(), 3u);
  EXPECT_THROW(cloud.SetColumn("y", PlyType::kFloat32, {1, 2}), InternalError);
  cloud.SetColumn("label", PlyType::kUInt8, {7, 8, 9});
  cloud.SetColumn("x", PlyType::kFloat64, {4, 5, 6});  // replaces in place
  ASSERT_EQ(cloud.columns().size(), 2u);
  EXPECT_EQ(cloud.columns()[0].name, "x");
  EXPECT_EQ(cloud.Column("x").type, PlyType::kFloat64);
  EXPECT_THROW(cloud.Column("z"), InternalError);
  EXPECT_EQ(cloud.Find("z"), nullptr);
  cloud.KeepRows({true, false, true});
  EXPECT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.Column("x").values, (std::vector<double>{4, 6}));
  EXPECT_EQ(cloud.Column("label").values, (std::vector<double>{7, 9}));
  EXPECT_THROW(cloud.KeepRows({true}), InternalError);
  cloud.faces = {{0, 1, 1}};
  EXPECT_THROW(cloud.KeepRows({true, true}), InternalError);
  cloud.RemoveColumn("x");
  cloud.RemoveColumn("label");
  EXPECT_TRUE(cloud.empty());
}

// ---------------------------------------------------------------------------------------------
// Exchange with PCL

TEST_F(PlyTest, PclLoadsOurCloudWithNormals) {
  constexpr size_t kPoints = 64;
  std::mt19937 rng(20240611);
  std::uniform_real_distribution<double> coordinate(-5.0, 5.0);
  std::normal_distribution<double> direction(0.0, 1.0);
  std::vector<double> x, y, z, nx, ny, nz;
  for (size_t i = 0; i < kPoints; ++i) {
    x.push_back(static_cast<float>(coordinate(rng)));
    y.push_back(static_cast<float>(coordinate(rng)));
    z.push_back(static_cast<float>(coordinate(rng)));
    double n[3] = {direction(rng), direction(rng), direction(rng)};
    const double norm = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    nx.push_back(static_cast<float>(n[0] / norm));
    ny.push_back(static_cast<float>(n[1] / norm));
    nz.push_back(static_cast<float>(n[2] / norm));
  }
  PlyCloud cloud;
  cloud.SetColumn("x", PlyType::kFloat32, x);
  cloud.SetColumn("y", PlyType::kFloat32, y);
  cloud.SetColumn("z", PlyType::kFloat32, z);
  cloud.SetColumn("nx", PlyType::kFloat32, nx);
  cloud.SetColumn("ny", PlyType::kFloat32, ny);
  cloud.SetColumn("nz", PlyType::kFloat32, nz);
  for (PlyEncoding encoding : {PlyEncoding::kBinaryLittleEndian, PlyEncoding::kAscii}) {
    SCOPED_TRACE(encoding == PlyEncoding::kAscii ? "ascii" : "binary");
    const fs::path path = Path("normals.ply");
    WritePly(path, cloud, encoding);
    pcl::PointCloud<pcl::PointNormal> loaded;
    ASSERT_EQ(pcl::io::loadPLYFile(path.string(), loaded), 0);
    ASSERT_EQ(loaded.size(), kPoints);
    for (size_t i = 0; i < kPoints; ++i) {
      // Every value is a float, written as one: exact in both encodings (ASCII uses 9 digits).
      EXPECT_EQ(loaded[i].x, static_cast<float>(x[i])) << i;
      EXPECT_EQ(loaded[i].y, static_cast<float>(y[i])) << i;
      EXPECT_EQ(loaded[i].z, static_cast<float>(z[i])) << i;
      EXPECT_EQ(loaded[i].normal_x, static_cast<float>(nx[i])) << i;
      EXPECT_EQ(loaded[i].normal_y, static_cast<float>(ny[i])) << i;
      EXPECT_EQ(loaded[i].normal_z, static_cast<float>(nz[i])) << i;
    }
  }
}

pcl::PointCloud<pcl::PointXYZI> SeededXyzi(size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> coordinate(-10.0f, 10.0f);
  std::uniform_real_distribution<float> intensity(0.0f, 4096.0f);
  pcl::PointCloud<pcl::PointXYZI> cloud;
  for (size_t i = 0; i < n; ++i) {
    pcl::PointXYZI p;
    p.x = coordinate(rng);
    p.y = coordinate(rng);
    p.z = coordinate(rng);
    p.intensity = intensity(rng);
    cloud.push_back(p);
  }
  return cloud;
}

TEST_F(PlyTest, ReadsPclBinaryAndAsciiFiles) {
  // PCL writes an empty "element face 0" (no properties) and an "element camera 1" after the
  // vertices; both must be accepted.
  const pcl::PointCloud<pcl::PointXYZI> cloud = SeededXyzi(50, 7);
  const fs::path binary = Path("pcl_binary.ply");
  const fs::path ascii = Path("pcl_ascii.ply");
  ASSERT_EQ(pcl::io::savePLYFileBinary(binary.string(), cloud), 0);
  ASSERT_EQ(pcl::io::savePLYFileASCII(ascii.string(), cloud), 0);
  for (const fs::path& path : {binary, ascii}) {
    SCOPED_TRACE(path.filename().string());
    PlyReadReport report;
    const PlyCloud read = ReadPly(path, {}, &report);
    EXPECT_EQ(report.encoding, path == ascii ? PlyEncoding::kAscii : PlyEncoding::kBinaryLittleEndian);
    ASSERT_EQ(read.size(), cloud.size());
    ASSERT_EQ(read.columns().size(), 4u);
    EXPECT_EQ(read.columns()[3].name, "intensity");
    EXPECT_TRUE(read.faces.empty());
    for (size_t i = 0; i < cloud.size(); ++i) {
      if (path == binary) {
        EXPECT_EQ(read.Column("x").values[i], cloud[i].x) << i;
        EXPECT_EQ(read.Column("y").values[i], cloud[i].y) << i;
        EXPECT_EQ(read.Column("z").values[i], cloud[i].z) << i;
        EXPECT_EQ(read.Column("intensity").values[i], cloud[i].intensity) << i;
      } else {
        // PCL's ASCII writer prints floats at its default precision of 8 significant digits,
        // so a value moves by at most half a unit in the 8th digit.
        constexpr double kPclAsciiRelTolerance = 5e-8 + kFloatRelTolerance;
        auto near = [&](double read_value, float value) {
          return std::abs(read_value - value) <= kPclAsciiRelTolerance * std::abs(value);
        };
        EXPECT_TRUE(near(read.Column("x").values[i], cloud[i].x)) << i;
        EXPECT_TRUE(near(read.Column("y").values[i], cloud[i].y)) << i;
        EXPECT_TRUE(near(read.Column("z").values[i], cloud[i].z)) << i;
        EXPECT_TRUE(near(read.Column("intensity").values[i], cloud[i].intensity)) << i;
      }
    }
  }
}

TEST_F(PlyTest, ReadsPclPointNormalAndMesh) {
  pcl::PointCloud<pcl::PointNormal> normals;
  for (int i = 0; i < 4; ++i) {
    pcl::PointNormal p;
    p.x = static_cast<float>(i);
    p.y = static_cast<float>(i % 2);
    p.z = 0.5f;
    p.normal_x = 0;
    p.normal_y = 0;
    p.normal_z = 1;
    p.curvature = 0.125f * static_cast<float>(i);
    normals.push_back(p);
  }
  const fs::path cloud_path = Path("pcl_normals.ply");
  ASSERT_EQ(pcl::io::savePLYFileBinary(cloud_path.string(), normals), 0);
  const PlyCloud read = ReadPly(cloud_path);
  ASSERT_EQ(read.size(), 4u);
  EXPECT_EQ(read.Column("nz").values, (std::vector<double>{1, 1, 1, 1}));
  EXPECT_EQ(read.Column("curvature").values, (std::vector<double>{0, 0.125, 0.25, 0.375}));

  pcl::PolygonMesh mesh;
  pcl::PointCloud<pcl::PointXYZ> vertices;
  vertices.push_back({0, 0, 0});
  vertices.push_back({1, 0, 0});
  vertices.push_back({1, 1, 0});
  vertices.push_back({0, 1, 0});
  pcl::toPCLPointCloud2(vertices, mesh.cloud);
  pcl::Vertices a, b;
  a.vertices = {0, 1, 2};
  b.vertices = {0, 2, 3};
  mesh.polygons = {a, b};
  const fs::path mesh_path = Path("pcl_mesh.ply");
  ASSERT_EQ(pcl::io::savePLYFileBinary(mesh_path.string(), mesh), 0);
  const PlyCloud read_mesh = ReadPly(mesh_path);
  ASSERT_EQ(read_mesh.size(), 4u);
  EXPECT_EQ(read_mesh.Column("x").values, (std::vector<double>{0, 1, 1, 0}));
  EXPECT_EQ(read_mesh.faces, (std::vector<std::vector<uint32_t>>{{0, 1, 2}, {0, 2, 3}}));
}

}  // namespace
}  // namespace phenopod
