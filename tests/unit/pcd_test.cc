// Tests for the organized PCD reader and writer (core/pcd.h): files written by PCL's own writer
// in all three encodings, our writer's round trips (and PCL reading them back), hand-made files
// exercising padding, COUNT > 1 and LZF back references, and corrupted real files, each of which
// must fail with an InputError naming the file and the reason.

#include "phenopod/core/pcd.h"

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <pcl/io/pcd_io.h>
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
#include <string>
#include <typeinfo>
#include <vector>

#include "phenopod/core/error.h"

namespace phenopod {
namespace {

namespace fs = std::filesystem;

// PCL's ASCII writer prints floats with 8 significant digits, so a value moves by at most half a
// unit in the 8th digit: 5e-8 relative. The extra 1e-9 absorbs the decimal-to-double parse.
constexpr double kPclAsciiRelTolerance = 5.1e-8;
constexpr float kNaNf = std::numeric_limits<float>::quiet_NaN();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The ToF frame size used throughout (a 176 x 144 sensor).
constexpr uint32_t kWidth = 176;
constexpr uint32_t kHeight = 144;

class PcdTest : public test::TempDirTest {
};

using test::ReadBytes;
using test::WriteBytes;

// Replaces the one occurrence of `from` in `text`; fails the test when there is not exactly one.
::testing::AssertionResult ReplaceOnce(std::string* text, const std::string& from, const std::string& to) {
  const size_t at = text->find(from);
  if (at == std::string::npos) return ::testing::AssertionFailure() << "'" << from << "' not found";
  if (text->find(from, at + 1) != std::string::npos)
    return ::testing::AssertionFailure() << "'" << from << "' found more than once";
  text->replace(at, from.size(), to);
  return ::testing::AssertionSuccess();
}

// Offset of the first body byte, after the "DATA <encoding>\n" line.
size_t BodyOffset(const std::string& bytes, const std::string& encoding) {
  const std::string line = "\nDATA " + encoding + "\n";
  const size_t at = bytes.find(line);
  return at == std::string::npos ? std::string::npos : at + line.size();
}

::testing::AssertionResult ReadFailsWith(const fs::path& path, const std::vector<std::string>& reasons,
                                         const PcdReadOptions& options = {}) {
  return test::FailsWithInputError([&] { ReadPcd(path, options); }, path, reasons);
}

using test::ReadUnderAddressSpaceCap;

template <typename T>
void Append(std::string* out, T value) {
  char raw[sizeof(T)];
  std::memcpy(raw, &value, sizeof(T));
  out->append(raw, sizeof(T));
}

// Literal-only LZF (runs of at most 32 bytes), which every LZF decoder accepts.
std::string LzfLiterals(const std::string& plain) {
  std::string packed;
  for (size_t i = 0; i < plain.size(); i += 32) {
    const size_t length = std::min<size_t>(32, plain.size() - i);
    packed.push_back(static_cast<char>(length - 1));
    packed.append(plain, i, length);
  }
  return packed;
}

// A binary_compressed body: compressed size, uncompressed size, LZF stream.
std::string CompressedBody(const std::string& lzf, uint32_t uncompressed_size) {
  std::string body;
  Append<uint32_t>(&body, static_cast<uint32_t>(lzf.size()));
  Append<uint32_t>(&body, uncompressed_size);
  return body + lzf;
}

// True where the synthetic frame has an invalid (NaN) pixel: the whole first row (of a grid), a diagonal
// pattern, and the last pixel.
bool InvalidPixel(uint32_t row, uint32_t col, uint32_t width, uint32_t height) {
  return (row == 0 && height > 1) || (row * 7 + col * 3) % 11 == 0 || (row == height - 1 && col == width - 1);
}

// An organized ToF-like frame: a tilted plane seen by a pinhole camera, with NaN pixels.
pcl::PointCloud<pcl::PointXYZI> SyntheticFrame(uint32_t width, uint32_t height) {
  pcl::PointCloud<pcl::PointXYZI> cloud(width, height);
  const float focal = 150.0f;
  for (uint32_t row = 0; row < height; ++row) {
    for (uint32_t col = 0; col < width; ++col) {
      pcl::PointXYZI& p = cloud[static_cast<size_t>(row) * width + col];  // row-major
      const float z = 0.8f + 0.002f * static_cast<float>(row) + 0.0005f * static_cast<float>(col);
      p.x = (static_cast<float>(col) - 0.5f * static_cast<float>(width)) * z / focal;
      p.y = (static_cast<float>(row) - 0.5f * static_cast<float>(height)) * z / focal;
      p.z = z;
      p.intensity = static_cast<float>((row * width + col) % 1000);
      if (InvalidPixel(row, col, width, height)) p.x = p.y = p.z = kNaNf;
    }
  }
  cloud.is_dense = false;
  return cloud;
}

enum class PclWriter { kAscii, kBinary, kBinaryCompressed };

int SaveWithPcl(const fs::path& path, const pcl::PointCloud<pcl::PointXYZI>& cloud, PclWriter writer) {
  switch (writer) {
    case PclWriter::kAscii: return pcl::io::savePCDFileASCII(path.string(), cloud);
    case PclWriter::kBinary: return pcl::io::savePCDFileBinary(path.string(), cloud);
    case PclWriter::kBinaryCompressed: return pcl::io::savePCDFileBinaryCompressed(path.string(), cloud);
  }
  return -1;
}

const char* WriterName(PclWriter writer) {
  switch (writer) {
    case PclWriter::kAscii: return "Ascii";
    case PclWriter::kBinary: return "Binary";
    case PclWriter::kBinaryCompressed: return "BinaryCompressed";
  }
  return "?";
}

// Compares one read value with PCL's float: exact for binary files, within the ASCII print
// precision otherwise; NaN must stay NaN.
::testing::AssertionResult SameValue(double read, float written, bool ascii) {
  if (std::isnan(written))
    return std::isnan(read) ? ::testing::AssertionSuccess() : ::testing::AssertionFailure() << read << " is not NaN";
  if (std::isnan(read)) return ::testing::AssertionFailure() << "NaN where " << written << " was written";
  const double tolerance = ascii ? kPclAsciiRelTolerance * std::abs(static_cast<double>(written)) : 0.0;
  if (std::abs(read - static_cast<double>(written)) <= tolerance) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << read << " vs " << written;
}

void ExpectMatchesPcl(const PcdCloud& read, const pcl::PointCloud<pcl::PointXYZI>& cloud, bool ascii) {
  ASSERT_EQ(read.width, cloud.width);
  ASSERT_EQ(read.height, cloud.height);
  ASSERT_EQ(read.field_names, (std::vector<std::string>{"x", "y", "z", "intensity"}));
  ASSERT_EQ(read.size(), cloud.size());
  const auto& x = read.Field("x");
  const auto& y = read.Field("y");
  const auto& z = read.Field("z");
  const auto& intensity = read.Field("intensity");
  size_t failures = 0;
  for (uint32_t row = 0; row < cloud.height && failures < 10; ++row) {
    for (uint32_t col = 0; col < cloud.width && failures < 10; ++col) {
      const size_t i = static_cast<size_t>(row) * cloud.width + col;  // row-major pixel index
      const pcl::PointXYZI& p = cloud[i];
      EXPECT_EQ(std::isnan(x[i]), InvalidPixel(row, col, cloud.width, cloud.height)) << i;
      const bool ok = SameValue(x[i], p.x, ascii) && SameValue(y[i], p.y, ascii) &&
                      SameValue(z[i], p.z, ascii) && SameValue(intensity[i], p.intensity, ascii);
      if (!ok) {
        ++failures;
        ADD_FAILURE() << "pixel (" << row << ", " << col << "): " << SameValue(x[i], p.x, ascii).message()
                      << " " << SameValue(y[i], p.y, ascii).message() << " "
                      << SameValue(z[i], p.z, ascii).message() << " "
                      << SameValue(intensity[i], p.intensity, ascii).message();
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Files written by PCL

class PcdFromPcl : public PcdTest, public ::testing::WithParamInterface<PclWriter> {};

TEST_P(PcdFromPcl, ReadsOrganizedFrame) {
  const pcl::PointCloud<pcl::PointXYZI> cloud = SyntheticFrame(kWidth, kHeight);
  ASSERT_TRUE(cloud.isOrganized());
  const fs::path path = Path("frame.pcd");
  ASSERT_EQ(SaveWithPcl(path, cloud, GetParam()), 0);
  PcdReadOptions options;
  options.require_organized = true;
  const PcdCloud read = ReadPcd(path, options);
  EXPECT_TRUE(read.organized());
  ExpectMatchesPcl(read, cloud, GetParam() == PclWriter::kAscii);
  // Spot checks by hand: the first row is invalid, pixel (1, 0) is valid.
  EXPECT_TRUE(std::isnan(read.Field("z")[0]));
  EXPECT_TRUE(std::isnan(read.Field("y")[kWidth - 1]));
  EXPECT_FALSE(std::isnan(read.Field("z")[kWidth]));
  EXPECT_EQ(read.Field("intensity")[kWidth + 5], static_cast<double>((kWidth + 5) % 1000));
  EXPECT_TRUE(std::isnan(read.Field("x")[read.size() - 1]));
}

TEST_P(PcdFromPcl, ReadsSmallUnorganizedCloud) {
  const pcl::PointCloud<pcl::PointXYZI> cloud = SyntheticFrame(9, 1);
  const fs::path path = Path("line.pcd");
  ASSERT_EQ(SaveWithPcl(path, cloud, GetParam()), 0);
  const PcdCloud read = ReadPcd(path);
  EXPECT_FALSE(read.organized());
  ExpectMatchesPcl(read, cloud, GetParam() == PclWriter::kAscii);
  PcdReadOptions options;
  options.require_organized = true;
  EXPECT_TRUE(ReadFailsWith(path, {"expected an organized cloud", "found HEIGHT 1"}, options));
}

INSTANTIATE_TEST_SUITE_P(PcdEncodings, PcdFromPcl,
                         ::testing::Values(PclWriter::kAscii, PclWriter::kBinary, PclWriter::kBinaryCompressed),
                         [](const ::testing::TestParamInfo<PclWriter>& info) { return WriterName(info.param); });

TEST_F(PcdTest, ReadsPclUnsignedAndWideFields) {
  // PointXYZRGBA has a uint32 "rgba" field (TYPE U); PointNormal has seven float fields.
  pcl::PointCloud<pcl::PointXYZRGBA> colour(4, 2);
  pcl::PointCloud<pcl::PointNormal> normals(3, 2);
  for (size_t i = 0; i < colour.size(); ++i) {
    colour[i].x = static_cast<float>(i);
    colour[i].y = -static_cast<float>(i);
    colour[i].z = 0.5f;
    colour[i].rgba = 0xFF000000u | static_cast<uint32_t>(i * 0x010203u);
  }
  for (size_t i = 0; i < normals.size(); ++i) {
    normals[i].x = 0.25f * static_cast<float>(i);
    normals[i].y = 1;
    normals[i].z = 2;
    normals[i].normal_x = 0;
    normals[i].normal_y = 0.6f;
    normals[i].normal_z = 0.8f;
    normals[i].curvature = 0.01f * static_cast<float>(i);
  }
  for (bool compressed : {false, true}) {
    SCOPED_TRACE(compressed ? "binary_compressed" : "binary");
    const fs::path colour_path = Path("colour.pcd");
    const fs::path normal_path = Path("normals.pcd");
    ASSERT_EQ(compressed ? pcl::io::savePCDFileBinaryCompressed(colour_path.string(), colour)
                         : pcl::io::savePCDFileBinary(colour_path.string(), colour), 0);
    ASSERT_EQ(compressed ? pcl::io::savePCDFileBinaryCompressed(normal_path.string(), normals)
                         : pcl::io::savePCDFileBinary(normal_path.string(), normals), 0);
    const PcdCloud c = ReadPcd(colour_path);
    ASSERT_EQ(c.width, 4u);
    ASSERT_EQ(c.height, 2u);
    ASSERT_TRUE(c.Has("rgba"));
    for (size_t i = 0; i < colour.size(); ++i) {
      EXPECT_EQ(c.Field("rgba")[i], static_cast<double>(colour[i].rgba)) << i;
      EXPECT_EQ(c.Field("y")[i], colour[i].y) << i;
    }
    const PcdCloud n = ReadPcd(normal_path);
    ASSERT_EQ(n.field_names, (std::vector<std::string>{"x", "y", "z", "normal_x", "normal_y", "normal_z", "curvature"}));
    for (size_t i = 0; i < normals.size(); ++i) {
      EXPECT_EQ(n.Field("x")[i], normals[i].x) << i;
      EXPECT_EQ(n.Field("normal_z")[i], normals[i].normal_z) << i;
      EXPECT_EQ(n.Field("curvature")[i], normals[i].curvature) << i;
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Our writer

PcdCloud SmallFrame() {
  PcdCloud cloud;
  cloud.width = 6;
  cloud.height = 4;
  cloud.field_names = {"x", "y", "z", "intensity"};
  cloud.fields.assign(4, std::vector<double>(cloud.size()));
  for (size_t i = 0; i < cloud.size(); ++i) {
    // float-representable values: the binary encodings give them back bit for bit
    cloud.fields[0][i] = static_cast<float>(0.1 * static_cast<double>(i) - 1.0);
    cloud.fields[1][i] = static_cast<float>(1.0 / (1.0 + static_cast<double>(i)));
    cloud.fields[2][i] = static_cast<float>(0.75 + 1e-4 * static_cast<double>(i));
    cloud.fields[3][i] = static_cast<double>(i * 37 % 256);
  }
  for (size_t i : {0u, 7u, 23u}) cloud.fields[0][i] = cloud.fields[1][i] = cloud.fields[2][i] = kNaN;
  return cloud;
}

class PcdRoundTrip : public PcdTest, public ::testing::WithParamInterface<PcdEncoding> {};

TEST_P(PcdRoundTrip, KeepsGridValuesAndNaN) {
  const PcdCloud cloud = SmallFrame();
  const fs::path path = Path("ours.pcd");
  WritePcd(path, cloud, GetParam());
  const PcdCloud read = ReadPcd(path);
  EXPECT_EQ(read.width, cloud.width);
  EXPECT_EQ(read.height, cloud.height);
  ASSERT_EQ(read.field_names, cloud.field_names);
  for (size_t f = 0; f < cloud.fields.size(); ++f) {
    for (size_t i = 0; i < cloud.size(); ++i) {
      if (std::isnan(cloud.fields[f][i])) {
        EXPECT_TRUE(std::isnan(read.fields[f][i])) << cloud.field_names[f] << " " << i;
      } else {
        // WritePcd stores float32: every encoding must give back exactly that float (ASCII
        // prints 9 significant digits, so its decimal parses to a double next to it).
        EXPECT_EQ(static_cast<float>(read.fields[f][i]), static_cast<float>(cloud.fields[f][i]))
            << cloud.field_names[f] << " " << i;
        if (GetParam() != PcdEncoding::kAscii) {
          EXPECT_EQ(read.fields[f][i], cloud.fields[f][i]);
        }
      }
    }
  }
}

TEST_P(PcdRoundTrip, PclReadsOurFile) {
  const PcdCloud cloud = SmallFrame();
  const fs::path path = Path("ours.pcd");
  WritePcd(path, cloud, GetParam());
  pcl::PointCloud<pcl::PointXYZI> loaded;
  ASSERT_EQ(pcl::io::loadPCDFile(path.string(), loaded), 0);
  ASSERT_EQ(loaded.width, cloud.width);
  ASSERT_EQ(loaded.height, cloud.height);
  for (uint32_t row = 0; row < cloud.height; ++row) {
    for (uint32_t col = 0; col < cloud.width; ++col) {
      const size_t i = static_cast<size_t>(row) * cloud.width + col;
      const pcl::PointXYZI& p = loaded.at(col, row);
      EXPECT_TRUE(SameValue(cloud.fields[0][i], p.x, false)) << i;
      EXPECT_TRUE(SameValue(cloud.fields[1][i], p.y, false)) << i;
      EXPECT_TRUE(SameValue(cloud.fields[2][i], p.z, false)) << i;
      EXPECT_EQ(static_cast<double>(p.intensity), cloud.fields[3][i]) << i;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(PcdEncodings, PcdRoundTrip,
                         ::testing::Values(PcdEncoding::kAscii, PcdEncoding::kBinary, PcdEncoding::kBinaryCompressed),
                         [](const ::testing::TestParamInfo<PcdEncoding>& info) {
                           return info.param == PcdEncoding::kAscii    ? "Ascii"
                                  : info.param == PcdEncoding::kBinary ? "Binary"
                                                                       : "BinaryCompressed";
                         });

TEST_F(PcdTest, WriterRefusesInconsistentClouds) {
  PcdCloud cloud = SmallFrame();
  cloud.fields.pop_back();
  EXPECT_THROW(WritePcd(Path("a.pcd"), cloud), InternalError);
  cloud = SmallFrame();
  cloud.fields[2].pop_back();
  EXPECT_THROW(WritePcd(Path("a.pcd"), cloud), InternalError);
  EXPECT_FALSE(fs::exists(Path("a.pcd")));
  EXPECT_THROW(cloud.Field("rgb"), InternalError);
}

// ---------------------------------------------------------------------------------------------
// Hand-made files: padding, COUNT > 1, integer types, LZF back references

TEST_F(PcdTest, PaddingAndMultiValueFields) {
  // FIELDS x y z _ hist with hist three int16s: 22 bytes a point. "_" is dropped, hist becomes
  // hist_0..hist_2.
  const std::string header =
      "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z _ hist\nSIZE 4 4 4 4 2\nTYPE F F F U I\nCOUNT 1 1 1 1 3\n"
      "WIDTH 2\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\n";
  const float xyz[4][3] = {{1, 2, 3}, {kNaNf, kNaNf, kNaNf}, {-1.5f, 0.25f, 8}, {1e-3f, 2e3f, -7}};
  const int16_t hist[4][3] = {{-32768, 0, 32767}, {1, 2, 3}, {-1, -2, -3}, {100, 200, 300}};
  std::string aos, soa;
  for (int i = 0; i < 4; ++i) {
    for (float v : xyz[i]) Append(&aos, v);
    Append<uint32_t>(&aos, 0xDEADBEEFu);
    for (int16_t v : hist[i]) Append(&aos, v);
  }
  for (int k = 0; k < 3; ++k)
    for (int i = 0; i < 4; ++i) Append(&soa, xyz[i][k]);
  for (int i = 0; i < 4; ++i) Append<uint32_t>(&soa, 0xDEADBEEFu);
  for (int i = 0; i < 4; ++i)
    for (int16_t v : hist[i]) Append(&soa, v);
  ASSERT_EQ(aos.size(), 4u * 22u);
  ASSERT_EQ(soa.size(), aos.size());

  const fs::path binary = Path("binary.pcd");
  const fs::path compressed = Path("compressed.pcd");
  WriteBytes(binary, header + "DATA binary\n" + aos);
  WriteBytes(compressed, header + "DATA binary_compressed\n" +
                             CompressedBody(LzfLiterals(soa), static_cast<uint32_t>(soa.size())));
  for (const fs::path& path : {binary, compressed}) {
    SCOPED_TRACE(path.filename().string());
    const PcdCloud read = ReadPcd(path);
    ASSERT_EQ(read.field_names, (std::vector<std::string>{"x", "y", "z", "hist_0", "hist_1", "hist_2"}));
    for (int i = 0; i < 4; ++i) {
      for (int k = 0; k < 3; ++k) {
        if (std::isnan(xyz[i][k])) EXPECT_TRUE(std::isnan(read.fields[k][i]));
        else EXPECT_EQ(read.fields[k][i], xyz[i][k]);
        EXPECT_EQ(read.fields[3 + k][i], hist[i][k]);
      }
    }
  }
}

TEST_F(PcdTest, DecodesLzfBackReferences) {
  // Literal "ABCD", then an overlapping back reference of 8 bytes at distance 4 (short form),
  // then one of 20 bytes at distance 4 (long form: 7 + 11 + 2): 32 bytes, 8 floats "ABCD".
  std::string lzf = {3, 'A', 'B', 'C', 'D'};
  lzf += {static_cast<char>(6 << 5), 3};
  lzf += {static_cast<char>(7 << 5), 11, 3};
  const std::string header = "VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nCOUNT 1\nWIDTH 4\nHEIGHT 2\nPOINTS 8\n";
  const fs::path path = Path("backref.pcd");
  WriteBytes(path, header + "DATA binary_compressed\n" + CompressedBody(lzf, 32));
  float abcd;
  std::memcpy(&abcd, "ABCD", 4);
  const PcdCloud read = ReadPcd(path);
  EXPECT_EQ(read.Field("x"), std::vector<double>(8, abcd));
  // PCL decodes the same stream to the same values.
  pcl::PCLPointCloud2 blob;
  ASSERT_EQ(pcl::io::loadPCDFile(path.string(), blob), 0);
  ASSERT_EQ(blob.data.size(), 32u);
  for (size_t i = 0; i < 8; ++i) EXPECT_EQ(std::memcmp(blob.data.data() + 4 * i, "ABCD", 4), 0) << i;

  // The same stream with its first back reference aimed before the start of the data.
  std::string bad = lzf;
  bad[6] = 4;  // distance 5 at output offset 4
  WriteBytes(path, header + "DATA binary_compressed\n" + CompressedBody(bad, 32));
  const size_t body = header.size() + std::string("DATA binary_compressed\n").size();
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body + 8) + ":", "back reference before the start"}));
}

TEST_F(PcdTest, IntegerTypesAndAsciiComments) {
  const fs::path path = Path("ints.pcd");
  WriteBytes(path,
             "# a comment\nVERSION .7\nFIELDS label id wide\nSIZE 1 4 8\nTYPE U I F\nCOUNT 1 1 1\n"
             "WIDTH 3\nHEIGHT 1\nDATA ascii\n255 -2147483648 0.1\n0 7 1e300\n12 2147483647 -nan\n");
  const PcdCloud read = ReadPcd(path);
  EXPECT_EQ(read.Field("label"), (std::vector<double>{255, 0, 12}));
  EXPECT_EQ(read.Field("id"), (std::vector<double>{-2147483648.0, 7, 2147483647.0}));
  EXPECT_EQ(read.Field("wide")[0], 0.1);
  EXPECT_EQ(read.Field("wide")[1], 1e300);
  EXPECT_TRUE(std::isnan(read.Field("wide")[2]));
}

// ---------------------------------------------------------------------------------------------
// Malformed files, made by editing real PCL output

class PcdMalformed : public PcdTest {
 protected:
  // A 176 x 144 frame written by PCL in the given encoding; returns its bytes.
  std::string PclFrame(PclWriter writer, const fs::path& path) {
    const pcl::PointCloud<pcl::PointXYZI> cloud = SyntheticFrame(kWidth, kHeight);
    EXPECT_EQ(SaveWithPcl(path, cloud, writer), 0);
    return ReadBytes(path);
  }
  static constexpr size_t kPoints = static_cast<size_t>(kWidth) * kHeight;
  static constexpr size_t kPointBytes = 16;  // x y z intensity, float each
};

TEST_F(PcdMalformed, TruncatedBinaryBody) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kBinary, path);
  const size_t body = BodyOffset(bytes, "binary");
  ASSERT_NE(body, std::string::npos);
  ASSERT_EQ(bytes.size(), body + kPoints * kPointBytes);
  bytes.resize(bytes.size() - 10);
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body) + ":", "truncated body",
                                   std::to_string(kPoints * kPointBytes) + " bytes",
                                   std::to_string(kPoints * kPointBytes - 10) + " remain"}));
  // Only the header left.
  bytes.resize(body);
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body) + ":", "truncated body", "0 remain"}));
}

