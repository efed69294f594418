#pragma once
// COLMAP's sparse model in its text form (cameras.txt, images.txt, points3D.txt) and its dense
// workspace maps (depth_maps/*.bin, normal_maps/*.bin), read and written exactly as COLMAP 3.8
// does, so COLMAP's own tools (model_converter, stereo_fusion, the GUI) and its scripts read ours.
//
// Written here: COLMAP ships no library in Debian (only the binary), and its text and binary
// formats are small. Readers treat files as hostile and throw InputError naming file and line
// (text) or byte offset (dense maps). Writers throw InternalError for a model they could not write
// faithfully; each file is written atomically (WriteFileAtomic).
//
// The text format (COLMAP 3.8 src/base/reconstruction.cc, Read/Write{Cameras,Images,Points3D}Text):
//   cameras.txt   CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]           one line per camera
//   images.txt    IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME    then, on the very next line,
//                 X Y POINT3D_ID triples (POINT3D_ID -1: none; the line may be empty)
//   points3D.txt  POINT3D_ID X Y Z R G B ERROR TRACK[] as IMAGE_ID POINT2D_IDX pairs
// Fields are separated by single spaces; numbers are written with 17 significant digits (%.17g),
// which round-trips every double; each file starts with COLMAP's '#' header (including its
// "Number of ..." line). Lines that are empty or start with '#' are skipped, except an image's
// second line, which is always the line right after the first (as in COLMAP). NAME cannot contain
// whitespace: COLMAP splits the line at spaces. A point with an empty track keeps the trailing
// space after ERROR that COLMAP writes.
//
// What the reader accepts, beyond COLMAP's own checks (COLMAP would crash or silently misread):
// ids are integers in [0, INT_MAX] (POINT3D_ID in [0, INT64_MAX]); WIDTH and HEIGHT are positive;
// every number is finite; R G B are integers 0..255; camera ids, image ids, image names and point
// ids are unique; an image's camera exists; the quaternion's norm is within
// kColmapQuaternionNormTolerance of 1 (it is then normalised, as COLMAP does); and the model is
// consistent: every track element names an existing image and one of its 2-D points, that point
// names the track's 3-D point, and every 2-D point naming a 3-D point is in that point's track.
// Only the camera models of CameraModel are read (COLMAP has more; others are an InputError).

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "phenopod/core/camera_model.h"

namespace phenopod {

// A quaternion read from images.txt whose norm differs from 1 by more than this is refused, not
// normalised: COLMAP writes unit quaternions with 17 digits, and a writer printing 6 decimals is
// off by at most about 1e-6. A larger error means a wrong column or a scaled matrix upstream.
constexpr double kColmapQuaternionNormTolerance = 1e-5;

struct SparseCamera {
  int camera_id = 0;
  CameraIntrinsics intrinsics;  // model, width, height, params in COLMAP order
};

struct SparseImage {
  int image_id = 0;
  int camera_id = 0;
  std::string name;  // relative to the image folder, e.g. "h00/cam03.png"
  // COLMAP's pose convention: camera_from_world as a unit quaternion (qw, qx, qy, qz) and a
  // translation: x_camera = R(q) * x_world + t. The text holds QW QX QY QZ in that order (Eigen's
  // constructor order, not its coeffs() order).
  Eigen::Quaterniond camera_from_world_rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d camera_from_world_translation = Eigen::Vector3d::Zero();
  // 2-D observations: pixel coordinates and the id of the 3-D point (-1 when none).
  std::vector<Eigen::Vector2d> points2d;
  std::vector<int64_t> point3d_ids;

  // The inverse of [R(q) t], i.e. [R^T, -R^T t] (the quaternion is normalised first).
  Eigen::Matrix4d WorldFromCamera() const;
  // Sets q and t from a rigid world_from_camera; InternalError if it is not rigid (WhyNotRigid).
  void SetWorldFromCamera(const Eigen::Matrix4d& world_from_camera);
};

struct TrackElement {
  int image_id = 0;
  int point2d_index = 0;  // index into that image's points2d
};

struct SparsePoint {
  int64_t point3d_id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  uint8_t r = 0, g = 0, b = 0;
  double error = 0;  // mean reprojection error in pixels; COLMAP writes -1 when not computed
  std::vector<TrackElement> track;
};

struct SparseModel {
  std::map<int, SparseCamera> cameras;
  std::map<int, SparseImage> images;
  std::map<int64_t, SparsePoint> points;
};

// Reads <folder>/cameras.txt, images.txt and points3D.txt (see the top of this file).
SparseModel ReadSparseModelText(const std::filesystem::path& folder);
// Writes the three files, each atomically, creating the folder if needed. InternalError (and no
// file written) for a model the reader would refuse: map keys differing from the ids, a missing
// camera, a wrong parameter count, a non-finite number, a zero quaternion, a name that is empty
// or contains whitespace, or inconsistent tracks. Quaternions are normalised before writing.
void WriteSparseModelText(const std::filesystem::path& folder, const SparseModel& model);

// A dense map as COLMAP stores it (COLMAP 3.8 src/mvs/mat.h, Mat<float>::Read/Write): the ASCII
// header "<width>&<height>&<channels>&" (decimal, no spaces, no terminator), then
// width * height * channels little-endian float32 values and nothing else. The data is planar
// (channel-major): Mat::Get(row, col, slice) reads data_[slice * width * height + row * width +
// col], i.e. all of channel 0 row by row, then channel 1, ... At() below indexes exactly like
// Mat::Get. Depth maps have 1 channel, normal maps 3. COLMAP requires all three numbers to be
// positive.
struct DenseMap {
  int width = 0;
  int height = 0;
  int channels = 1;
  std::vector<float> values;  // size width * height * channels

  float At(int row, int col, int channel = 0) const {
    return values[(static_cast<size_t>(channel) * height + row) * width + col];
  }
  float& At(int row, int col, int channel = 0) {
    return values[(static_cast<size_t>(channel) * height + row) * width + col];
  }
};

// Reads a dense map. InputError naming the file and the byte offset for a malformed header, zero
// or oversized dimensions (checked against the file size before allocating), truncated data or
// trailing bytes.
DenseMap ReadDenseMap(const std::filesystem::path& path);
// Writes a dense map atomically; InternalError if a dimension is not positive or values.size()
// differs from width * height * channels.
void WriteDenseMap(const std::filesystem::path& path, const DenseMap& map);

}  // namespace phenopod
