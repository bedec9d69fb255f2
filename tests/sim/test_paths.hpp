#pragma once
// paths the simulation tests share: the project's scenes, and a fresh scratch folder per test
#include <filesystem>
#include <string>

#include <unistd.h>

namespace tagvio::test {

/// scenes/<name>.xml of the source tree
inline std::string scenePath(const std::string& name) {
  return std::string(TAGVIO_SOURCE_DIR) + "/scenes/" + name + ".xml";
}

/// an empty folder under the temp dir, named after the test and the process
inline std::string scratch(const std::string& name) {
  namespace fs = std::filesystem;
  const fs::path p = fs::temp_directory_path() / ("tagvio_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

}  // namespace tagvio::test
