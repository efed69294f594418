#pragma once
// The one label enum of FORMATS.md, used in every PLY `label` column and every labels PNG.

#include <cstdint>

namespace phenopod {

enum class Label : uint8_t {
  kUnlabeled = 0,
  kStem = 1,
  kLeaf = 2,
  kGround = 3,      // ground or soil
  kStructure = 4,   // pot, bench, backdrop, rig
  kWeed = 5,
  kCrop = 6,        // whole crop plant, for crop/weed tasks
  kOtherPlant = 7,  // e.g. a plant of the neighbouring row
};

constexpr uint8_t LabelValue(Label label) { return static_cast<uint8_t>(label); }
const char* LabelName(Label label);

}  // namespace phenopod
