// preset motions ("handheld", "fast", "orbit"): the camera is aimed at the anchor's target by a look-at frame
// composed with small wobble rotations; everything is written on time jets, so all derivatives are exact.
#include "tagvio/sim/trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "tagvio/core/errors.hpp"
#include "trajectory_jet.hpp"

namespace tagvio::sim {
namespace {

using detail::Jet;
using detail::JetMat3;
using detail::JetVec3;

/// amp * sin(omega t + phase); amp in the unit of the sum, omega [rad/s], phase [rad]
struct Sine {
  double amp, omega, phase;
};

Jet sumOfSines(const Jet& t, const std::vector<Sine>& terms) {
  Jet out(0.0);
  for (const Sine& s : terms) out = out + s.amp * detail::sin(s.omega * t + s.phase);
  return out;
}

/// the anchor's frame: n from target to the nominal camera, u "up" in the tag plane, e = u x n
struct AnchorFrame {
  Vec3 n, u, e;
};

AnchorFrame anchorFrame(const MotionAnchor& a) {
  if (!(a.normal.norm() > 1e-9) || !a.normal.allFinite()) throw ConfigError("MotionAnchor.normal must be non-zero");
  if (!(a.distance > 0) || !std::isfinite(a.distance)) throw ConfigError("MotionAnchor.distance must be > 0 [m]");
  if (!(a.spread >= 0) || !std::isfinite(a.spread)) throw ConfigError("MotionAnchor.spread must be >= 0 [m]");
  AnchorFrame f;
  f.n = a.normal.normalized();
  // world up for walls, world +y for tables (an up vector must not be parallel to the view direction)
  const Vec3 ref = std::abs(f.n.z()) < 0.9 ? Vec3::UnitZ() : Vec3::UnitY();
  f.u = (ref - ref.dot(f.n) * f.n).normalized();
  f.e = f.u.cross(f.n);
  return f;
}

/// camera frame (OpenCV: z forward, x right, y down) at `eye` looking at `target`, image up along `up`
JetMat3 lookAt(const JetVec3& eye, const Vec3& target, const Vec3& up) {
  const JetVec3 z = detail::normalized(JetVec3(target) - eye);
  const JetVec3 x = detail::normalized(detail::cross(z, JetVec3(up)));
  const JetVec3 y = detail::cross(z, x);
  return JetMat3::fromColumns(x, y, z);
}

/// common part: camera jets -> IMU sample through T_imu_cam, range check
class CameraDrivenTrajectory : public Trajectory {
 public:
  CameraDrivenTrajectory(std::string name, const MotionAnchor& anchor, double duration)
      : name_(std::move(name)), anchor_(anchor), frame_(anchorFrame(anchor)), duration_(duration) {
    if (!(duration > 0) || !std::isfinite(duration)) throw ConfigError("trajectory duration must be > 0 [s]");
    const Mat3 R_imu_cam = anchor.T_imu_cam.R();
    R_cam_imu_ = R_imu_cam.transpose();
    p_cam_imu_ = -(R_cam_imu_ * anchor.T_imu_cam.p);
  }

  TrajectorySample sample(double t) const override {
    if (!(t >= -1e-9 && t <= duration_ + 1e-9))
      throw ConfigError("trajectory '" + name_ + "' sampled at t = " + std::to_string(t) + " s outside [0, " +
                        std::to_string(duration_) + "]");
    return evaluate(t);
  }
  double duration() const override { return duration_; }
  std::string name() const override { return name_; }

 protected:
  /// sample without the range check
  TrajectorySample evaluate(double t) const {
    const Jet tj = Jet::variable(t);
    JetVec3 p_world_cam;
    JetMat3 R_world_cam;
    camera(tj, p_world_cam, R_world_cam);
    // T_world_imu = T_world_cam * T_cam_imu
    const JetMat3 R_world_imu = R_world_cam * JetMat3::constant(R_cam_imu_);
    const JetVec3 p_world_imu = p_world_cam + R_world_cam * JetVec3(p_cam_imu_);
    return detail::sampleFromJets(t, p_world_imu, R_world_imu);
  }
  /// camera pose as jets of time
  virtual void camera(const Jet& t, JetVec3& p_world_cam, JetMat3& R_world_cam) const = 0;

