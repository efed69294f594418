// Tests for JSON artefacts (core/src/json_io.cc): format/version checks, the typed JsonReader and
// its messages, and atomic writing.

#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/json_io.h"

namespace phenopod {
namespace {
namespace fs = std::filesystem;

using test::MakeTempDir;

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

void ExpectContains(const std::string& message, const std::vector<std::string>& parts) {
  for (const auto& part : parts)
    EXPECT_NE(message.find(part), std::string::npos)
        << "message lacks \"" << part << "\":\n  " << message;
}

// The message of the InputError that f throws; a test failure when it throws nothing or another.
std::string InputErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected InputError, got: " << e.what();
    return "";
  }
  ADD_FAILURE() << "expected InputError, nothing was thrown";
  return "";
}

class JsonIoTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = MakeTempDir(); }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path dir_;
};

// ---- ReadJsonFile / ReadJsonArtefact ----

TEST_F(JsonIoTest, ReadsAnArtefactWithTheRightFormatAndVersion) {
  WriteText(dir_ / "a.json", R"({"format": "phenopod.thing", "version": 3, "n": 7})");
  const Json doc = ReadJsonArtefact(dir_ / "a.json", "phenopod.thing", 3);
  EXPECT_EQ(doc["n"], 7);
}

TEST_F(JsonIoTest, WrongFormatNamesFileExpectedAndFound) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"format": "phenopod.other", "version": 1})");
  const std::string m = InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); });
  EXPECT_EQ(m.rfind(f.string() + ": ", 0), 0u) << m;
  ExpectContains(m, {"field 'format'", "expected \"phenopod.thing\"", "found \"phenopod.other\""});
}

TEST_F(JsonIoTest, MissingFormat) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"version": 1})");
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {f.string(), "field 'format': missing, expected \"phenopod.thing\""});
}

TEST_F(JsonIoTest, FormatOfTheWrongType) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"format": ["phenopod.thing"], "version": 1})");
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {"field 'format'", "expected \"phenopod.thing\"", "found a list of 1"});
}

TEST_F(JsonIoTest, WrongVersionNamesExpectedAndFound) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"format": "phenopod.thing", "version": 2})");
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {f.string(), "field 'version': expected 1 (format phenopod.thing), found 2"});
}

TEST_F(JsonIoTest, MissingVersion) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"format": "phenopod.thing"})");
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {f.string(), "field 'version': missing, expected 1"});
}

TEST_F(JsonIoTest, VersionMustBeAnInteger) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"format": "phenopod.thing", "version": 1.0})");
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {"field 'version'", "expected 1", "found 1.0"});
  WriteText(f, R"({"format": "phenopod.thing", "version": "1"})");
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {"field 'version'", "found \"1\""});
}

TEST_F(JsonIoTest, VersionOutsideIntRangeIsNotWrapped) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"format": "phenopod.thing", "version": 4294967297})");  // 2^32 + 1
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {"field 'version'", "expected 1", "found 4294967297"});
  WriteText(f, R"({"format": "phenopod.thing", "version": -4294967295})");  // -(2^32) + 1
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {"field 'version'", "found -4294967295"});
}

TEST_F(JsonIoTest, NotAnObject) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"("just a string")");
  ExpectContains(InputErrorOf([&] { ReadJsonArtefact(f, "phenopod.thing", 1); }),
                 {f.string(), "expected a JSON object", "found \"just a string\""});
}

TEST_F(JsonIoTest, InvalidJsonReportsTheLine) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, "{\n  \"format\": \"phenopod.thing\",\n  \"version\": 1\n  \"x\": 2\n}\n");
  const std::string m = InputErrorOf([&] { ReadJsonFile(f); });
  EXPECT_EQ(m.rfind(f.string() + ": ", 0), 0u) << m;
  ExpectContains(m, {"line 4", "invalid JSON"});
}

