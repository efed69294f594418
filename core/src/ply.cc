#include "phenopod/core/ply.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <set>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/build_info.h"
#include "phenopod/core/error.h"

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the PLY codec assumes a little-endian host");

namespace phenopod {
namespace fs = std::filesystem;

namespace {

struct TypeInfo {
  PlyType type;
  const char* canonical;
  const char* sized;
  size_t size;
};

constexpr TypeInfo kTypes[] = {
    {PlyType::kInt8, "char", "int8", 1},      {PlyType::kUInt8, "uchar", "uint8", 1},
    {PlyType::kInt16, "short", "int16", 2},   {PlyType::kUInt16, "ushort", "uint16", 2},
    {PlyType::kInt32, "int", "int32", 4},     {PlyType::kUInt32, "uint", "uint32", 4},
    {PlyType::kFloat32, "float", "float32", 4}, {PlyType::kFloat64, "double", "float64", 8},
};

const TypeInfo& Info(PlyType type) { return kTypes[static_cast<size_t>(type)]; }

bool IsFloat(PlyType t) { return t == PlyType::kFloat32 || t == PlyType::kFloat64; }

// Range of an integer type, for checking values before writing them.
void IntegerRange(PlyType t, double* lo, double* hi) {
  switch (t) {
    case PlyType::kInt8: *lo = -128; *hi = 127; break;
    case PlyType::kUInt8: *lo = 0; *hi = 255; break;
    case PlyType::kInt16: *lo = -32768; *hi = 32767; break;
    case PlyType::kUInt16: *lo = 0; *hi = 65535; break;
    case PlyType::kInt32: *lo = -2147483648.0; *hi = 2147483647.0; break;
    case PlyType::kUInt32: *lo = 0; *hi = 4294967295.0; break;
    default: *lo = -std::numeric_limits<double>::infinity(); *hi = -*lo; break;
  }
}

struct PropertyDecl {
  std::string name;
  PlyType type = PlyType::kFloat32;  // item type for lists
  bool is_list = false;
  PlyType count_type = PlyType::kUInt8;
};

struct ElementDecl {
  std::string name;
  uint64_t count = 0;
  std::vector<PropertyDecl> properties;
  size_t header_line = 0;
};

enum class Body { kAscii, kBinaryLittle, kBinaryBig };

struct Header {
  Body body = Body::kBinaryLittle;
  std::vector<ElementDecl> elements;
  std::vector<std::string> comments;
  size_t body_offset = 0;  // first byte after "end_header\n"
  size_t lines = 0;        // header line count
};

std::vector<std::string> SplitWords(const std::string& line) {
  std::vector<std::string> words;
  std::istringstream s(line);
  std::string w;
  while (s >> w) words.push_back(w);
  return words;
}

class PlyParser {
 public:
  PlyParser(const fs::path& path, const std::string& bytes, const PlyReadOptions& options)
      : path_(path), bytes_(bytes), options_(options) {}

  [[noreturn]] void FailLine(size_t line, const std::string& reason) const {
    throw InputError(path_, "line " + std::to_string(line) + ": " + reason);
  }
  [[noreturn]] void FailByte(size_t offset, const std::string& reason) const {
    throw InputError(path_, "byte " + std::to_string(offset) + ": " + reason);
  }