  std::string name_;
  MotionAnchor anchor_;
  AnchorFrame frame_;
  double duration_;
  Mat3 R_cam_imu_;
  Vec3 p_cam_imu_;
};

/// lateral sweeps (in units of spread), relative distance variation, wobble angles [rad]
struct SweepShape {
  std::vector<Sine> lateral_e, lateral_u, distance_rel, roll, tilt_x, tilt_y;
};

/// handheld-like motion: camera in front of the tags at ~distance, aimed at the target with wobble.
/// Three knobs are fitted at construction so the envelope holds whatever the anchor: one factor on every frequency
/// so that the peak IMU acceleration over the first 60 s is `peak_accel` [m/s^2]; one on the roll wobble (rotation
/// about the optical axis, which leaves the view of the target alone, kept within 0.5..4 x nominal) aiming the peak
/// angular rate at `peak_rate` [rad/s]; and one on the lateral sweeps (0.5..1 x nominal) that only shrinks them when
/// the look-at motion alone would exceed `rate_cap` [rad/s] (close-up layouts). A shorter run is a prefix of a
/// longer one.
class SweepTrajectory : public CameraDrivenTrajectory {
 public:
  SweepTrajectory(std::string name, const MotionAnchor& anchor, double duration, SweepShape shape,
                  double peak_accel, double peak_rate, double rate_cap)
      : CameraDrivenTrajectory(std::move(name), anchor, duration), shape_(std::move(shape)) {
    const SweepShape nominal = shape_;
    double k = 1.0, r = 1.0, m = 1.0;
    for (int iter = 0; iter < 8; ++iter) {
      // peaks at 25 Hz over 60 s
      double a_peak = 0.0, w_peak = 0.0;
      for (int i = 0; i <= 1500; ++i) {
        const TrajectorySample smp = evaluate(0.04 * i);
        a_peak = std::max(a_peak, smp.a_world.norm());
        w_peak = std::max(w_peak, smp.omega_imu.norm());
      }
      // accel scales ~k^2 and rate ~k under time scaling; the roll share of the rate grows sub-linearly with r;
      // at fixed accel the look-at rate scales ~sqrt(m)
      const double ks = std::sqrt(peak_accel / a_peak);
      const double w_pred = w_peak * ks;
      k *= ks;
      r = std::clamp(r * std::pow(peak_rate / w_pred, 2.0), 0.5, 4.0);
      m = std::clamp(m * std::pow(rate_cap / w_pred, 2.0), 0.5, 1.0);
      shape_ = nominal;
      for (auto* terms : {&shape_.lateral_e, &shape_.lateral_u, &shape_.distance_rel, &shape_.roll, &shape_.tilt_x,
                          &shape_.tilt_y})
        for (Sine& sn : *terms) sn.omega *= k;
      for (Sine& sn : shape_.roll) sn.amp *= r;
      for (auto* terms : {&shape_.lateral_e, &shape_.lateral_u})
        for (Sine& sn : *terms) sn.amp *= m;
    }
  }

 protected:
  void camera(const Jet& t, JetVec3& p, JetMat3& R) const override {
    const double d = anchor_.distance, s = anchor_.spread;
    // direction from the target: the normal tilted by the lateral sweeps; range varies on its own
    const Jet le = (s / d) * sumOfSines(t, shape_.lateral_e);
    const Jet lu = (s / d) * sumOfSines(t, shape_.lateral_u);
    const JetVec3 dir = detail::normalized(JetVec3(frame_.n) + le * frame_.e + lu * frame_.u);
    const Jet range = d * (1.0 + sumOfSines(t, shape_.distance_rel));
    p = JetVec3(anchor_.target) + range * dir;
    // look-at, then roll about the optical axis and small tilts of it
    R = lookAt(p, anchor_.target, frame_.u) * detail::rotZ(sumOfSines(t, shape_.roll)) *
        detail::rotX(sumOfSines(t, shape_.tilt_x)) * detail::rotY(sumOfSines(t, shape_.tilt_y));
  }

 private:
  SweepShape shape_;
};

/// the camera circles the target around the anchor normal at ~45 deg elevation, looking at it
class OrbitTrajectory : public CameraDrivenTrajectory {
 public:
  OrbitTrajectory(const MotionAnchor& anchor, double duration)
      : CameraDrivenTrajectory("orbit", anchor, duration) {}