TEST_F(PcdMalformed, TruncatedAsciiBody) {
  const fs::path path = Path("frame.pcd");
  const std::string original = PclFrame(PclWriter::kAscii, path);
  const size_t body = BodyOffset(original, "ascii");
  ASSERT_NE(body, std::string::npos);
  // The last point's line removed: the header is 11 lines, so point 25343 would be on line
  // 11 + 1 + 25343.
  std::string bytes = original.substr(0, original.rfind('\n', original.size() - 2) + 1);
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"line 25355:", "truncated body", "point 25343 of 25344", "field 'x'"}));
  // The last point cut inside its fields.
  WriteBytes(path, bytes + "0.5 0.25");
  EXPECT_TRUE(ReadFailsWith(path, {"line 25355:", "truncated body", "point 25343 of 25344", "field 'z'"}));
  // Only the first 100 points: too short for 25344 points of 4 values at all, refused at the
  // first body line before reading any.
  size_t cut = body;
  for (int i = 0; i < 100; ++i) cut = original.find('\n', cut) + 1;
  WriteBytes(path, original.substr(0, cut));
  EXPECT_TRUE(ReadFailsWith(path, {"line 12:", "truncated body", "25344 points of 4 values need at least 202751 bytes"}));
}

TEST_F(PcdMalformed, AsciiGarbage) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kAscii, path);
  const size_t body = BodyOffset(bytes, "ascii");
  ASSERT_NE(body, std::string::npos);
  const size_t third_line = bytes.find('\n', bytes.find('\n', body) + 1) + 1;
  bytes.replace(third_line, 3, "abc");  // point 2 (a NaN pixel in row 0): "nan" becomes "abc"
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"line 14:", "'abc' is not a number", "field 'x'"}));
}

