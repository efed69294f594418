// plant.csv and phytomers.csv: FORMATS.md's columns, breeders' units, empty = not measured.
#include <gtest/gtest.h>

#include <sstream>

#include "phenopod/phenotype/tables.h"

namespace phenopod {
namespace {

std::vector<std::vector<std::string>> Rows(const std::string& csv) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(csv);
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> fields;
    std::string field;
    bool quoted = false;
    for (char c : line) {
      if (c == '"') quoted = !quoted;
      else if (c == ',' && !quoted) {
        fields.push_back(field);
        field.clear();
      } else field += c;
    }
    fields.push_back(field);
    rows.push_back(fields);
  }
  return rows;
}

PlantResult Example() {
  PlantResult r;
  r.plant_height_m = 1.23456;
  r.stem_diameter_mean_m = 0.0151;
  r.stem_diameter_base_m = 0.0182;
  r.internode_length_mean_m = 0.0812;
  r.leaf_area_total_m2 = 0.05678;
  r.node_count = 2;
  r.leaf_count = 1;
  r.status = "partial";
  r.warnings = {"12 leaf point(s) reached from no node, counted", "second"};
  Phytomer a;
  a.index = 1;
  a.node_height_m = 0.0412;
  a.internode_length_m = 0.0412;
  a.stem_diameter_m = 0.0182;
  LeafTraits l;
  l.length_m = 0.654;
  l.max_width_m = 0.0712;
  l.area_m2 = 0.03456;
  l.angle_deg = 35.25;
  l.azimuth_deg = 271.04;
  l.points = 999;
  a.leaf = l;
  Phytomer b;
  b.index = 2;
  b.node_height_m = 0.12;
  r.phytomers = {a, b};
  return r;
}

TEST(PhenotypeTables, PlantCsvHasTheContractColumnsAndUnits) {
  ScanIdentity id{"s1", "P7", "3", "2026-07-15", "sorghum", "field", {}};
  const auto rows = Rows(PlantCsv(id, Example(), 12345));
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0], (std::vector<std::string>{"scan_id", "plot", "plant", "date", "crop", "environment", "plant_height_cm",
                                                "stem_diameter_mean_mm", "stem_diameter_base_mm", "node_count", "leaf_count",
                                                "leaf_area_total_cm2", "internode_length_mean_cm", "points", "status", "warnings"}));
  EXPECT_EQ(rows[1], (std::vector<std::string>{"s1", "P7", "3", "2026-07-15", "sorghum", "field", "123.46", "15.10", "18.20", "2",
                                                "1", "567.8", "8.12", "12345", "partial",
                                                "12 leaf point(s) reached from no node, counted; second"}));
}

TEST(PhenotypeTables, PhytomersCsvLeavesUnmeasuredFieldsEmpty) {
  ScanIdentity id{"s1", "P7", "3", "2026-07-15", "sorghum", "field", {}};
  const auto rows = Rows(PhytomersCsv(id, Example()));
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0], (std::vector<std::string>{"scan_id", "plot", "plant", "date", "phytomer", "node_height_cm", "internode_length_cm",
                                                "stem_diameter_mm", "leaf_length_cm", "leaf_max_width_cm", "leaf_area_cm2",
                                                "leaf_angle_deg", "leaf_azimuth_deg", "leaf_points"}));
  EXPECT_EQ(rows[1], (std::vector<std::string>{"s1", "P7", "3", "2026-07-15", "1", "4.12", "4.12", "18.20", "65.40", "7.12", "345.6",
                                                "35.2", "271.0", "999"}));
  // Phytomer 2 has a node but nothing else measured: empty fields, never 0 (leaf_points is a
  // count, and 0 is its honest value).
  EXPECT_EQ(rows[2], (std::vector<std::string>{"s1", "P7", "3", "2026-07-15", "2", "12.00", "", "", "", "", "", "", "", "0"}));
}

TEST(PhenotypeTables, ColumnsAgreeWithTheCampaignRunner) {
  // scripts/phenopod concatenates these columns into RESULTS tables (PLANT_COLUMNS,
  // PHYTOMER_COLUMNS); they must stay the same list.
  EXPECT_EQ(kPlantColumns.size(), 16u);
  EXPECT_EQ(kPhytomerColumns.size(), 14u);
}

TEST(PhenotypeTables, CsvFieldQuotes) {
  EXPECT_EQ(CsvField("a,b"), "\"a,b\"");
  EXPECT_EQ(CsvField("say \"x\""), "\"say \"\"x\"\"\"");
  EXPECT_EQ(CsvField("plain"), "plain");
}

}  // namespace
}  // namespace phenopod
