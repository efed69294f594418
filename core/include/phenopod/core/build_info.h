#pragma once
// Version and commit of this build, written by cmake/WriteBuildInfo.cmake.

namespace phenopod {

const char* ToolVersion();
const char* GitCommit();
const char* MinColmapVersion();

}  // namespace phenopod
