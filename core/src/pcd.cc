#include "phenopod/core/pcd.h"

#include <cmath>
#include <cstring>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"

namespace phenopod {
namespace fs = std::filesystem;

bool PcdCloud::Has(const std::string& name) const {
  for (const auto& n : field_names)
    if (n == name) return true;
  return false;
}

const std::vector<double>& PcdCloud::Field(const std::string& name) const {
  for (size_t i = 0; i < field_names.size(); ++i)
    if (field_names[i] == name) return fields[i];
  throw InternalError("PCD cloud has no field '" + name + "'");
}

namespace {

struct FieldDecl {
  std::string name;
  size_t size = 4;
  char type = 'F';
  size_t count = 1;
};

std::vector<std::string> Words(const std::string& line) {
  std::vector<std::string> w;
  std::istringstream s(line);
  std::string x;
  while (s >> x) w.push_back(x);
  return w;
}

bool ParseUnsigned(const std::string& text, uint64_t* value) {
  if (text.empty() || text.size() > 19 || text.find_first_not_of("0123456789") != std::string::npos)
    return false;
  *value = std::strtoull(text.c_str(), nullptr, 10);
  return true;
}

double DecodeValue(const unsigned char* p, const FieldDecl& f) {
  switch (f.type) {
    case 'F':
      if (f.size == 4) { float v; std::memcpy(&v, p, 4); return v; }
      { double v; std::memcpy(&v, p, 8); return v; }
    case 'I':
      switch (f.size) {
        case 1: { int8_t v; std::memcpy(&v, p, 1); return v; }
        case 2: { int16_t v; std::memcpy(&v, p, 2); return v; }
        case 4: { int32_t v; std::memcpy(&v, p, 4); return v; }
        default: { int64_t v; std::memcpy(&v, p, 8); return static_cast<double>(v); }
      }
    default:
      switch (f.size) {
        case 1: return p[0];
        case 2: { uint16_t v; std::memcpy(&v, p, 2); return v; }
        case 4: { uint32_t v; std::memcpy(&v, p, 4); return v; }
        default: { uint64_t v; std::memcpy(&v, p, 8); return static_cast<double>(v); }
      }
  }
}

// LZF (liblzf's format, as PCL writes it), decoded with a bounds check on every read and copy.
// Returns an empty string on success, else the reason.
std::string LzfDecompress(const unsigned char* in, size_t in_size, unsigned char* out, size_t out_size) {
  size_t ip = 0, op = 0;
  while (ip < in_size) {
    const unsigned ctrl = in[ip++];
    if (ctrl < 32) {
      const size_t length = ctrl + 1;
      if (ip + length > in_size) return "compressed data ends inside a literal run";
      if (op + length > out_size) return "compressed data expands beyond its declared size";
      std::memcpy(out + op, in + ip, length);
      ip += length;
      op += length;
    } else {
      size_t length = ctrl >> 5;
      if (ip >= in_size) return "compressed data ends inside a back reference";
      if (length == 7) {
        length += in[ip++];
        if (ip >= in_size) return "compressed data ends inside a back reference";
      }
      const size_t back = ((ctrl & 0x1f) << 8) + in[ip++] + 1;
      length += 2;
      if (back > op) return "back reference before the start of the data";
      if (op + length > out_size) return "compressed data expands beyond its declared size";
      for (size_t k = 0; k < length; ++k, ++op) out[op] = out[op - back];  // may overlap
    }
  }
  if (op != out_size) return "compressed data expands to " + std::to_string(op) + " bytes, declared " + std::to_string(out_size);
  return "";
}

[[noreturn]] void FailLine(const fs::path& path, size_t line, const std::string& why) {
  throw InputError(path, "line " + std::to_string(line) + ": " + why);
}
[[noreturn]] void FailByte(const fs::path& path, size_t offset, const std::string& why) {
  throw InputError(path, "byte " + std::to_string(offset) + ": " + why);
}

}  // namespace

PcdCloud ReadPcd(const fs::path& path, const PcdReadOptions& options) {
  const std::string bytes = ReadFile(path);
  std::vector<FieldDecl> fields;
  uint64_t width = 0, height = 0, points = 0;
  bool have_width = false, have_height = false, have_points = false;
  std::string data;
  size_t pos = 0, line_no = 0;
  std::vector<size_t> sizes, counts;
  std::vector<char> types;
  while (data.empty()) {
    if (pos >= bytes.size()) FailLine(path, line_no, "header has no DATA line (not a PCD file?)");
    size_t end = bytes.find('\n', pos);
    if (end == std::string::npos) end = bytes.size();
    std::string line = bytes.substr(pos, end - pos);
    pos = std::min(end + 1, bytes.size());
    ++line_no;
    if (line.size() > 4096) FailLine(path, line_no, "header line longer than 4096 characters (not a PCD file?)");
    const auto w = Words(line);
    if (w.empty() || w[0][0] == '#') continue;
    const std::string& key = w[0];
    if (key == "VERSION") continue;
    if (key == "FIELDS") {
      for (size_t i = 1; i < w.size(); ++i) fields.push_back({w[i]});
    } else if (key == "SIZE" || key == "COUNT") {
      for (size_t i = 1; i < w.size(); ++i) {
        uint64_t v;
        if (!ParseUnsigned(w[i], &v)) FailLine(path, line_no, key + " value '" + w[i] + "' is not a number");
        (key == "SIZE" ? sizes : counts).push_back(v);
      }
    } else if (key == "TYPE") {
      for (size_t i = 1; i < w.size(); ++i) {
        if (w[i].size() != 1 || std::string("FIU").find(w[i][0]) == std::string::npos)
          FailLine(path, line_no, "TYPE '" + w[i] + "' is not F, I or U");
        types.push_back(w[i][0]);
      }
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      uint64_t v = 0;
      if (w.size() != 2 || !ParseUnsigned(w[1], &v)) FailLine(path, line_no, key + " needs one unsigned number");
      if (key == "WIDTH") { width = v; have_width = true; }
      if (key == "HEIGHT") { height = v; have_height = true; }
      if (key == "POINTS") { points = v; have_points = true; }
    } else if (key == "VIEWPOINT") {
      continue;
    } else if (key == "DATA") {
      if (w.size() != 2) FailLine(path, line_no, "DATA needs one of ascii, binary, binary_compressed");
      data = w[1];
      if (data != "ascii" && data != "binary" && data != "binary_compressed")
        FailLine(path, line_no, "unknown DATA encoding '" + data + "'");
    } else {
      FailLine(path, line_no, "unknown header keyword '" + key + "'");
    }
  }
  if (fields.empty()) FailLine(path, line_no, "no FIELDS declared");
  if (sizes.size() != fields.size() || types.size() != fields.size())
    FailLine(path, line_no, "FIELDS, SIZE and TYPE must have the same number of entries");
  if (counts.empty()) counts.assign(fields.size(), 1);
  if (counts.size() != fields.size()) FailLine(path, line_no, "COUNT must have one entry per field");
  if (!have_width) FailLine(path, line_no, "missing WIDTH");
  if (!have_height) height = 1;
  if (!have_points) points = width * height;
  if (width == 0 || height == 0) FailLine(path, line_no, "WIDTH and HEIGHT must be positive (empty cloud)");
  if (width > options.max_points || height > options.max_points || width * height > options.max_points)
    FailLine(path, line_no, "WIDTH x HEIGHT = " + std::to_string(width) + " x " + std::to_string(height) + " exceeds the cap of " + std::to_string(options.max_points) + " points");
  if (points != width * height)
    FailLine(path, line_no, "POINTS " + std::to_string(points) + " does not equal WIDTH x HEIGHT = " + std::to_string(width * height));
  if (options.require_organized && height < 2)
    FailLine(path, line_no, "expected an organized cloud (HEIGHT > 1), found HEIGHT " + std::to_string(height));

  size_t point_size = 0;
  for (size_t i = 0; i < fields.size(); ++i) {
    fields[i].size = sizes[i];
    fields[i].type = types[i];
    fields[i].count = counts[i];
    const bool ok_size = types[i] == 'F' ? (sizes[i] == 4 || sizes[i] == 8)
                                         : (sizes[i] == 1 || sizes[i] == 2 || sizes[i] == 4 || sizes[i] == 8);
    if (!ok_size) FailLine(path, line_no, "field '" + fields[i].name + "' has an invalid SIZE " + std::to_string(sizes[i]) + " for TYPE " + types[i]);
    if (counts[i] == 0 || counts[i] > 1024) FailLine(path, line_no, "field '" + fields[i].name + "' has an invalid COUNT");
    point_size += sizes[i] * counts[i];
  }

  PcdCloud cloud;
  cloud.width = static_cast<uint32_t>(width);
  cloud.height = static_cast<uint32_t>(height);
  // Output columns: one per value; "_" fields are PCL's padding and are dropped.
  std::vector<int> column_of;  // per (field, element) → output column or -1
  for (const auto& f : fields) {
    for (size_t k = 0; k < f.count; ++k) {
      if (f.name == "_") {
        column_of.push_back(-1);
        continue;
      }
      column_of.push_back(static_cast<int>(cloud.field_names.size()));
      cloud.field_names.push_back(f.count == 1 ? f.name : f.name + "_" + std::to_string(k));
    }
  }
  const size_t n = static_cast<size_t>(points);
  const size_t body = pos;
  const size_t remaining = bytes.size() - body;
  const auto* raw = reinterpret_cast<const unsigned char*>(bytes.data()) + body;

  // Every declared size is checked against the file before the columns are allocated, so a tiny
  // file declaring a huge cloud fails at once instead of allocating gigabytes first.
  uint32_t compressed_size = 0, uncompressed_size = 0;
  if (data == "ascii") {
    // At least "0 " per value; the file's last value needs no separator after it.
    const size_t values = n * column_of.size();
    if (2 * values > remaining + 1)
      FailLine(path, line_no + 1, "truncated body: " + std::to_string(n) + " points of " + std::to_string(column_of.size()) + " values need at least " + std::to_string(2 * values - 1) + " bytes, " + std::to_string(remaining) + " remain");
  } else if (data == "binary") {
    if (remaining < n * point_size)
      FailByte(path, body, "truncated body: " + std::to_string(n) + " points of " + std::to_string(point_size) + " bytes need " + std::to_string(n * point_size) + " bytes, " + std::to_string(remaining) + " remain");
  } else {
    // binary_compressed: two uint32 sizes, then LZF of the fields laid out one after another.
    if (remaining < 8) FailByte(path, body, "truncated body: missing the compressed block sizes");
    std::memcpy(&compressed_size, raw, 4);
    std::memcpy(&uncompressed_size, raw + 4, 4);
    if (uncompressed_size != n * point_size)
      FailByte(path, body + 4, "declared uncompressed size " + std::to_string(uncompressed_size) + " does not equal " + std::to_string(n) + " points x " + std::to_string(point_size) + " bytes");
    if (compressed_size > remaining - 8)
      FailByte(path, body, "truncated body: compressed block of " + std::to_string(compressed_size) + " bytes, " + std::to_string(remaining - 8) + " remain");
    // LZF's densest token, a long back reference, is 3 bytes for 264: no stream expands more.
    constexpr uint64_t kLzfMaxExpansion = 88;
    if (uncompressed_size > kLzfMaxExpansion * compressed_size)
      FailByte(path, body, "compressed block of " + std::to_string(compressed_size) + " bytes cannot expand to the declared " + std::to_string(uncompressed_size) + " bytes");
  }
  cloud.fields.assign(cloud.field_names.size(), std::vector<double>(n));

  if (data == "ascii") {
    std::istringstream in(bytes.substr(body));
    for (size_t p = 0; p < n; ++p) {
      size_t slot = 0;
      for (const auto& f : fields) {
        for (size_t k = 0; k < f.count; ++k, ++slot) {
          std::string token;
          if (!(in >> token)) FailLine(path, line_no + 1 + p, "truncated body: point " + std::to_string(p) + " of " + std::to_string(n) + " is missing field '" + f.name + "'");
          char* end = nullptr;
          double v = std::strtod(token.c_str(), &end);
          if (end != token.c_str() + token.size()) FailLine(path, line_no + 1 + p, "'" + token + "' is not a number (field '" + f.name + "')");
          if (column_of[slot] >= 0) cloud.fields[static_cast<size_t>(column_of[slot])][p] = v;
        }
      }
    }
    return cloud;
  }

  std::vector<unsigned char> decompressed;
  if (data == "binary") {
    size_t slot_offset = 0;
    std::vector<size_t> offsets;
    for (const auto& f : fields)
      for (size_t k = 0; k < f.count; ++k) { offsets.push_back(slot_offset); slot_offset += f.size; }
    for (size_t p = 0; p < n; ++p) {
      size_t slot = 0;
      for (const auto& f : fields)
        for (size_t k = 0; k < f.count; ++k, ++slot)
          if (column_of[slot] >= 0)
            cloud.fields[static_cast<size_t>(column_of[slot])][p] = DecodeValue(raw + p * point_size + offsets[slot], f);
    }
    return cloud;
  }

  // binary_compressed, its sizes checked above.
  decompressed.resize(uncompressed_size);
  const std::string why = LzfDecompress(raw + 8, compressed_size, decompressed.data(), decompressed.size());
  if (!why.empty()) FailByte(path, body + 8, why);
  // PCL lays the block out field by field: all points' values of field 0, then field 1, ...
  size_t block = 0, slot_base = 0;
  for (const auto& f : fields) {
    const size_t field_bytes = f.size * f.count;
    for (size_t p = 0; p < n; ++p) {
      for (size_t k = 0; k < f.count; ++k) {
        const int column = column_of[slot_base + k];
        if (column >= 0)
          cloud.fields[static_cast<size_t>(column)][p] =
              DecodeValue(decompressed.data() + block + p * field_bytes + k * f.size, f);
      }
    }
    block += field_bytes * n;
    slot_base += f.count;
  }
  return cloud;
}

void WritePcd(const fs::path& path, const PcdCloud& cloud, PcdEncoding encoding) {
  const size_t n = cloud.size();
  if (cloud.fields.size() != cloud.field_names.size()) throw InternalError("PcdCloud fields/names mismatch");
  for (const auto& f : cloud.fields)
    if (f.size() != n) throw InternalError("PcdCloud field size does not match width x height");
  std::ostringstream h;
  h << "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS";
  for (const auto& name : cloud.field_names) h << ' ' << name;
  h << "\nSIZE";
  for (size_t i = 0; i < cloud.field_names.size(); ++i) h << " 4";
  h << "\nTYPE";
  for (size_t i = 0; i < cloud.field_names.size(); ++i) h << " F";
  h << "\nCOUNT";
  for (size_t i = 0; i < cloud.field_names.size(); ++i) h << " 1";
  h << "\nWIDTH " << cloud.width << "\nHEIGHT " << cloud.height << "\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << n << "\nDATA "
    << (encoding == PcdEncoding::kAscii ? "ascii" : encoding == PcdEncoding::kBinary ? "binary" : "binary_compressed") << "\n";
  std::string out = h.str();
  const size_t nf = cloud.fields.size();
  if (encoding == PcdEncoding::kAscii) {
    char buffer[32];
    for (size_t p = 0; p < n; ++p) {
      for (size_t f = 0; f < nf; ++f) {
        std::snprintf(buffer, sizeof buffer, "%s%.9g", f ? " " : "", cloud.fields[f][p]);
        out += buffer;
      }
      out += '\n';
    }
  } else if (encoding == PcdEncoding::kBinary) {
    out.reserve(out.size() + n * nf * 4);
    for (size_t p = 0; p < n; ++p)
      for (size_t f = 0; f < nf; ++f) {
        const float v = static_cast<float>(cloud.fields[f][p]);
        out.append(reinterpret_cast<const char*>(&v), 4);
      }
  } else {
    std::string plain;
    plain.reserve(n * nf * 4);
    for (size_t f = 0; f < nf; ++f)
      for (size_t p = 0; p < n; ++p) {
        const float v = static_cast<float>(cloud.fields[f][p]);
        plain.append(reinterpret_cast<const char*>(&v), 4);
      }
    // Literal-only LZF: valid for every LZF decoder (PCL's included), without a compressor of
    // our own; artefacts are written binary, this exists so tests can make compressed files.
    std::string packed;
    for (size_t i = 0; i < plain.size(); i += 32) {
      const size_t length = std::min<size_t>(32, plain.size() - i);
      packed.push_back(static_cast<char>(length - 1));
      packed.append(plain, i, length);
    }
    const uint32_t sizes[2] = {static_cast<uint32_t>(packed.size()), static_cast<uint32_t>(plain.size())};
    out.append(reinterpret_cast<const char*>(sizes), 8);
    out += packed;
  }
  WriteFileAtomic(path, out);
}

}  // namespace phenopod