TEST_F(PcdMalformed, CompressedWithLyingUncompressedSize) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kBinaryCompressed, path);
  const size_t body = BodyOffset(bytes, "binary_compressed");
  ASSERT_NE(body, std::string::npos);
  uint32_t sizes[2];
  std::memcpy(sizes, bytes.data() + body, 8);
  ASSERT_EQ(sizes[1], kPoints * kPointBytes);
  ASSERT_EQ(bytes.size(), body + 8 + sizes[0]);
  for (uint32_t lie : {sizes[1] + 4, sizes[1] - 16, 0xFFFFFFFFu}) {
    SCOPED_TRACE(lie);
    std::memcpy(&bytes[body + 4], &lie, 4);
    WriteBytes(path, bytes);
    EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body + 4) + ":",
                                     "declared uncompressed size " + std::to_string(lie),
                                     "does not equal 25344 points x 16 bytes"}));
  }
}

TEST_F(PcdMalformed, CompressedWithTruncatedBlock) {
  const fs::path path = Path("frame.pcd");
  const std::string bytes = PclFrame(PclWriter::kBinaryCompressed, path);
  const size_t body = BodyOffset(bytes, "binary_compressed");
  ASSERT_NE(body, std::string::npos);
  uint32_t compressed_size;
  std::memcpy(&compressed_size, bytes.data() + body, 4);

  // The file ends 20 bytes into the block.
  WriteBytes(path, bytes.substr(0, body + 8 + 20));
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body) + ":", "truncated body",
                                   "compressed block of " + std::to_string(compressed_size) + " bytes, 20 remain"}));
  // The file ends before the two sizes.
  WriteBytes(path, bytes.substr(0, body + 5));
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body) + ":", "missing the compressed block sizes"}));
  // A compressed size larger than the file.
  std::string lying = bytes;
  const uint32_t larger = compressed_size + 1;
  std::memcpy(&lying[body], &larger, 4);
  WriteBytes(path, lying);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body) + ":", "truncated body"}));
  // A compressed size that stops the stream early: the decoder ends short of the declared size.
  const uint32_t smaller = compressed_size - 40;
  std::memcpy(&lying[body], &smaller, 4);
  WriteBytes(path, lying);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body + 8) + ":", "compressed data"}));
}

