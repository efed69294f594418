#pragma once
// The breeders' tables (FORMATS.md "Tables"): plant.csv and phytomers.csv, breeders' units,
// an empty field for "not measured", never 0.

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/phenotype/method.h"

namespace phenopod {

// The scan's identity columns. Phenotype reads only WORK; the scan.json is found through the
// upstream markers' recorded inputs (docs/phenotype.md).
struct ScanIdentity {
  std::string scan_id, plot, plant, date, crop, environment;
  std::filesystem::path scan_json;  // empty when none was found
};
ScanIdentity FindScanIdentity(const std::filesystem::path& work);

extern const std::vector<std::string> kPlantColumns;
extern const std::vector<std::string> kPhytomerColumns;

// One CSV field: quoted when it holds a comma, quote or newline.
std::string CsvField(const std::string& text);

std::string PlantCsv(const ScanIdentity& id, const PlantResult& result, size_t points);
std::string PhytomersCsv(const ScanIdentity& id, const PlantResult& result);

}  // namespace phenopod
