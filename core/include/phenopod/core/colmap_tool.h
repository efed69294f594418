#pragma once
// The COLMAP binary, checked at run time before a stage relies on it (CMake checked it at build
// time, but a cluster node may have another one on PATH).

#include <string>

namespace phenopod {

// "3.8" from `colmap help`'s first line; throws InternalError when the binary is missing or
// prints no version.
std::string ColmapVersion(const std::string& binary = "colmap");

// Throws InternalError unless the binary is at least MinColmapVersion().
void RequireColmap(const std::string& binary = "colmap");

// Compares dotted versions numerically: -1, 0, 1.
int CompareVersions(const std::string& a, const std::string& b);

}  // namespace phenopod
