#pragma once
// Writes simulated scans: scan folders in exactly FORMATS.md's layout, with their gt/.
//
// A scan is written into a sibling folder `<out>.partial-<pid>` and renamed into place at the
// end, so a killed run never leaves a scan folder that looks complete.

#include <cstdint>
#include <filesystem>
#include <string>

#include "phenopod/core/json_io.h"
#include "phenopod/simulate/options.h"

namespace phenopod::sim {

struct ScanIdentity {
  std::string scan_id;
  std::string plot = "SIM";
  std::string plant = "1";
  std::string date = "2026-07-15";  // fixed by default so rebuilt scenes are bit-identical
  std::string preset = "field";
};

struct SimulatedScanSummary {
  std::filesystem::path folder;
  int images = 0;
  int gt_points = 0;
  double plant_height_m = 0;
  int phytomers = 0;
  double render_seconds = 0;
};

// Field sensor pod: `heights` arm heights, ten cameras each.
SimulatedScanSummary WritePodScan(const SimulateOptions& options, uint64_t seed, int heights,
                                  const ScanIdentity& identity, const std::filesystem::path& out,
                                  bool replace);

// Greenhouse turntable: an RGB-D frame every `turntable.step_deg`.
SimulatedScanSummary WriteTurntableScan(const SimulateOptions& options, uint64_t seed,
                                        const ScanIdentity& identity,
                                        const std::filesystem::path& out, bool replace);

// A seed for plot `plot` (1-based) and plant `plant` of a campaign: distinct and reproducible.
uint64_t CampaignSeed(uint64_t campaign_seed, int plot, int plant);

}  // namespace phenopod::sim
