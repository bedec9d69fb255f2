#include "tagvio/core/sensor.hpp"

#include <cmath>

namespace tagvio {

int64_t eventTimeNs(const SensorEvent& e, const Calibration& calib) {
  if (const auto* imu = std::get_if<ImuSample>(&e)) return imu->t_ns;
  const auto& f = std::get<CameraFrame>(e);
  return f.t_ns + static_cast<int64_t>(std::llround(calib.timeshift_cam_imu * 1e9));
}

}  // namespace tagvio
