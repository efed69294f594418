#include "phenopod/core/colmap_tool.h"

#include <array>
#include <cstdio>
#include <memory>
#include <regex>
#include <sstream>

#include "phenopod/core/build_info.h"
#include "phenopod/core/error.h"

namespace phenopod {

int CompareVersions(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  while (sa.good() || sb.good()) {
    long x = 0, y = 0;
    std::string part;
    if (std::getline(sa, part, '.') && !part.empty()) x = std::strtol(part.c_str(), nullptr, 10);
    part.clear();
    if (std::getline(sb, part, '.') && !part.empty()) y = std::strtol(part.c_str(), nullptr, 10);
    if (x != y) return x < y ? -1 : 1;
  }
  return 0;
}

std::string ColmapVersion(const std::string& binary) {
  const std::string command = "'" + binary + "' help 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(::popen(command.c_str(), "r"), ::pclose);
  if (!pipe) throw InternalError("cannot run '" + binary + "'");
  std::string output;
  std::array<char, 512> buffer;
  while (std::fgets(buffer.data(), buffer.size(), pipe.get()) != nullptr && output.size() < 65536)
    output += buffer.data();
  static const std::regex kVersion("COLMAP ([0-9]+\\.[0-9]+(\\.[0-9]+)?)");
  std::smatch match;
  if (!std::regex_search(output, match, kVersion))
    throw InternalError("'" + binary + "' is not on PATH or printed no COLMAP version; install it with scripts/setup (apt-get install colmap)");
  return match[1];
}

void RequireColmap(const std::string& binary) {
  const std::string version = ColmapVersion(binary);
  if (CompareVersions(version, MinColmapVersion()) < 0)
    throw InternalError("COLMAP " + version + " ('" + binary + "') is older than the required " + MinColmapVersion());
}

}  // namespace phenopod