// Walks an LZF stream to its first back reference; returns its offset in the stream (or npos)
// and the output offset it is decoded at.
size_t FirstBackReference(const std::string& lzf, size_t* output_offset) {
  size_t ip = 0, op = 0;
  while (ip < lzf.size()) {
    const unsigned ctrl = static_cast<unsigned char>(lzf[ip]);
    if (ctrl < 32) {
      ip += 1 + ctrl + 1;
      op += ctrl + 1;
      continue;
    }
    *output_offset = op;
    return ip;
  }
  return std::string::npos;
}

TEST_F(PcdMalformed, CompressedWithCorruptBackReference) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kBinaryCompressed, path);
  const size_t body = BodyOffset(bytes, "binary_compressed");
  ASSERT_NE(body, std::string::npos);
  size_t op = 0;
  const size_t at = FirstBackReference(bytes.substr(body + 8), &op);
  ASSERT_NE(at, std::string::npos) << "PCL's stream has no back reference";
  // Aim it at the largest distance LZF can express, 8192 bytes, which is before the start of
  // the data at this point of the stream.
  ASSERT_LT(op, 8192u);
  char& ctrl = bytes[body + 8 + at];
  const bool long_form = (static_cast<unsigned char>(ctrl) >> 5) == 7;
  ctrl = static_cast<char>(static_cast<unsigned char>(ctrl) | 0x1f);
  bytes[body + 8 + at + (long_form ? 2 : 1)] = static_cast<char>(0xff);
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"byte " + std::to_string(body + 8) + ":", "back reference before the start"}));
}