TEST_F(JsonIoTest, TruncatedJsonReportsTheLastLine) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, "{\n  \"format\": \"phenopod.thing\",\n  \"version\": 1,\n  \"x\": [1, 2");
  ExpectContains(InputErrorOf([&] { ReadJsonFile(f); }), {f.string(), "line 4", "invalid JSON"});
}

TEST_F(JsonIoTest, EmptyFileIsInvalidJson) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, "");
  ExpectContains(InputErrorOf([&] { ReadJsonFile(f); }), {f.string(), "line 1", "invalid JSON"});
}

TEST_F(JsonIoTest, NumberOverflowIsInvalidJsonNotAnInternalError) {
  const fs::path f = dir_ / "a.json";
  WriteText(f, R"({"format": "phenopod.thing", "version": 1, "x": 1e999})");
  ExpectContains(InputErrorOf([&] { ReadJsonFile(f); }), {f.string(), "invalid JSON", "1e999"});
}

TEST_F(JsonIoTest, MissingFile) {
  const fs::path f = dir_ / "nope.json";
  ExpectContains(InputErrorOf([&] { ReadJsonFile(f); }), {f.string(), "does not exist"});
}

TEST_F(JsonIoTest, CheckFormatVersionOnAParsedDocument) {
  CheckFormatVersion(Json{{"format", "x"}, {"version", 5}}, "mem.json", "x", 5);
  ExpectContains(InputErrorOf([] { CheckFormatVersion(Json{{"format", "x"}, {"version", 4}}, "mem.json", "x", 5); }),
                 {"mem.json: field 'version': expected 5 (format x), found 4"});
}

// ---- WriteJsonAtomic ----

TEST_F(JsonIoTest, WriteJsonAtomicRoundTrips) {
  const fs::path f = dir_ / "sub" / "out.json";
  const Json doc = {{"format", "phenopod.thing"}, {"version", 1},
                    {"values", {1.5, -2.25, 1e-12}}, {"name", "ünïcode"},
                    {"nested", {{"a", {{"b", true}}}, {"empty", Json::object()}}}};
  WriteJsonAtomic(f, doc);
  EXPECT_EQ(ReadJsonArtefact(f, "phenopod.thing", 1), doc);
  const std::string text = ReadFile(f);
  EXPECT_EQ(text, doc.dump(2) + "\n");  // pretty-printed, trailing newline
  // Replacing it leaves exactly the new document and no temporary file.
  const Json smaller = {{"format", "phenopod.thing"}, {"version", 1}};
  WriteJsonAtomic(f, smaller);
  EXPECT_EQ(ReadFile(f), smaller.dump(2) + "\n");
  for (const auto& entry : fs::directory_iterator(f.parent_path()))
    EXPECT_EQ(entry.path().filename(), "out.json");
}

TEST_F(JsonIoTest, WriteJsonAtomicSurvivesInvalidUtf8) {
  // Paths and command lines come from the OS as bytes; a Latin-1 file name must not make the
  // writer throw at the very end of a stage.
  const fs::path f = dir_ / "out.json";
  const Json doc = {{"format", "phenopod.thing"}, {"version", 1}, {"path", "/data/r\xe9" "colte/scan"}};
  ASSERT_NO_THROW(WriteJsonAtomic(f, doc));
  const Json back = ReadJsonArtefact(f, "phenopod.thing", 1);
  EXPECT_EQ(back["path"], "/data/r\xef\xbf\xbd" "colte/scan");  // U+FFFD in place of the bad byte
}

// ---- DescribeJson ----

TEST(JsonDescribeTest, DescribesEachType) {
  EXPECT_EQ(DescribeJson(Json()), "null");
  EXPECT_EQ(DescribeJson(Json::object()), "an object");
  EXPECT_EQ(DescribeJson(Json::array({1, 2, 3})), "a list of 3");
  EXPECT_EQ(DescribeJson(Json("abc")), "\"abc\"");
  EXPECT_EQ(DescribeJson(Json(12)), "12");
  EXPECT_EQ(DescribeJson(Json(true)), "true");
  EXPECT_EQ(DescribeJson(Json(0.5)), "0.5");
  const std::string longer(100, 'x');
  EXPECT_EQ(DescribeJson(Json(longer)), "\"" + std::string(57, 'x') + "...\"");
}

