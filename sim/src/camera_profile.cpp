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
    // measured on the real image (tools/analysis/vi_sensor_image.py on shared/data/euroc_aprilgrid_image) unless
    // said otherwise; docs/architecture.md, "Camera profiles", has the table
    r.supersample = 2;            // the pixel footprint (a 1 px box) applied at twice the resolution
    r.optics_blur_px = 0.57;      // gives the real edge spread: sigma 0.666 px in total
    s.exposure_s = 0.004;         // exposure time [s]: assumed (not published for EuRoC, not measurable on one frame)
    s.blur_subframes = 4;
    s.read_noise_dn = 0.74;       // sigma^2 = read^2 + gain S on the board's black and white
    s.shot_noise_gain = 0.0186;
    s.vignetting_a2 = -0.75;      // radial falloff under a planar lighting gradient (0.25 at the far corner)
    s.vignetting_a4 = 0.0;
    s.exposure_scale = 1.12;      // the paper at ~280 DN, i.e. clipped at 255 as in the real image
    s.black_level_dn = 42.0;      // the real black is 0.15 x the paper (ink and veiling glare); rendered ink is 0
    return;
  }
  std::string known;
  for (const auto& n : cameraProfileNames()) known += (known.empty() ? "" : ", ") + n;
  throw ConfigError("unknown camera profile '" + name + "' (known: " + known + ")");
}

}  // namespace tagvio::sim