// A header declaring 2e8 points (the default cap) with a body of a few bytes, in each encoding.
std::string HugeDeclaredCloud(const std::string& encoding) {
  std::string bytes =
      "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
      "WIDTH 200000000\nHEIGHT 1\nPOINTS 200000000\nDATA " + encoding + "\n";
  if (encoding == "ascii") return bytes + "1 2 3 4\n";
  std::string point;
  for (float v : {1.0f, 2.0f, 3.0f, 4.0f}) Append(&point, v);
  if (encoding == "binary") return bytes + point;
  return bytes + CompressedBody(LzfLiterals(point), 200000000u * 16u);
}

TEST_F(PcdMalformed, HugeDeclaredCloudFailsBeforeAllocating) {
  // 2e8 points would need 6.4 GB of columns; each file is a few hundred bytes.
  const fs::path path = Path("huge.pcd");
  WriteBytes(path, HugeDeclaredCloud("binary"));
  EXPECT_TRUE(ReadFailsWith(path, {"truncated body", "200000000 points of 16 bytes need 3200000000 bytes, 16 remain"}));
  WriteBytes(path, HugeDeclaredCloud("ascii"));
  EXPECT_TRUE(ReadFailsWith(path, {"line 10:", "truncated body", "200000000 points of 4 values"}));
  WriteBytes(path, HugeDeclaredCloud("binary_compressed"));
  EXPECT_TRUE(ReadFailsWith(path, {"compressed block of 17 bytes cannot expand to the declared 3200000000 bytes"}));
}

