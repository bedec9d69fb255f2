#include "tagvio/core/sensor.hpp"

#include <cmath>
#include <string>

#include "tagvio/core/errors.hpp"

namespace tagvio {

int64_t eventTimeNs(const SensorEvent& e, const Calibration& calib) {
  if (const auto* imu = std::get_if<ImuSample>(&e)) return imu->t_ns;
  const auto& f = std::get<CameraFrame>(e);
  const double shift = f.camera > 0 && f.camera < calib.numCameras()
                           ? calib.extra_cameras[static_cast<size_t>(f.camera - 1)].timeshift_cam_imu
                           : calib.timeshift_cam_imu;
  return f.t_ns + static_cast<int64_t>(std::llround(shift * 1e9));
}

CameraCalibration Calibration::cameraCalibration(int k) const {
  if (k < 0 || k >= numCameras())
    throw ConfigError("camera " + std::to_string(k) + " is not in the calibration (it has " +
                      std::to_string(numCameras()) + (numCameras() == 1 ? " camera)" : " cameras)"));
  if (k > 0) return extra_cameras[static_cast<size_t>(k - 1)];
  return CameraCalibration{camera, T_imu_cam, timeshift_cam_imu};
}

}  // namespace tagvio