  Header ParseHeader() {
    Header h;
    size_t pos = 0;
    size_t line_no = 0;
    bool saw_format = false;
    auto next_line = [&](std::string* line) {
      if (pos >= bytes_.size()) return false;
      size_t end = bytes_.find('\n', pos);
      if (end == std::string::npos) end = bytes_.size();
      *line = bytes_.substr(pos, end - pos);
      if (!line->empty() && line->back() == '\r') line->pop_back();
      pos = std::min(end + 1, bytes_.size() + 1);
      ++line_no;
      return true;
    };
    std::string line;
    if (!next_line(&line) || line != "ply")
      FailLine(1, "not a PLY file (the first line must be 'ply')");
    std::set<std::string> element_names;
    while (true) {
      if (!next_line(&line)) FailLine(line_no, "header has no 'end_header' line");
      if (line.size() > 4096) FailLine(line_no, "header line longer than 4096 characters");
      const std::vector<std::string> w = SplitWords(line);
      if (w.empty()) continue;
      if (w[0] == "end_header") break;
      if (w[0] == "comment" || w[0] == "obj_info") {
        if (w[0] == "comment") h.comments.push_back(line.size() > 8 ? line.substr(8) : "");
        continue;
      }
      if (w[0] == "format") {
        if (w.size() != 3) FailLine(line_no, "expected 'format <encoding> 1.0'");
        if (w[1] == "ascii") h.body = Body::kAscii;
        else if (w[1] == "binary_little_endian") h.body = Body::kBinaryLittle;
        else if (w[1] == "binary_big_endian") h.body = Body::kBinaryBig;
        else FailLine(line_no, "unknown encoding '" + w[1] + "'");
        if (w[2] != "1.0") FailLine(line_no, "unsupported PLY version '" + w[2] + "'");
        saw_format = true;
        continue;
      }
      if (w[0] == "element") {
        if (w.size() != 3) FailLine(line_no, "expected 'element <name> <count>'");
        ElementDecl e;
        e.name = w[1];
        e.header_line = line_no;
        if (!element_names.insert(e.name).second)
          FailLine(line_no, "element '" + e.name + "' declared twice");
        if (w[2].empty() || w[2].find_first_not_of("0123456789") != std::string::npos || w[2].size() > 19)
          FailLine(line_no, "element '" + e.name + "' has an invalid count '" + w[2] + "'");
        e.count = std::strtoull(w[2].c_str(), nullptr, 10);
        if (e.count > options_.max_elements)
          FailLine(line_no, "element '" + e.name + "' declares " + w[2] + " items, above the cap of " +
                                std::to_string(options_.max_elements));
        h.elements.push_back(e);
        continue;
      }
      if (w[0] == "property") {
        if (h.elements.empty()) FailLine(line_no, "property before any element");
        PropertyDecl p;
        if (w.size() == 5 && w[1] == "list") {
          auto count_type = PlyTypeFromName(w[2]);
          auto item_type = PlyTypeFromName(w[3]);
          if (!count_type) FailLine(line_no, "unknown type '" + w[2] + "'");
          if (!item_type) FailLine(line_no, "unknown type '" + w[3] + "'");
          if (IsFloat(*count_type)) FailLine(line_no, "list count type must be an integer type");
          p.is_list = true;
          p.count_type = *count_type;
          p.type = *item_type;
          p.name = w[4];
        } else if (w.size() == 3) {
          auto type = PlyTypeFromName(w[1]);
          if (!type) FailLine(line_no, "unknown type '" + w[1] + "' of property '" + w[2] + "'");
          p.type = *type;
          p.name = w[2];
        } else {
          FailLine(line_no, "expected 'property <type> <name>' or 'property list <t> <t> <name>'");
        }
        for (const auto& q : h.elements.back().properties)
          if (q.name == p.name) FailLine(line_no, "property '" + p.name + "' declared twice");
        h.elements.back().properties.push_back(p);
        continue;
      }
      FailLine(line_no, "unknown header keyword '" + w[0] + "'");
    }
    if (!saw_format) FailLine(2, "missing 'format' line");
    h.body_offset = std::min(pos, bytes_.size());
    h.lines = line_no;
    return h;
  }

  // Rejects counts that cannot fit in the rest of the file, before allocating anything.
  void CheckCountsAgainstSize(const Header& h) const {
    const uint64_t remaining = bytes_.size() - h.body_offset;
    for (const auto& e : h.elements) {
      if (e.count == 0) continue;
      uint64_t min_bytes = 0;
      for (const auto& p : e.properties)
        min_bytes += p.is_list ? Info(p.count_type).size : Info(p.type).size;
      if (h.body == Body::kAscii) min_bytes = 2 * e.properties.size();  // "0 " per value
      if (min_bytes == 0) continue;
      // In ASCII the last value of the file needs no separator after it: n items take at least
      // n * min_bytes - 1 bytes.
      const uint64_t available = h.body == Body::kAscii ? remaining + 1 : remaining;
      if (e.count > available / min_bytes)
        FailLine(e.header_line, "element '" + e.name + "' declares " + std::to_string(e.count) +
                                    " items needing at least " + std::to_string(min_bytes) +
                                    " bytes each, but the body has only " +
                                    std::to_string(remaining) + " bytes (truncated file?)");
    }
  }

