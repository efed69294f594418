#include "phenopod/core/labels.h"

namespace phenopod {

const char* LabelName(Label label) {
  switch (label) {
    case Label::kUnlabeled: return "unlabeled";
    case Label::kStem: return "stem";
    case Label::kLeaf: return "leaf";
    case Label::kGround: return "ground";
    case Label::kStructure: return "structure";
    case Label::kWeed: return "weed";
    case Label::kCrop: return "crop";
    case Label::kOtherPlant: return "other_plant";
  }
  return "?";
}

}  // namespace phenopod
