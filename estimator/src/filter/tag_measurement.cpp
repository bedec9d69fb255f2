// The tag measurement model (tag_measurement.hpp).
#include "tagvio/filter/tag_measurement.hpp"

namespace tagvio::ekf {

BlockJacobian TagMeasurement::jacobian() const {
  BlockJacobian H;
  H.push_back({0, H_imu});
  if (tag_col >= 0) H.push_back({tag_col, H_tag});
  if (extr_col >= 0) H.push_back({extr_col, H_extr});
  if (offset_col >= 0) H.push_back({offset_col, Q});
  if (shared_col >= 0) H.push_back({shared_col, Q.leftCols<3>()});
  return H;
}

TagMeasurement measureTag(const StateMean& x, const CameraModel& cam, const TagDetection& det, const Pose& fixed_pose,
                          double size, const CornerNoiseModel& noise, double rate) {
  TagMeasurement m;
  m.tag_col = x.tagIndex(det.id);
  m.extr_col = x.extrinsicsIndex();
  const Pose& T_tag = m.tag_col >= 0 ? x.tag(det.id) : fixed_pose;
  m.valid = predictCorners(cam, x.imu.T_ref_imu, x.T_imu_cam(), T_tag, size, &m.z, &m.H_imu, &m.H_tag, &m.H_extr);
  if (!m.valid) return m;
  if (noise.gaussMarkov()) {
    m.Q = cornerModeBasis(m.z, m.H_tag);
    m.offset_col = x.tagOffsetIndex(det.id);
    m.shared_col = x.sharedOffsetIndex();
    if (m.offset_col >= 0) m.z += m.Q * x.tagOffsets(det.id);
    if (m.shared_col >= 0) m.z += m.Q.leftCols<3>() * x.sharedOffsets();
  }
  for (int i = 0; i < 4; ++i) m.r.segment<2>(2 * i) = det.corners_px[i] - m.z.segment<2>(2 * i);
  m.R = noise.whiteCovariance(m.Q, rate);
  return m;
}

}  // namespace tagvio::ekf