 protected:
  void camera(const Jet& t, JetVec3& p, JetMat3& R) const override {
    const Jet az = 0.35 * t + 0.3;                                       // one turn in ~18 s
    const Jet el = 0.75 + 0.10 * detail::sin(0.45 * t + 0.5);          // 43 +- 6 deg
    const Jet r = anchor_.distance * (1.0 + 0.05 * detail::sin(0.3 * t + 1.0));
    const Jet ce = detail::cos(el);
    const JetVec3 dir = (ce * detail::cos(az)) * frame_.e + (ce * detail::sin(az)) * frame_.u +
                        detail::sin(el) * frame_.n;
    p = JetVec3(anchor_.target) + r * dir;
    R = lookAt(p, anchor_.target, frame_.n) * detail::rotZ(0.05 * detail::sin(0.7 * t));
  }
};

SweepShape handheldShape() {
  SweepShape s;
  s.lateral_e = {{1.3, 0.95, 0.3}, {0.35, 2.3, 1.7}};
  s.lateral_u = {{0.9, 0.70, 2.1}, {0.30, 1.9, 0.4}};
  s.distance_rel = {{0.15, 0.55, 0.9}, {0.05, 1.7, 2.6}};
  s.roll = {{0.15, 0.6, 0.2}, {0.05, 1.9, 1.3}};
  s.tilt_x = {{0.06, 1.3, 0.5}, {0.025, 2.9, 2.2}};
  s.tilt_y = {{0.06, 1.1, 1.9}, {0.025, 2.6, 0.8}};
  return s;
}

SweepShape fastShape() {
  SweepShape s;
  s.lateral_e = {{1.3, 2.4, 0.3}, {0.35, 5.3, 1.7}};
  s.lateral_u = {{0.9, 1.9, 2.1}, {0.30, 4.6, 0.4}};
  s.distance_rel = {{0.15, 1.5, 0.9}, {0.05, 4.1, 2.6}};
  s.roll = {{0.20, 1.8, 0.2}, {0.06, 4.5, 1.3}};
  s.tilt_x = {{0.06, 3.1, 0.5}, {0.025, 6.7, 2.2}};
  s.tilt_y = {{0.06, 2.7, 1.9}, {0.025, 6.1, 0.8}};
  return s;
}

}  // namespace

OffsetTrajectory::OffsetTrajectory(std::unique_ptr<Trajectory> inner, double offset_s)
    : inner_(std::move(inner)), offset_(offset_s) {
  if (!inner_ || !(offset_ >= 0.0) || offset_ >= inner_->duration())
    throw ConfigError("motion offset " + std::to_string(offset_s) + " s must be in [0, duration of the motion)");
}
TrajectorySample OffsetTrajectory::sample(double t) const {
  if (t < 0.0 || t > duration() + 1e-9) throw ConfigError("trajectory sampled outside [0, duration]");
  return inner_->sample(std::min(t + offset_, inner_->duration()));
}
double OffsetTrajectory::duration() const { return inner_->duration() - offset_; }
std::string OffsetTrajectory::name() const { return inner_->name() + "+" + std::to_string(offset_) + "s"; }

std::vector<std::string> presetTrajectoryNames() { return {"handheld", "fast", "orbit"}; }

std::unique_ptr<Trajectory> makePresetTrajectory(const std::string& name, const MotionAnchor& anchor,
                                                 double duration_s) {
  // envelopes: handheld 1.4 m/s^2, ~0.75 rad/s (cap 0.9); fast (RCARS dataset 1) 10 m/s^2, ~2.5 rad/s (cap 2.8)
  if (name == "handheld")
    return std::make_unique<SweepTrajectory>(name, anchor, duration_s, handheldShape(), 1.4, 0.75, 0.9);
  if (name == "fast")
    return std::make_unique<SweepTrajectory>(name, anchor, duration_s, fastShape(), 10.0, 2.5, 2.8);
  if (name == "orbit") return std::make_unique<OrbitTrajectory>(anchor, duration_s);
  throw ConfigError("unknown trajectory preset '" + name + "' (known: handheld, fast, orbit)");
}

}  // namespace tagvio::sim