  // ---- binary ----
  // Which value is being read, for error messages. Kept as pointers and an index and only turned
  // into text on failure: building the string for every value was most of the read time of a
  // 530k-point cloud (perf: string appends and malloc per property).
  struct ValueWhere {
    const std::string* element;
    uint64_t item;
    const std::string* property;
    std::string Text() const { return "element '" + *element + "' #" + std::to_string(item) + ", property '" + *property + "'"; }
  };

  double ReadBinary(PlyType type, bool big, size_t* pos, const ValueWhere& what) {
    const size_t size = Info(type).size;
    if (*pos + size > bytes_.size())
      FailByte(*pos, "truncated body: file ends inside " + what.Text());
    unsigned char raw[8];
    std::memcpy(raw, bytes_.data() + *pos, size);
    if (big) std::reverse(raw, raw + size);
    *pos += size;
    switch (type) {
      case PlyType::kInt8: { int8_t v; std::memcpy(&v, raw, 1); return v; }
      case PlyType::kUInt8: return raw[0];
      case PlyType::kInt16: { int16_t v; std::memcpy(&v, raw, 2); return v; }
      case PlyType::kUInt16: { uint16_t v; std::memcpy(&v, raw, 2); return v; }
      case PlyType::kInt32: { int32_t v; std::memcpy(&v, raw, 4); return v; }
      case PlyType::kUInt32: { uint32_t v; std::memcpy(&v, raw, 4); return v; }
      case PlyType::kFloat32: { float v; std::memcpy(&v, raw, 4); return v; }
      case PlyType::kFloat64: { double v; std::memcpy(&v, raw, 8); return v; }
    }
    return 0;
  }

  // ---- ascii ----
  struct Token {
    const char* begin;
    size_t length;
  };
  bool NextToken(size_t* pos, Token* token) {
    while (*pos < bytes_.size() && std::isspace(static_cast<unsigned char>(bytes_[*pos]))) {
      if (bytes_[*pos] == '\n') ++line_;
      ++*pos;
    }
    if (*pos >= bytes_.size()) return false;
    size_t start = *pos;
    while (*pos < bytes_.size() && !std::isspace(static_cast<unsigned char>(bytes_[*pos]))) ++*pos;
    token->begin = bytes_.data() + start;
    token->length = *pos - start;
    return true;
  }
  double ReadAscii(PlyType type, size_t* pos, const ValueWhere& what) {
    Token t;
    if (!NextToken(pos, &t)) FailLine(line_, "truncated body: file ends before " + what.Text());
    std::string text(t.begin, t.length);
    char* end = nullptr;
    errno = 0;
    double v = std::strtod(text.c_str(), &end);
    if (end != text.c_str() + text.size())
      FailLine(line_, "'" + text + "' is not a number (" + what.Text() + ")");
    if (!IsFloat(type)) {
      double lo, hi;
      IntegerRange(type, &lo, &hi);
      if (v != std::floor(v) || v < lo || v > hi)
        FailLine(line_, "'" + text + "' is not a valid " + std::string(Info(type).canonical) + " (" + what.Text() + ")");
    }
    return v;
  }

