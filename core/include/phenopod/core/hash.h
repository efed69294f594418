#pragma once
// Content hashes for provenance and skip decisions. SHA-256 through OpenSSL's EVP interface:
// a well-kept library, and collisions are not a concern at campaign scale.

#include <filesystem>
#include <string>
#include <string_view>

namespace phenopod {

// Hex SHA-256 of a byte string.
std::string Sha256Hex(std::string_view bytes);

// Hex SHA-256 of a file's content, streamed. Throws InputError if the file cannot be read.
std::string Sha256File(const std::filesystem::path& path);

// Incremental SHA-256, for hashing several pieces (a folder's files, a config) into one digest.
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void Update(std::string_view bytes);
  std::string FinalHex();

 private:
  void* ctx_;  // EVP_MD_CTX*, kept opaque so OpenSSL's headers stay out of ours
};

}  // namespace phenopod
