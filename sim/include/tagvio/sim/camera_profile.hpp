#pragma once
/// @file camera_profile.hpp
/// Named camera profiles: what a real camera's image has beyond its geometry (pixel footprint, optics blur,
/// exposure-time motion blur, shot and read noise, vignetting, dark level, 8-bit response). A profile sets the
/// render and stress fields of a SimConfig; options given after it (on a command line) override single values.
///  - `ideal`: one sharp, noise-free render per frame (the renderer's defaults, no stress).
///  - `vi_sensor`: the Skybotix VI-Sensor of EuRoC (MT9V034 global shutter, 752x480, 8 bit); every value and where
///    it comes from is in docs/architecture.md, "Camera profiles".
#include <string>
#include <vector>

#include "tagvio/sim/simulator.hpp"

namespace tagvio::sim {

/// Names applyCameraProfile accepts.
std::vector<std::string> cameraProfileNames();
/// Set the render and image-stress fields of `cfg` that the profile defines (camera geometry, motion, occlusion and
/// drops are left alone). Throws ConfigError on an unknown name, listing the known ones.
void applyCameraProfile(const std::string& name, SimConfig& cfg);

}  // namespace tagvio::sim