TEST_F(PcdMalformed, HugeDeclaredCloudNeedsNoMemory) {
  // The same files read with the address space capped: the reader must still end in an
  // InputError (exit 3), not std::bad_alloc (exit 4).
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  for (const char* encoding : {"binary", "ascii", "binary_compressed"}) {
    SCOPED_TRACE(encoding);
    const fs::path path = Path(std::string("huge_") + encoding + ".pcd");
    WriteBytes(path, HugeDeclaredCloud(encoding));
    EXPECT_EXIT(ReadUnderAddressSpaceCap([&] { ReadPcd(path); }, dir_), ::testing::ExitedWithCode(3), "");
  }
}

TEST_F(PcdMalformed, PointsNotWidthTimesHeight) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kBinary, path);
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nPOINTS 25344\n", "\nPOINTS 25343\n"));
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"POINTS 25343 does not equal WIDTH x HEIGHT = 25344"}));
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nPOINTS 25343\n", "\nPOINTS many\n"));
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"line 10:", "POINTS needs one unsigned number"}));
}

TEST_F(PcdMalformed, UnknownData) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kAscii, path);
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nDATA ascii\n", "\nDATA xml\n"));
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"line 11:", "unknown DATA encoding 'xml'"}));
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nDATA xml\n", "\nDATA\n"));
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"line 11:", "DATA needs one of"}));
  // No DATA line at all.
  WriteBytes(path, bytes.substr(0, bytes.find("\nDATA") + 1));
  EXPECT_TRUE(ReadFailsWith(path, {"header has no DATA line"}));
}

