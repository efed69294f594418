#pragma once
// The simulated sensors: the field pod's ten-camera rig on its arm, the greenhouse RGB-D
// camera, and what each does to a rendered image (exposure, noise, blur, Kinect depth).

#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "phenopod/core/camera_model.h"
#include "phenopod/core/scan.h"
#include "phenopod/simulate/options.h"
#include "phenopod/simulate/random.h"
#include "phenopod/simulate/render.h"

namespace phenopod::sim {

// Ten cameras, cam00..cam09: eight forward in two rows of four (cam00-03 top, cam04-07 bottom)
// `baseline_m` apart, and two end cameras (cam08 left, cam09 right) verged inwards. The pod
// frame is the OpenCV camera frame of the rig centre: x right, y down, z forward.
std::vector<RigCamera> PodRig(const PodOptions& options);

// The pod at arm height `height` (its centre's z), `distance` in front of the stem axis on the
// -y side, looking along +y with its rows horizontal.
Eigen::Matrix4d WorldFromPod(double distance, double height);

// The Kinect-like camera (PINHOLE), and its pose in the plant's frame when the turntable stands
// at `turntable_deg`: the plant turns by +deg about z, so in the plant frame the camera turns
// by -deg.
RigCamera TurntableCamera(const TurntableOptions& options);
Eigen::Matrix4d TurntableWorldFromCamera(const TurntableOptions& options, double turntable_deg);

// Linear RGB render -> 8-bit grey image with exposure gain, shot and read noise, gamma, and
// optional horizontal motion blur.
cv::Mat PodImage(const RenderResult& render, double exposure_gain, const PodOptions& options, Rng& rng);

// Linear RGB render -> 8-bit BGR image (for cv::imwrite) with noise and gamma.
cv::Mat ColourImage(const RenderResult& render, double noise_sigma_dn, Rng& rng);

// Rendered depth -> Kinect-like 16-bit depth in millimetres (0 = no reading): disparity
// quantisation, noise growing with z^2, holes at grazing angles and silhouette edges.
cv::Mat KinectDepth(const RenderResult& render, const TurntableOptions& options,
                    const CameraIntrinsics& camera, Rng& rng);

}  // namespace phenopod::sim
