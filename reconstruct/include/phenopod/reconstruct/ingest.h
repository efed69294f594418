#pragma once
// ToF and RGB-D ingest: every frame of a `tof` or `rgbd` scan becomes an organized cloud that
// keeps its pixel grid, with amplitude or colour and a validity mask, in the camera frame
// (reconstruct/frames/<capture id>.pcd). The 2-D methods of segment build on these.

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/camera_model.h"
#include "phenopod/core/config.h"
#include "phenopod/core/pcd.h"
#include "phenopod/core/scan.h"

namespace phenopod {

struct IngestOptions {
  static constexpr const char* kSection = "reconstruct";  // keys live under reconstruct.ingest

  double min_confidence = 0.0;  // ToF pixels with a lower confidence are invalid (when present)
  double max_range_m = 10.0;    // farther returns are invalid

  void Declare(OptionSet& s);
  void Check() const { CheckDeclared(*this); }
};

// One RGB-D frame read and back-projected: organized, row-major, NaN where depth is missing.
struct RgbdFrame {
  int width = 0;
  int height = 0;
  std::vector<float> x, y, z;            // camera frame, metres
  std::vector<uint8_t> red, green, blue;
  bool Valid(size_t i) const { return z[i] == z[i]; }
};

// Reads the capture's colour and 16-bit depth PNGs (InputError naming the file when either is
// missing, corrupt, or the sizes disagree with each other or the camera) and back-projects the
// depth through `camera` (pixel centres at +0.5, COLMAP's convention).
RgbdFrame ReadRgbdFrame(const Capture& capture, const CameraIntrinsics& camera);

// ToF frame: fields x y z intensity [confidence] -> x y z intensity confidence valid.
PcdCloud IngestTofFrame(const Capture& capture, const IngestOptions& options);
// RGB-D frame: colour + depth PNGs with the rig intrinsics -> x y z red green blue valid.
PcdCloud IngestRgbdFrame(const Capture& capture, const Scan& scan, const IngestOptions& options);

}  // namespace phenopod
