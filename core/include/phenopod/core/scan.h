#pragma once
// Scan folders (FORMATS.md "Inputs"): scan.json and rig.json, read and validated for every kind.
// Validation happens once, here, so each stage can trust a LoadedScan. Every failure names the
// file, the field (as a JSON path), what was expected and what was found.

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/json_io.h"

namespace phenopod {

enum class ScanKind { kPod, kTurntable, kTof, kRgbd, kStemVideo };
enum class Environment { kField, kGreenhouse };

const char* ScanKindName(ScanKind kind);  // as spelled in scan.json: "pod", "stem_video", ...
const char* EnvironmentName(Environment environment);

// COLMAP camera models that phenopod accepts, with COLMAP's parameter counts.
enum class CameraModel { kSimplePinhole, kPinhole, kSimpleRadial, kRadial, kOpenCV };
const char* CameraModelName(CameraModel model);
int CameraModelParamCount(CameraModel model);

struct RigCamera {
  std::string name;
  CameraModel model = CameraModel::kPinhole;
  int width = 0;
  int height = 0;
  std::optional<std::vector<double>> params;         // absent: uncalibrated intrinsics
  std::optional<Eigen::Matrix4d> pod_from_camera;    // absent: uncalibrated extrinsics
};

struct Rig {
  std::filesystem::path file;
  std::vector<RigCamera> cameras;
  const RigCamera* Find(const std::string& name) const;
  // True when every camera has both params and pod_from_camera.
  bool calibrated() const;
};

// One capture (an arm height, a turntable stop, a frame or a video). Which fields are present
// depends on the scan kind; ValidateScan enforces it. Paths are absolute.
struct Capture {
  std::string id;
  // pod
  std::optional<double> arm_height_m;
  std::optional<Eigen::Matrix4d> world_from_pod;
  std::map<std::string, std::filesystem::path> images;  // camera name -> image
  // turntable, rgbd
  std::optional<double> turntable_deg;
  std::filesystem::path color;
  std::filesystem::path depth;
  double depth_scale = 0.0;
  // tof
  std::filesystem::path cloud;
  // stem_video
  std::string video;  // a file, or an absolute printf pattern of frame images
  double fps = 0.0;
  std::filesystem::path encoder;
  std::filesystem::path lidar;
  double camera_from_lidar_lateral_m = 0.0;
};

struct Workspace {
  Eigen::Vector3d min;
  Eigen::Vector3d max;
};

struct Mount {
  double height_m = 0.0;
  double tilt_deg = 0.0;
};

struct Scan {
  std::filesystem::path folder;  // absolute
  std::filesystem::path file;    // folder / scan.json
  std::string scan_id, plot, plant, date, crop;
  Environment environment = Environment::kField;
  ScanKind kind = ScanKind::kPod;
  std::optional<Rig> rig;  // required for pod, turntable, stem_video; optional for rgbd
  std::vector<Capture> captures;
  std::optional<Workspace> workspace;
  std::optional<Mount> mount;  // tof only
  Json raw;                    // the document as read, for provenance

  // Every file the scan references (scan.json, rig.json, images, frames, logs): the content a
  // stage's input hash covers. Sorted, absolute.
  std::vector<std::filesystem::path> ReferencedFiles() const;
};

// Reads and validates <folder>/scan.json (or a path to a scan.json) and its rig.
Scan LoadScan(const std::filesystem::path& folder_or_file);
Rig LoadRig(const std::filesystem::path& file);

}  // namespace phenopod
