#include "phenopod/phenotype/tables.h"

#include <cstdio>
#include <sstream>

#include "phenopod/core/json_io.h"
#include "phenopod/core/logging.h"

namespace phenopod {
namespace fs = std::filesystem;

const std::vector<std::string> kPlantColumns = {
    "scan_id", "plot", "plant", "date", "crop", "environment", "plant_height_cm", "stem_diameter_mean_mm",
    "stem_diameter_base_mm", "node_count", "leaf_count", "leaf_area_total_cm2", "internode_length_mean_cm",
    "points", "status", "warnings"};
const std::vector<std::string> kPhytomerColumns = {
    "scan_id", "plot", "plant", "date", "phytomer", "node_height_cm", "internode_length_cm", "stem_diameter_mm",
    "leaf_length_cm", "leaf_max_width_cm", "leaf_area_cm2", "leaf_angle_deg", "leaf_azimuth_deg", "leaf_points"};

namespace {

std::string Num(const std::optional<double>& v, double scale, int decimals) {
  if (!v) return "";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, *v * scale);
  return buf;
}

std::string Join(const std::vector<std::string>& fields) {
  std::string line;
  for (size_t i = 0; i < fields.size(); ++i) line += (i ? "," : "") + CsvField(fields[i]);
  return line + "\n";
}

// The scan.json recorded as an input of an upstream marker, if any.
std::optional<fs::path> ScanJsonFromMarker(const fs::path& marker) {
  std::error_code ec;
  if (!fs::exists(marker, ec)) return std::nullopt;
  try {
    const Json doc = ReadJsonFile(marker);
    const Json inputs = doc.value("fingerprint", Json::object()).value("inputs", Json::object());
    for (const auto& item : inputs.items()) {
      const fs::path p = marker.parent_path() / item.key();
      if (p.filename() == "scan.json" && fs::exists(p, ec)) return p.lexically_normal();
    }
  } catch (const std::exception& e) {
    spdlog::warn("{}: cannot look for the scan in it: {}", marker.string(), e.what());
  }
  return std::nullopt;
}

}  // namespace

std::string CsvField(const std::string& text) {
  if (text.find_first_of(",\"\n\r") == std::string::npos) return text;
  std::string out = "\"";
  for (char c : text) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

ScanIdentity FindScanIdentity(const fs::path& work) {
  ScanIdentity id;
  id.scan_id = fs::absolute(work).lexically_normal().filename().string();
  if (id.scan_id.empty()) id.scan_id = fs::absolute(work).lexically_normal().parent_path().filename().string();
  for (const char* stage : {"segment", "reconstruct"}) {
    const auto scan = ScanJsonFromMarker(work / stage / (std::string(stage) + ".json"));
    if (!scan) continue;
    try {
      const Json doc = ReadJsonFile(*scan);
      id.scan_json = *scan;
      id.scan_id = doc.value("scan_id", id.scan_id);
      id.plot = doc.value("plot", "");
      id.plant = doc.value("plant", "");
      id.date = doc.value("date", "");
      id.crop = doc.value("crop", "");
      id.environment = doc.value("environment", "");
      return id;
    } catch (const std::exception& e) {
      spdlog::warn("{}: cannot read the scan identity: {}", scan->string(), e.what());
    }
  }
  return id;
}

std::string PlantCsv(const ScanIdentity& id, const PlantResult& r, size_t points) {
  std::string warnings;
  for (const auto& w : r.warnings) warnings += (warnings.empty() ? "" : "; ") + w;
  std::string out = Join(kPlantColumns);
  // Without a stem no count or area was measured: empty fields, not 0 (FORMATS.md).
  const bool measured = r.status != "no_stem";
  out += Join({id.scan_id, id.plot, id.plant, id.date, id.crop, id.environment, Num(r.plant_height_m, 100, 2),
               Num(r.stem_diameter_mean_m, 1000, 2), Num(r.stem_diameter_base_m, 1000, 2),
               measured ? std::to_string(r.node_count) : std::string(),
               measured ? std::to_string(r.leaf_count) : std::string(),
               measured ? Num(r.leaf_area_total_m2, 1e4, 1) : std::string(), Num(r.internode_length_mean_m, 100, 2),
               std::to_string(points), r.status, warnings});
  return out;
}

std::string PhytomersCsv(const ScanIdentity& id, const PlantResult& r) {
  std::string out = Join(kPhytomerColumns);
  for (const auto& p : r.phytomers) {
    const auto& l = p.leaf;
    out += Join({id.scan_id, id.plot, id.plant, id.date, std::to_string(p.index), Num(p.node_height_m, 100, 2),
                 Num(p.internode_length_m, 100, 2), Num(p.stem_diameter_m, 1000, 2),
                 Num(l ? std::optional<double>(l->length_m) : std::nullopt, 100, 2),
                 Num(l ? std::optional<double>(l->max_width_m) : std::nullopt, 100, 2),
                 Num(l ? std::optional<double>(l->area_m2) : std::nullopt, 1e4, 1),
                 Num(l ? std::optional<double>(l->angle_deg) : std::nullopt, 1, 1),
                 Num(l ? std::optional<double>(l->azimuth_deg) : std::nullopt, 1, 1), l ? std::to_string(l->points) : "0"});
  }
  return out;
}

}  // namespace phenopod