TEST_F(PcdMalformed, MissingWidth) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kBinary, path);
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nWIDTH 176\n", "\n"));
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"missing WIDTH"}));
}

TEST_F(PcdMalformed, RequireOrganizedOnHeightOne) {
  const fs::path path = Path("frame.pcd");
  std::string bytes = PclFrame(PclWriter::kBinary, path);
  PcdReadOptions options;
  options.require_organized = true;
  EXPECT_NO_THROW(ReadPcd(path, options));
  // The same pixels declared as one row.
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nWIDTH 176\nHEIGHT 144\n", "\nWIDTH 25344\nHEIGHT 1\n"));
  WriteBytes(path, bytes);
  EXPECT_EQ(ReadPcd(path).size(), kPoints);
  EXPECT_TRUE(ReadFailsWith(path, {"line 11:", "expected an organized cloud (HEIGHT > 1), found HEIGHT 1"}, options));
}

TEST_F(PcdMalformed, BadHeaders) {
  const fs::path path = Path("frame.pcd");
  const std::string original = PclFrame(PclWriter::kBinary, path);
  struct Case {
    std::string from, to;
    std::vector<std::string> reasons;
  };
  const std::vector<Case> cases = {
      {"\nTYPE F F F F\n", "\nTYPE F F F D\n", {"line 5:", "TYPE 'D' is not F, I or U"}},
      {"\nSIZE 4 4 4 4\n", "\nSIZE 4 4 4 x\n", {"line 4:", "SIZE value 'x' is not a number"}},
      {"\nSIZE 4 4 4 4\n", "\nSIZE 4 4 4 3\n", {"field 'intensity' has an invalid SIZE 3"}},
      {"\nSIZE 4 4 4 4\n", "\nSIZE 4 4 4\n", {"FIELDS, SIZE and TYPE must have the same number"}},
      {"\nCOUNT 1 1 1 1\n", "\nCOUNT 1 1 1 0\n", {"field 'intensity' has an invalid COUNT"}},
      {"\nCOUNT 1 1 1 1\n", "\nCOUNT 1 1\n", {"COUNT must have one entry per field"}},
      {"\nFIELDS x y z intensity\n", "\nFIELDS\n", {"no FIELDS declared"}},
      {"\nHEIGHT 144\n", "\nHEIGHT 0\n", {"WIDTH and HEIGHT must be positive"}},
      {"\nVIEWPOINT 0 0 0 1 0 0 0\n", "\nVIEWPOINT 0 0 0 1 0 0 0\nCOLOR red\n", {"line 10:", "unknown header keyword 'COLOR'"}},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.to);
    std::string bytes = original;
    ASSERT_TRUE(ReplaceOnce(&bytes, c.from, c.to));
    WriteBytes(path, bytes);
    EXPECT_TRUE(ReadFailsWith(path, c.reasons));
  }
}