  PlyCloud ReadBody(const Header& h, PlyReadReport* report) {
    PlyCloud cloud;
    const bool ascii = h.body == Body::kAscii;
    const bool big = h.body == Body::kBinaryBig;
    size_t pos = h.body_offset;
    line_ = h.lines + 1;
    for (const auto& e : h.elements) {
      const bool is_vertex = e.name == "vertex";
      const bool is_face = e.name == "face";
      std::vector<std::vector<double>> columns;
      if (is_vertex) {
        columns.resize(e.properties.size());
        for (auto& c : columns) c.reserve(e.count);
      }
      int face_list = -1;
      if (is_face) {
        for (size_t i = 0; i < e.properties.size(); ++i)
          if (e.properties[i].is_list && (e.properties[i].name == "vertex_indices" || e.properties[i].name == "vertex_index"))
            face_list = static_cast<int>(i);
        // An empty face element needs no list (PCL writes "element face 0" with no properties).
        if (face_list < 0 && e.count > 0)
          FailLine(e.header_line, "element 'face' has no 'vertex_indices' list");
        cloud.faces.reserve(e.count);
      }
      for (uint64_t item = 0; item < e.count; ++item) {
        for (size_t pi = 0; pi < e.properties.size(); ++pi) {
          const PropertyDecl& p = e.properties[pi];
          const ValueWhere what{&e.name, item, &p.name};
          if (!p.is_list) {
            const double v = ascii ? ReadAscii(p.type, &pos, what) : ReadBinary(p.type, big, &pos, what);
            if (is_vertex) columns[pi].push_back(v);
            continue;
          }
          const size_t count_at = pos;
          const double n = ascii ? ReadAscii(p.count_type, &pos, what) : ReadBinary(p.count_type, big, &pos, what);
          if (n < 0) FailByte(count_at, "negative list length in " + what.Text());
          const uint64_t count = static_cast<uint64_t>(n);
          if (!ascii && count * Info(p.type).size > bytes_.size() - pos)
            FailByte(count_at, "truncated body: list of " + std::to_string(count) + " items in " + what.Text() + " runs past the end of the file");
          // In ASCII each item after the count takes at least 2 bytes (" 0"). Checked before the
          // reserve below, so a huge declared length cannot allocate.
          if (ascii && count > (bytes_.size() - pos) / 2)
            FailLine(line_, "truncated body: list of " + std::to_string(count) + " items in " + what.Text() + " runs past the end of the file");
          std::vector<uint32_t> indices;
          const bool keep = is_face && static_cast<int>(pi) == face_list;
          if (keep) indices.reserve(count);
          for (uint64_t k = 0; k < count; ++k) {
            const double v = ascii ? ReadAscii(p.type, &pos, what) : ReadBinary(p.type, big, &pos, what);
            if (keep) {
              if (v < 0 || v != std::floor(v)) FailByte(count_at, "invalid vertex index in " + what.Text());
              indices.push_back(static_cast<uint32_t>(v));
            }
          }
          if (keep) cloud.faces.push_back(std::move(indices));
        }
      }
      if (is_vertex) {
        for (size_t pi = 0; pi < e.properties.size(); ++pi) {
          if (e.properties[pi].is_list) continue;  // per-vertex lists are not kept
          cloud.SetColumn(e.properties[pi].name, e.properties[pi].type, std::move(columns[pi]));
        }
      }
    }
    if (report != nullptr)
      report->encoding = ascii ? PlyEncoding::kAscii : PlyEncoding::kBinaryLittleEndian;
    return cloud;
  }

