#pragma once
// An output file whose every byte is checked: it cannot be opened -> InputError (a bad output path); close()
// checks that everything written reached the file (a full disk, an I/O error) -> RuntimeFailure naming it. The
// destructor closes without checking (the path an exception takes).
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <string>
#include <utility>

#include "tagvio/core/errors.hpp"

namespace tagvio {

struct OutFile {
  std::FILE* f = nullptr;
  std::string path;
  OutFile() = default;
  explicit OutFile(const std::string& p) : path(p) {
    f = std::fopen(p.c_str(), "w");
    if (!f) throw InputError(p, 0, std::string("cannot open for writing: ") + std::strerror(errno));
  }
  void close() {
    if (!f) return;
    const bool bad = std::ferror(f) != 0;
    const int err = errno;
    const bool close_failed = std::fclose(f) != 0;
    f = nullptr;
    if (bad || close_failed)
      throw RuntimeFailure("cannot write " + path + ": " + std::strerror(close_failed ? errno : err));
  }
  /// Append text; a short write (a full disk) is a RuntimeFailure at once.
  void write(const std::string& text) {
    if (std::fwrite(text.data(), 1, text.size(), f) != text.size())
      throw RuntimeFailure("cannot write " + path + ": " + std::strerror(errno));
  }
  ~OutFile() {
    if (f) std::fclose(f);
  }
  OutFile(const OutFile&) = delete;
  OutFile& operator=(const OutFile&) = delete;
  OutFile(OutFile&& o) noexcept : f(o.f), path(std::move(o.path)) { o.f = nullptr; }
  OutFile& operator=(OutFile&& o) noexcept {
    std::swap(f, o.f);
    std::swap(path, o.path);
    return *this;
  }
};

/// Write a whole file, checked (OutFile's errors).
inline void writeTextFile(const std::string& path, const std::string& text) {
  OutFile f(path);
  f.write(text);
  f.close();
}

}  // namespace tagvio
