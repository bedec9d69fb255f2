#include "tagvio/sim/sim_spec.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/camera_profile.hpp"

namespace tagvio::sim {

SimConfig parseSimSpec(const std::string& spec) {
  SimConfig c;
  std::string body = spec.substr(spec.find(':') + 1);
  std::stringstream ss(body);
  std::string kv;
  bool stereo = false;  // after the loop: cam1 is distorted when cam0 is
  while (std::getline(ss, kv, ',')) {
    if (kv.empty()) continue;
    const auto eq = kv.find('=');
    if (eq == std::string::npos) throw ConfigError("simulation spec: expected key=value, got '" + kv + "'");
    const std::string k = kv.substr(0, eq), v = kv.substr(eq + 1);
    try {
      if (k == "scene") c.scene_path = v;
      else if (k == "motion") c.motion = v;
      else if (k == "tum") c.tum_path = v;
      else if (k == "duration") c.duration_s = std::stod(v);
      else if (k == "offset") c.motion_offset_s = std::stod(v);
      else if (k == "seed") {
        // stoull takes "-1" as 2^64 - 1
        if (v.empty() || v.find_first_not_of("0123456789") != std::string::npos)
          throw ConfigError("simulation spec: seed must be a non-negative integer, got '" + v + "'");
        c.seed = std::stoull(v);
      }
      else if (k == "measurement") c.render_images = !(v == "1" || v == "true");
      else if (k == "noise_px") c.detection_noise_px = std::stod(v);
      else if (k == "exposure") c.stress.exposure_s = std::stod(v);
      else if (k == "subframes") c.stress.blur_subframes = std::stoi(v);
      else if (k == "occluded") c.stress.occluded_fraction = std::stod(v);
      else if (k == "dropped") c.stress.dropped_fraction = std::stod(v);
      else if (k == "read_noise") c.stress.read_noise_dn = std::stod(v);
      else if (k == "shot_gain") c.stress.shot_noise_gain = std::stod(v);
      else if (k == "supersample") c.render.supersample = std::stoi(v);
      else if (k == "msaa") c.render.msaa_samples = std::stoi(v);
      else if (k == "optics_blur") c.render.optics_blur_px = std::stod(v);
      else if (k == "fovy") c.camera = SimConfig::pinholeFromFovy(c.camera.width, c.camera.height, std::stod(v));
      else if (k == "distortion") c.camera = SimConfig::eurocCam0Camera(v == "radtan");
      else if (k == "stereo") stereo = v == "1" || v == "true";
      else if (k == "exposure_scale") c.stress.exposure_scale = std::stod(v);
      else if (k == "black_level") c.stress.black_level_dn = std::stod(v);
      else if (k == "vignetting_a2") c.stress.vignetting_a2 = std::stod(v);
      else if (k == "vignetting_a4") c.stress.vignetting_a4 = std::stod(v);
      else if (k == "calib_error") c.calib_error_scale = std::stod(v);
      else if (k == "profile") {
        applyCameraProfile(v, c);
        c.camera_profile = v;
      }
      else if (k == "focal_error") c.calib_error.focal = std::stod(v);
      else if (k == "time_offset") c.calib_error.time_offset_s = std::stod(v);
      else if (k == "extrinsic_error_deg") c.calib_error.extrinsic_rotation = Vec3(0, std::stod(v) * M_PI / 180, 0);
      else if (k == "spike_at") c.faults.imu_spike_at_s = std::stod(v);
      else if (k == "dropout_at") c.faults.imu_dropout_at_s = std::stod(v);
      else if (k == "moved_tag") c.faults.moved_tag_id = std::stoi(v);
      else if (k == "moved_at") c.faults.moved_tag_at_s = std::stod(v);
      else if (k == "duplicate_of") c.faults.duplicate_of = std::stoi(v);
      else if (k == "duplicate_as") c.faults.duplicate_as = std::stoi(v);
      else if (k == "bad_stamp_at") c.faults.bad_stamp_at_s = std::stod(v);
      else throw ConfigError("simulation spec: unknown key '" + k + "'");
    } catch (const std::logic_error&) {
      throw ConfigError("simulation spec: bad value '" + v + "' for '" + k + "'");
    }
  }
  if (c.stress.exposure_s > 0 && c.stress.blur_subframes == 1) c.stress.blur_subframes = 8;
  if (stereo) c.addEurocCam1();
  c.validate();
  return c;
}

}  // namespace tagvio::sim
