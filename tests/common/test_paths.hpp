#pragma once
// paths the simulation tests share: the project's scenes, and a fresh scratch folder per test
#include <cstdint>
#include <filesystem>
#include <string>

#include <unistd.h>

#include "tagvio/sim/simulator.hpp"

namespace tagvio::test {

/// scenes/<name>.xml of the source tree
inline std::string scenePath(const std::string& name) {
  return std::string(TAGVIO_SOURCE_DIR) + "/scenes/" + name + ".xml";
}

/// a measurement-level (no rendering) simulation of scenes/<scene>.xml: corners projected from ground truth plus
/// Gaussian noise of noise_px
inline sim::SimConfig measurementSim(const std::string& scene, const std::string& motion, double duration_s,
                                     uint64_t seed, double noise_px) {
  sim::SimConfig c;
  c.scene_path = scenePath(scene);
  c.motion = motion;
  c.duration_s = duration_s;
  c.seed = seed;
  c.render_images = false;
  c.detection_noise_px = noise_px;
  return c;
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