// ---- JsonReader ----

class JsonReaderTest : public ::testing::Test {
 protected:
  Json doc_ = {
      {"name", "cam00"},
      {"count", 12},
      {"ratio", 0.25},
      {"negative", -3},
      {"fraction", 1.5},
      {"huge", 4294967297LL},
      {"nothing", nullptr},
      {"flag", true},
      {"numbers", {1, 2.5, 3}},
      {"mixed", {1, "two", 3}},
      {"identity", {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}},
      {"moved", {0, -1, 0, 1, 1, 0, 0, 2, 0, 0, 1, 3, 0, 0, 0, 1}},
      {"scaled", {2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1}},
      {"captures", {{{"id", "h00"}, {"images", {{"cam00", "a.png"}}}}, 7}},
      {"empty_list", Json::array()},
  };
  fs::path file_ = "/data/scan/scan.json";
  JsonReader Reader() const { return JsonReader(doc_, file_); }
};

TEST_F(JsonReaderTest, HasTreatsNullAsMissing) {
  const JsonReader r = Reader();
  EXPECT_TRUE(r.Has("name"));
  EXPECT_FALSE(r.Has("nothing"));
  EXPECT_FALSE(r.Has("absent"));
  EXPECT_FALSE(JsonReader(Json::array({1}), file_).Has("x"));  // not an object: no keys
}

TEST_F(JsonReaderTest, RawMissing) {
  ExpectContains(InputErrorOf([&] { Reader().Raw("absent"); }),
                 {"/data/scan/scan.json: field 'absent': expected a value, found nothing (the field is missing)"});
}

TEST_F(JsonReaderTest, StringAccessors) {
  const JsonReader r = Reader();
  EXPECT_EQ(r.String("name"), "cam00");
  EXPECT_EQ(r.OptionalString("name"), std::optional<std::string>("cam00"));
  EXPECT_EQ(r.OptionalString("absent"), std::nullopt);
  EXPECT_EQ(r.OptionalString("nothing"), std::nullopt);
  ExpectContains(InputErrorOf([&] { r.String("count"); }),
                 {"/data/scan/scan.json: field 'count': expected a string, found 12"});
  ExpectContains(InputErrorOf([&] { r.OptionalString("flag"); }),
                 {"field 'flag': expected a string, found true"});
}

TEST_F(JsonReaderTest, NumberAccessors) {
  const JsonReader r = Reader();
  EXPECT_DOUBLE_EQ(r.Number("ratio"), 0.25);
  EXPECT_DOUBLE_EQ(r.Number("count"), 12.0);
  EXPECT_EQ(r.OptionalNumber("absent"), std::nullopt);
  EXPECT_DOUBLE_EQ(*r.OptionalNumber("ratio"), 0.25);
  ExpectContains(InputErrorOf([&] { r.Number("name"); }),
                 {"field 'name': expected a number, found \"cam00\""});
  ExpectContains(InputErrorOf([&] { r.OptionalNumber("numbers"); }),
                 {"field 'numbers': expected a number, found a list of 3"});
  ExpectContains(InputErrorOf([&] { r.Number("absent"); }), {"field 'absent'", "found nothing"});
}

TEST_F(JsonReaderTest, IntegerAccessor) {
  const JsonReader r = Reader();
  EXPECT_EQ(r.Integer("count"), 12);
  EXPECT_EQ(r.Integer("negative"), -3);
  ExpectContains(InputErrorOf([&] { r.Integer("fraction"); }),
                 {"field 'fraction': expected an integer, found 1.5"});
  ExpectContains(InputErrorOf([&] { r.Integer("name"); }),
                 {"field 'name': expected an integer, found \"cam00\""});
  ExpectContains(InputErrorOf([&] { r.Integer("huge"); }),
                 {"field 'huge': expected an integer in [", "found 4294967297"});
}

