#include "tagvio/sim/camera_profile.hpp"

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {

std::vector<std::string> cameraProfileNames() { return {"ideal", "vi_sensor"}; }

void applyCameraProfile(const std::string& name, SimConfig& cfg) {
  StressConfig& s = cfg.stress;
  RenderOptions& r = cfg.render;
  if (name == "ideal") {
    const SimConfig d;
    r.supersample = d.render.supersample;
    r.optics_blur_px = d.render.optics_blur_px;
    s.exposure_s = d.stress.exposure_s;
    s.blur_subframes = d.stress.blur_subframes;
    s.read_noise_dn = d.stress.read_noise_dn;
    s.shot_noise_gain = d.stress.shot_noise_gain;
    s.vignetting_a2 = d.stress.vignetting_a2;
    s.vignetting_a4 = d.stress.vignetting_a4;
    s.black_level_dn = d.stress.black_level_dn;
    s.exposure_scale = d.stress.exposure_scale;
    return;
  }
  if (name == "vi_sensor") {
    // values and their sources: docs/architecture.md, "Camera profiles"
    r.supersample = 2;           // pixel footprint at twice the resolution
    r.optics_blur_px = 0.4;      // edge spread of the real image
    s.exposure_s = 0.004;        // exposure time [s]
    s.blur_subframes = 4;
    s.read_noise_dn = 1.0;
    s.shot_noise_gain = 0.05;
    s.vignetting_a2 = -0.3;
    s.vignetting_a4 = 0.0;
    s.black_level_dn = 10.0;
    s.exposure_scale = 1.0;
    return;
  }
  std::string known;
  for (const auto& n : cameraProfileNames()) known += (known.empty() ? "" : ", ") + n;
  throw ConfigError("unknown camera profile '" + name + "' (known: " + known + ")");
}

}  // namespace tagvio::sim