 private:
  const fs::path& path_;
  const std::string& bytes_;
  const PlyReadOptions& options_;
  size_t line_ = 0;
};

}  // namespace

const char* PlyTypeName(PlyType type) { return Info(type).canonical; }
size_t PlyTypeSize(PlyType type) { return Info(type).size; }

std::optional<PlyType> PlyTypeFromName(const std::string& name) {
  for (const auto& t : kTypes)
    if (name == t.canonical || name == t.sized) return t.type;
  return std::nullopt;
}

PlyColumn& PlyCloud::SetColumn(const std::string& name, PlyType type, std::vector<double> values) {
  if (columns_.empty()) {
    size_ = values.size();
  } else if (values.size() != size_) {
    throw InternalError("PLY column '" + name + "' has " + std::to_string(values.size()) +
                        " values for a cloud of " + std::to_string(size_));
  }
  for (auto& c : columns_) {
    if (c.name == name) {
      c.type = type;
      c.values = std::move(values);
      return c;
    }
  }
  columns_.push_back(PlyColumn{name, type, std::move(values)});
  return columns_.back();
}

bool PlyCloud::Has(const std::string& name) const { return Find(name) != nullptr; }

const PlyColumn* PlyCloud::Find(const std::string& name) const {
  for (const auto& c : columns_)
    if (c.name == name) return &c;
  return nullptr;
}

const PlyColumn& PlyCloud::Column(const std::string& name) const {
  const PlyColumn* c = Find(name);
  if (c == nullptr) throw InternalError("PLY cloud has no column '" + name + "'");
  return *c;
}

PlyColumn& PlyCloud::Column(const std::string& name) {
  return const_cast<PlyColumn&>(static_cast<const PlyCloud&>(*this).Column(name));
}

void PlyCloud::RemoveColumn(const std::string& name) {
  columns_.erase(std::remove_if(columns_.begin(), columns_.end(),
                                [&](const PlyColumn& c) { return c.name == name; }),
                 columns_.end());
  if (columns_.empty()) size_ = 0;
}

void PlyCloud::KeepRows(const std::vector<bool>& keep) {
  if (!faces.empty()) throw InternalError("PlyCloud::KeepRows on a mesh would break its faces");
  if (keep.size() != size_) throw InternalError("PlyCloud::KeepRows: mask size mismatch");
  size_t kept = 0;
  for (auto& c : columns_) {
    kept = 0;
    for (size_t i = 0; i < size_; ++i)
      if (keep[i]) c.values[kept++] = c.values[i];
    c.values.resize(kept);
  }
  size_ = columns_.empty() ? 0 : kept;
}

PlyCloud ReadPly(const fs::path& path, const PlyReadOptions& options, PlyReadReport* report) {
  const std::string bytes = ReadFile(path);
  if (bytes.empty()) throw InputError(path, "empty file (0 bytes), not a PLY");
  PlyParser parser(path, bytes, options);
  const Header header = parser.ParseHeader();
  parser.CheckCountsAgainstSize(header);
  PlyCloud cloud = parser.ReadBody(header, report);
  cloud.comments = header.comments;

  if (options.require_xyz) {
    for (const char* axis : {"x", "y", "z"}) {
      const PlyColumn* c = cloud.Find(axis);
      if (c == nullptr) throw InputError(path, std::string("vertex element has no '") + axis + "' property");
    }
  }
  for (const auto& face : cloud.faces)
    for (uint32_t index : face)
      if (index >= cloud.size())
        throw InputError(path, "face refers to vertex " + std::to_string(index) + " of " + std::to_string(cloud.size()));

  // Non-finite coordinates: handled explicitly, never passed on silently.
  if (cloud.Has("x") && cloud.Has("y") && cloud.Has("z")) {
    const auto& x = cloud.Column("x").values;
    const auto& y = cloud.Column("y").values;
    const auto& z = cloud.Column("z").values;
    std::vector<bool> keep(cloud.size(), true);
    size_t bad = 0;
    for (size_t i = 0; i < cloud.size(); ++i) {
      if (std::isfinite(x[i]) && std::isfinite(y[i]) && std::isfinite(z[i])) continue;
      if (options.non_finite == NonFinitePolicy::kReject) {
        std::ostringstream s;
        s << "vertex " << i << " has a non-finite coordinate (" << x[i] << ", " << y[i] << ", " << z[i] << ")";
        throw InputError(path, s.str());
      }
      keep[i] = false;
      ++bad;
    }
    if (bad > 0) {
      if (!cloud.faces.empty())
        throw InputError(path, std::to_string(bad) + " vertices of a mesh have non-finite coordinates");
      cloud.KeepRows(keep);
    }
    if (report != nullptr) report->non_finite_dropped = bad;
  }
  if (cloud.empty() && !options.allow_empty)
    throw InputError(path, "the cloud has no vertices with finite coordinates (an empty result upstream?)");
  return cloud;
}

void RequireColumns(const PlyCloud& cloud, const fs::path& path, const std::vector<std::string>& names) {
  for (const auto& name : names)
    if (!cloud.Has(name)) throw InputError(path, "vertex element has no '" + name + "' property");
}

namespace {

void AppendBinary(std::string* out, PlyType type, double v) {
  char raw[8];
  switch (type) {
    case PlyType::kInt8: { int8_t x = static_cast<int8_t>(v); std::memcpy(raw, &x, 1); break; }
    case PlyType::kUInt8: { uint8_t x = static_cast<uint8_t>(v); std::memcpy(raw, &x, 1); break; }
    case PlyType::kInt16: { int16_t x = static_cast<int16_t>(v); std::memcpy(raw, &x, 2); break; }
    case PlyType::kUInt16: { uint16_t x = static_cast<uint16_t>(v); std::memcpy(raw, &x, 2); break; }
    case PlyType::kInt32: { int32_t x = static_cast<int32_t>(v); std::memcpy(raw, &x, 4); break; }
    case PlyType::kUInt32: { uint32_t x = static_cast<uint32_t>(v); std::memcpy(raw, &x, 4); break; }
    case PlyType::kFloat32: { float x = static_cast<float>(v); std::memcpy(raw, &x, 4); break; }
    case PlyType::kFloat64: std::memcpy(raw, &v, 8); break;
  }
  out->append(raw, Info(type).size);
}

void AppendAscii(std::string* out, PlyType type, double v) {
  char buffer[40];
  if (type == PlyType::kFloat32) std::snprintf(buffer, sizeof buffer, "%.9g", v);
  else if (type == PlyType::kFloat64) std::snprintf(buffer, sizeof buffer, "%.17g", v);
  else std::snprintf(buffer, sizeof buffer, "%.0f", v);
  out->append(buffer);
}

}  // namespace

void WritePly(const fs::path& path, const PlyCloud& cloud, PlyEncoding encoding) {
  // Integer columns must hold values their type can store; a silent wrap would corrupt labels.
  for (const auto& c : cloud.columns()) {
    if (c.name.empty() || c.name.find_first_of(" \t\n") != std::string::npos)
      throw InternalError("PLY column name '" + c.name + "' is not a single word");
    if (IsFloat(c.type)) continue;
    double lo, hi;
    IntegerRange(c.type, &lo, &hi);
    for (double v : c.values)
      if (!(v >= lo && v <= hi) || v != std::floor(v))
        throw InternalError("PLY column '" + c.name + "' holds " + std::to_string(v) +
                            ", which a " + PlyTypeName(c.type) + " cannot store");
  }
  const bool ascii = encoding == PlyEncoding::kAscii;
  std::string header = "ply\nformat ";
  header += ascii ? "ascii 1.0\n" : "binary_little_endian 1.0\n";
  // The version only: the commit goes into each stage's marker, and a commit in the bytes would
  // make rebuilt artefacts (sample scenes, simulated scans) differ from commit to commit.
  header += std::string("comment phenopod ") + ToolVersion() + "\n";
  for (const auto& comment : cloud.comments) {
    if (comment.rfind("phenopod ", 0) == 0) continue;  // replaced by this writer's own line
    if (comment.find('\n') != std::string::npos) throw InternalError("PLY comment with a newline");
    header += "comment " + comment + "\n";
  }
  header += "element vertex " + std::to_string(cloud.size()) + "\n";
  for (const auto& c : cloud.columns()) header += std::string("property ") + PlyTypeName(c.type) + " " + c.name + "\n";
  if (!cloud.faces.empty()) {
    header += "element face " + std::to_string(cloud.faces.size()) + "\n";
    header += "property list uchar int vertex_indices\n";
  }
  header += "end_header\n";

  AtomicOutputFile out(path);
  out.Write(header);
  std::string buffer;
  constexpr size_t kFlushBytes = 1 << 20;
  const auto& columns = cloud.columns();
  for (size_t i = 0; i < cloud.size(); ++i) {
    for (size_t c = 0; c < columns.size(); ++c) {
      if (ascii) {
        if (c > 0) buffer.push_back(' ');
        AppendAscii(&buffer, columns[c].type, columns[c].values[i]);
      } else {
        AppendBinary(&buffer, columns[c].type, columns[c].values[i]);
      }
    }
    if (ascii) buffer.push_back('\n');
    if (buffer.size() > kFlushBytes) {
      out.Write(buffer);
      buffer.clear();
    }
  }
  for (const auto& face : cloud.faces) {
    if (face.size() > 255) throw InternalError("PLY face with more than 255 vertices");
    if (ascii) {
      buffer += std::to_string(face.size());
      for (uint32_t v : face) buffer += " " + std::to_string(v);
      buffer.push_back('\n');
    } else {
      AppendBinary(&buffer, PlyType::kUInt8, static_cast<double>(face.size()));
      for (uint32_t v : face) AppendBinary(&buffer, PlyType::kInt32, v);
    }
    if (buffer.size() > kFlushBytes) {
      out.Write(buffer);
      buffer.clear();
    }
  }
  out.Write(buffer);
  out.Commit();
}

}  // namespace phenopod