TEST_F(JsonReaderTest, NumbersAccessor) {
  const JsonReader r = Reader();
  EXPECT_EQ(r.Numbers("numbers"), (std::vector<double>{1, 2.5, 3}));
  EXPECT_EQ(r.Numbers("numbers", 3), (std::vector<double>{1, 2.5, 3}));
  EXPECT_TRUE(r.Numbers("empty_list").empty());
  ExpectContains(InputErrorOf([&] { r.Numbers("numbers", 2); }),
                 {"field 'numbers': expected a list of 2 numbers, found a list of 3"});
  ExpectContains(InputErrorOf([&] { r.Numbers("name"); }),
                 {"field 'name': expected a list of numbers, found \"cam00\""});
  ExpectContains(InputErrorOf([&] { r.Numbers("mixed"); }),
                 {"field 'mixed[1]': expected a finite number, found \"two\""});
}

TEST_F(JsonReaderTest, RigidTransformAccessor) {
  const JsonReader r = Reader();
  const Eigen::Matrix4d m = r.RigidTransform("moved");
  EXPECT_DOUBLE_EQ(m(0, 1), -1.0);  // row-major
  EXPECT_DOUBLE_EQ(m(1, 0), 1.0);
  EXPECT_DOUBLE_EQ(m(0, 3), 1.0);
  EXPECT_DOUBLE_EQ(m(1, 3), 2.0);
  EXPECT_DOUBLE_EQ(m(2, 3), 3.0);
  EXPECT_TRUE(r.RigidTransform("identity").isIdentity());
  EXPECT_EQ(r.OptionalRigidTransform("absent"), std::nullopt);
  ExpectContains(InputErrorOf([&] { r.RigidTransform("scaled"); }),
                 {"field 'scaled': expected a rigid transform (16 row-major numbers), found a matrix where",
                  "not orthonormal"});
  ExpectContains(InputErrorOf([&] { r.OptionalRigidTransform("numbers"); }),
                 {"field 'numbers': expected a list of 16 numbers, found a list of 3"});
}

TEST_F(JsonReaderTest, ObjectsElementsAndPaths) {
  const JsonReader r = Reader();
  EXPECT_EQ(r.ArraySize("captures"), 2u);
  const JsonReader c0 = r.Element("captures", 0);
  EXPECT_EQ(c0.String("id"), "h00");
  EXPECT_EQ(c0.PathOf("id"), "captures[0].id");
  const JsonReader images = c0.Object("images");
  EXPECT_EQ(images.PathOf("cam00"), "captures[0].images.cam00");
  EXPECT_EQ(images.PathOf(""), "captures[0].images");
  EXPECT_EQ(images.file(), file_);
  ExpectContains(InputErrorOf([&] { images.Fail("cam03", "a known camera", "an unknown one"); }),
                 {"/data/scan/scan.json: field 'captures[0].images.cam03': expected a known camera, found an unknown one"});
  ExpectContains(InputErrorOf([&] { images.Fail("", "at least one image", "an empty object"); }),
                 {"field 'captures[0].images': expected at least one image, found an empty object"});
  ExpectContains(InputErrorOf([&] { r.Element("captures", 1); }),
                 {"field 'captures[1]': expected an object, found 7"});
  ExpectContains(InputErrorOf([&] { r.Element("captures", 2); }),
                 {"field 'captures': expected a list with element 2, found a list of 2"});
  ExpectContains(InputErrorOf([&] { r.ArraySize("name"); }),
                 {"field 'name': expected a list, found \"cam00\""});
  ExpectContains(InputErrorOf([&] { r.Object("numbers"); }),
                 {"field 'numbers': expected an object, found a list of 3"});
  ExpectContains(InputErrorOf([&] { c0.Object("missing"); }),
                 {"field 'captures[0].missing': expected a value, found nothing"});
  EXPECT_EQ(JsonReader(doc_, file_, "root").PathOf("x"), "root.x");
}

}  // namespace
}  // namespace phenopod