TEST_F(PcdMalformed, SizeCapAndNonPcdInput) {
  const fs::path path = Path("frame.pcd");
  PclFrame(PclWriter::kBinary, path);
  PcdReadOptions options;
  options.max_points = 1000;
  EXPECT_TRUE(ReadFailsWith(path, {"WIDTH x HEIGHT = 176 x 144 exceeds the cap of 1000 points"}, options));
  // A huge declared frame with a tiny body: refused by the cap, then by the body size.
  std::string bytes = ReadBytes(path);
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nWIDTH 176\nHEIGHT 144\n", "\nWIDTH 4000000000\nHEIGHT 4000000000\n"));
  ASSERT_TRUE(ReplaceOnce(&bytes, "\nPOINTS 25344\n", "\n"));
  WriteBytes(path, bytes);
  EXPECT_TRUE(ReadFailsWith(path, {"exceeds the cap"}));

  WriteBytes(path, "");
  EXPECT_TRUE(ReadFailsWith(path, {"header has no DATA line"}));
  WriteBytes(path, "ply\nformat ascii 1.0\nelement vertex 0\nend_header\n");
  EXPECT_TRUE(ReadFailsWith(path, {"line 1:", "unknown header keyword 'ply'"}));
  EXPECT_TRUE(ReadFailsWith(Path("absent.pcd"), {}));
}

}  // namespace
}  // namespace phenopod
