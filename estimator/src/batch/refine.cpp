#include "tagvio/batch/refine.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include <ceres/ceres.h>

#include "tagvio/batch/factors.hpp"
#include "tagvio/batch/preintegration.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/corner_prediction.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio::batch {

std::vector<size_t> selectKeyframes(const std::vector<EstState>& initial, const std::vector<int64_t>& frame_times_ns,
                                    const KeyframeOptions& o) {
  std::vector<size_t> kf;
  const auto max_dt = static_cast<int64_t>(o.max_interval_s * 1e9);
  size_t f = 0;
  for (size_t i = 0; i < initial.size(); ++i) {
    const int64_t t = initial[i].t_ns;
    while (f < frame_times_ns.size() && frame_times_ns[f] < t) ++f;
    if (f == frame_times_ns.size() || frame_times_ns[f] != t) continue;  // no detections at this estimate
    if (!kf.empty()) {
      const EstState& last = initial[kf.back()];
      const double dp = (initial[i].T_ref_imu.p - last.T_ref_imu.p).norm();
      if (dp < o.min_translation_m && t - last.t_ns < max_dt) continue;
    }
    kf.push_back(i);
  }
  return kf;
}

RefineOptions refineOptionsFor(const FilterConfig& filter) {
  RefineOptions o;
  const ekf::CornerNoiseOptions& cn = filter.corner_noise;
  if (cn.gaussMarkov()) {
    o.sigma_px = cn.scale * cn.pnp_residual_px;
    for (size_t j = 0; j < o.tag_offset_sigma_px.size(); ++j) o.tag_offset_sigma_px[j] = cn.scale * cn.tag_sigma_px[j];
  } else {
    o.sigma_px = filter.update.sigma_px;
  }
  o.sigma_px_per_radps = filter.update.sigma_px_per_radps;
  o.corner_bias_px = filter.update.corner_bias_px;
  o.imu_noise_scale = filter.imu.noise_scale;
  o.tag_sizes = filter.tags.sizes;
  o.default_tag_size = filter.tags.default_size;
  return o;
}

RefineInput readRecording(SensorSource& source, const DetectorConfig& detector,
                          const std::function<void(long)>& progress) {
  RefineInput in;
  in.calib = source.calibration();
  std::unique_ptr<TagDetector> det;
  long n = 0;
  while (auto e = source.next()) {
    if (progress && (++n % 256) == 0) progress(n);
    if (const auto* imu = std::get_if<ImuSample>(&*e)) {
      in.imu.push_back(*imu);
      continue;
    }
    const CameraFrame& f = std::get<CameraFrame>(*e);
    RefineFrame r;
    r.t_ns = eventTimeNs(*e, in.calib);
    if (f.detections) {
      r.detections = *f.detections;
    } else if (!f.image.empty()) {
      if (!det) det = std::make_unique<TagDetector>(detector);
      const CameraModel cam = in.calib.cameraCalibration(f.camera).camera;
      r.detections = det->detect(f.image, &cam);
    }
    for (TagDetection& d : r.detections) d.camera = f.camera;
    in.frames.push_back(std::move(r));
  }
  if (progress) progress(n);
  return in;
}

namespace {

using Clock = std::chrono::steady_clock;
double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// a state of the solve: a keyframe (solve 1) or a frame (solve 2)
struct Node {
  int64_t t_ns = 0;
  std::array<double, 7> pose{};
  std::array<double, 9> sb{};  // v, b_g, b_a
  const std::vector<TagDetection>* views = nullptr;
  double rate = 0;  // |gyro - b_g| at the frame, initial bias [rad/s]: the blur term of its corner sigma
};

struct CameraBlocks {
  CameraModel model;
  std::array<double, 7> extr{};
  std::vector<double> intr;
  // the model with the block's intrinsics
  CameraModel camera() const {
    CameraModel m = model;
    m.setIntrinsics(Eigen::Map<const Eigen::VectorXd>(intr.data(), static_cast<long>(intr.size())));
    return m;
  }
};

Node nodeFrom(const EstState& e, const std::vector<TagDetection>* views) {
  Node n;
  n.t_ns = e.t_ns;
  n.views = views;
  poseToBlock(e.T_ref_imu, n.pose.data());
  for (int i = 0; i < 3; ++i) {
    n.sb[static_cast<size_t>(i)] = e.v_ref(i);
    n.sb[static_cast<size_t>(3 + i)] = e.bg(i);
    n.sb[static_cast<size_t>(6 + i)] = e.ba(i);
  }
  return n;
}

// the gyro at t, linearly interpolated [rad/s]
Vec3 gyroAt(const std::vector<ImuSample>& imu, int64_t t) {
  auto it = std::lower_bound(imu.begin(), imu.end(), t, [](const ImuSample& a, int64_t v) { return a.t_ns < v; });
  if (it == imu.end()) return imu.back().gyro;
  if (it == imu.begin() || it->t_ns == t) return it->gyro;
  const ImuSample& a = *(it - 1);
  const double w = static_cast<double>(t - a.t_ns) / static_cast<double>(it->t_ns - a.t_ns);
  return a.gyro + w * (it->gyro - a.gyro);
}

Vec3 seg(const std::array<double, 9>& sb, int k) { return Vec3(sb[size_t(3 * k)], sb[size_t(3 * k + 1)], sb[size_t(3 * k + 2)]); }

class ProgressCallback final : public ceres::IterationCallback {
 public:
  ProgressCallback(std::function<void(const std::string&)> f, std::string stage) : f_(std::move(f)), stage_(std::move(stage)) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    if (f_) {
      std::ostringstream os;
      os << stage_ << ": iteration " << s.iteration << ", cost " << s.cost << (s.step_is_successful ? "" : " (step rejected)");
      f_(os.str());
    }
    return ceres::SOLVER_CONTINUE;
  }

 private:
  std::function<void(const std::string&)> f_;
  std::string stage_;
};

// everything a solve works on
struct Blocks {
  std::vector<Node> nodes;
  std::map<int, std::array<double, 7>> tags;
  std::map<int, std::array<double, kTagOffsetModes>> offsets;  // each tag's corner offsets [px]
  std::map<int, double> sizes;
  std::vector<CameraBlocks> cams;
  std::array<double, 3> g_dir{};
  double gravity = 9.81;
  int reference_tag = -1;
  // corner sigma of a view: scale * sqrt(sigma0^2 + (per_radps |w|)^2) [px]
  double sigma0 = 1.0, per_radps = 0.0, scale = 1.0;
  std::array<double, kTagOffsetModes> offset_sigma{};  // at scale 1; zero: no offsets
  double viewSigma(const Node& n) const { return scale * std::hypot(sigma0, per_radps * n.rate); }
  bool hasOffsets() const { return offset_sigma[0] > 0.0; }
};

struct BuiltProblem {
  // the manifolds outlive the problem that uses them (members are destroyed in reverse order)
  std::unique_ptr<PoseManifold> pose_manifold = std::make_unique<PoseManifold>();
  std::unique_ptr<ceres::SphereManifold<3>> sphere = std::make_unique<ceres::SphereManifold<3>>();
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> imu_blocks;
  // every tag view: its factor (owned by the problem), its blocks and its corner sigma
  struct View {
    const Node* node;
    const TagDetection* det;
    const ceres::CostFunction* factor;
    std::array<const double*, 5> blocks;
    double sigma;
  };
  std::vector<View> views;
};

// the problem over `b`: tags and calibration free or constant as asked
BuiltProblem buildProblem(Blocks& b, const std::vector<ImuSample>& imu, const ImuNoise& noise, double huber, bool tags_free, bool gravity_free, bool intr_free, bool extr_free) {
  BuiltProblem bp;
  ceres::Problem::Options po;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  bp.problem = std::make_unique<ceres::Problem>(po);
  ceres::Problem& p = *bp.problem;
  PoseManifold* pose_manifold = bp.pose_manifold.get();
  for (Node& n : b.nodes) {
    p.AddParameterBlock(n.pose.data(), 7, pose_manifold);
    p.AddParameterBlock(n.sb.data(), 9);
  }
  for (auto& [id, t] : b.tags) {
    p.AddParameterBlock(t.data(), 7, pose_manifold);
    if (!tags_free || id == b.reference_tag) p.SetParameterBlockConstant(t.data());
    double* c = b.offsets[id].data();
    p.AddParameterBlock(c, kTagOffsetModes);
    if (tags_free && b.hasOffsets()) {
      std::array<double, kTagOffsetModes> sigma{};
      for (size_t j = 0; j < sigma.size(); ++j) sigma[j] = b.scale * b.offset_sigma[j];
      p.AddResidualBlock(new TagOffsetPrior(sigma), nullptr, c);
    } else {
      p.SetParameterBlockConstant(c);
    }
  }
  for (CameraBlocks& c : b.cams) {
    p.AddParameterBlock(c.extr.data(), 7, pose_manifold);
    p.AddParameterBlock(c.intr.data(), static_cast<int>(c.intr.size()));
    if (!extr_free) p.SetParameterBlockConstant(c.extr.data());
    if (!intr_free) p.SetParameterBlockConstant(c.intr.data());
  }
  p.AddParameterBlock(b.g_dir.data(), 3, bp.sphere.get());
  if (!gravity_free) p.SetParameterBlockConstant(b.g_dir.data());
  for (Node& n : b.nodes) {
    if (!n.views) continue;
    for (const TagDetection& d : *n.views) {
      auto t = b.tags.find(d.id);
      if (t == b.tags.end()) continue;
      CameraBlocks& c = b.cams[static_cast<size_t>(d.camera)];
      const double sigma = b.viewSigma(n);
      auto* f = new TagCornersFactor(c.model, d.corners_px, b.sizes.at(d.id), sigma);
      double* offsets = b.offsets.at(d.id).data();
      p.AddResidualBlock(f, new ceres::HuberLoss(huber), n.pose.data(), t->second.data(), c.extr.data(), c.intr.data(),
                         offsets);
      bp.views.push_back({&n, &d, f, {n.pose.data(), t->second.data(), c.extr.data(), c.intr.data(), offsets}, sigma});
    }
  }
  for (size_t k = 0; k + 1 < b.nodes.size(); ++k) {
    Node& a = b.nodes[k];
    Node& c = b.nodes[k + 1];
    ImuPreintegration pre(seg(a.sb, 1), seg(a.sb, 2), noise);
    if (!pre.integrateSamples(imu, a.t_ns, c.t_ns))
      throw InputError("refine: no IMU samples between " + std::to_string(a.t_ns) + " and " + std::to_string(c.t_ns) +
                       " ns");
    bp.imu_blocks.push_back(p.AddResidualBlock(ImuFactor::create(pre, b.gravity), nullptr, a.pose.data(), a.sb.data(),
                                               c.pose.data(), c.sb.data(), b.g_dir.data()));
  }
  return bp;
}

ceres::Solver::Summary solve(BuiltProblem& bp, const RefineOptions& o, const std::string& stage) {
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = o.max_iterations;
  so.num_threads = o.threads;
  so.logging_type = ceres::SILENT;
  ProgressCallback cb(o.progress, stage);
  so.callbacks.push_back(&cb);
  ceres::Solver::Summary s;
  ceres::Solve(so, bp.problem.get(), &s);
  if (!s.IsSolutionUsable()) throw RuntimeFailure("refine: " + stage + " failed: " + s.message);
  return s;
}

// the corner residuals of the views at the current values (their factors' residuals times their sigma); `coords`:
// each coordinate's |r| over its view's relative sigma sqrt(sigma0^2 + (per_radps |w|)^2) / sigma0
ResidualStats residualStats(const BuiltProblem& bp, const Blocks& b, double huber, std::vector<double>* coords = nullptr) {
  ResidualStats st;
  std::vector<double> corner;
  double sum2 = 0;
  for (const BuiltProblem::View& v : bp.views) {
    double r[8];
    if (!v.factor->Evaluate(v.blocks.data(), r, nullptr)) continue;
    ++st.views;
    const double rel = v.sigma / (b.scale * b.sigma0);
    double view2 = 0;
    for (int i = 0; i < 4; ++i) {
      const Vec2 e = v.sigma * Vec2(r[2 * i], r[2 * i + 1]);
      corner.push_back(e.norm());
      view2 += e.squaredNorm();
      if (coords) {
        coords->push_back(std::abs(e.x()) / rel);
        coords->push_back(std::abs(e.y()) / rel);
      }
    }
    sum2 += view2;
    if (view2 > huber * huber * v.sigma * v.sigma) ++st.downweighted;
  }
  if (corner.empty()) return st;
  st.rms_px = std::sqrt(sum2 / (2.0 * static_cast<double>(corner.size())));
  std::sort(corner.begin(), corner.end());
  auto q = [&](double f) { return corner[std::min(corner.size() - 1, static_cast<size_t>(f * static_cast<double>(corner.size())))]; };
  st.median_px = q(0.5);
  st.p90_px = q(0.9);
  st.max_px = corner.back();
  return st;
}

// Tags most of whose views the solution cannot explain (whitened norm beyond the Huber threshold): a wrong start,
// such as the other solution of a tag's planar ambiguity or a tag the filter took out of its map. Each is re-seeded
// at the candidate that explains most of its views, from the two single-tag PnP solutions of up to 20 of its views
// placed with their keyframe's pose; its offsets restart at zero. Returns the ids re-seeded.
// views of a tag its current blocks explain (whitened norm within the Huber threshold), and the robust cost
int explainedViews(const std::vector<const BuiltProblem::View*>& vs, double huber, double& cost) {
  int n = 0;
  cost = 0;
  for (const auto* v : vs) {
    double r[8];
    double r2 = huber * huber * 4.0;
    if (v->factor->Evaluate(v->blocks.data(), r, nullptr)) r2 = Eigen::Map<const Vec8>(r).squaredNorm();
    if (r2 <= huber * huber) ++n;
    cost += std::min(r2, huber * huber);
  }
  return n;
}

std::map<int, std::vector<const BuiltProblem::View*>> viewsByTag(const BuiltProblem& bp) {
  std::map<int, std::vector<const BuiltProblem::View*>> by_tag;
  for (const BuiltProblem::View& v : bp.views) by_tag[v.det->id].push_back(&v);
  return by_tag;
}

// The threshold a view counts as explained within: the Huber threshold, widened by the robust spread of all views'
// whitened residuals when that exceeds 1 (a configured sigma below the data's would otherwise condemn every tag).
double explainedThreshold(const BuiltProblem& bp, double huber) {
  std::vector<double> a;
  for (const BuiltProblem::View& v : bp.views) {
    double r[8];
    if (!v.factor->Evaluate(v.blocks.data(), r, nullptr)) continue;
    for (double x : r) a.push_back(std::abs(x));
  }
  if (a.empty()) return huber;
  std::nth_element(a.begin(), a.begin() + static_cast<long>(a.size() / 2), a.end());
  return huber * std::max(1.0, 1.4826 * a[a.size() / 2]);
}

std::vector<int> reseedTags(const BuiltProblem& bp, Blocks& b, double huber_threshold) {
  const auto by_tag = viewsByTag(bp);
  const double huber = explainedThreshold(bp, huber_threshold);
  auto explained = [huber](const std::vector<const BuiltProblem::View*>& vs, double& cost) {
    return explainedViews(vs, huber, cost);
  };
  std::vector<int> out;
  for (const auto& [id, vs] : by_tag) {
    if (id == b.reference_tag || vs.size() < 3) continue;
    double best_cost = 0;
    int best_n = explained(vs, best_cost);
    if (2 * static_cast<size_t>(best_n) >= vs.size()) continue;
    std::array<double, 7>& blk = b.tags.at(id);
    std::array<double, kTagOffsetModes>& offsets = b.offsets.at(id);
    const std::array<double, 7> start = blk;
    const std::array<double, kTagOffsetModes> start_offsets = offsets;
    std::array<double, 7> best = blk;
    offsets.fill(0.0);
    const size_t step = std::max<size_t>(1, vs.size() / 20);
    for (size_t k = 0; k < vs.size(); k += step) {
      const BuiltProblem::View& v = *vs[k];
      const CameraBlocks& c = b.cams[static_cast<size_t>(v.det->camera)];
      for (const PnpSolution& sol : solveTagPnp(v.det->corners_px, b.sizes.at(id), c.camera(), 1.0)) {
        poseToBlock(poseFromBlock(v.node->pose.data()) * poseFromBlock(c.extr.data()) * sol.T_cam_tag, blk.data());
        double cost = 0;
        const int n = explained(vs, cost);
        if (n > best_n || (n == best_n && cost < best_cost)) {
          best_n = n;
          best_cost = cost;
          best = blk;
        }
      }
    }
    if (best == start) {
      blk = start;
      offsets = start_offsets;
    } else {
      blk = best;
      out.push_back(id);
    }
  }
  return out;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

double evaluateCost(ceres::Problem& p) {
  double cost = 0;
  p.Evaluate(ceres::Problem::EvaluateOptions(), &cost, nullptr, nullptr, nullptr);
  return cost;
}

}  // namespace

RefineResult refine(const RefineInput& in, const RefineOptions& o) {
  ImuNoise imu_noise = in.calib.imu;
  imu_noise.gyro_noise *= o.imu_noise_scale;
  imu_noise.accel_noise *= o.imu_noise_scale;
  imu_noise.gyro_walk *= o.imu_noise_scale;
  imu_noise.accel_walk *= o.imu_noise_scale;
  if (in.initial.empty()) throw InputError("refine: the initial estimate has no states");
  if (in.imu.empty()) throw InputError("refine: the recording has no IMU samples");
  const int ref_id = in.initial_map.reference_tag;
  if (!in.initial_map.find(ref_id))
    throw InputError("refine: the initial map has no reference tag (reference_tag " + std::to_string(ref_id) +
                     "): it must be a `tagvio run` map, whose reference tag defines ref");
  Blocks b;
  b.reference_tag = ref_id;
  b.gravity = in.calib.gravity;
  for (const TagMapEntry& e : in.initial_map.tags) {
    poseToBlock(e.T_ref_tag, b.tags[e.id].data());
    b.sizes[e.id] = e.size;
  }
  for (int k = 0; k < in.calib.numCameras(); ++k) {
    const CameraCalibration cc = in.calib.cameraCalibration(k);
    CameraBlocks c;
    c.model = cc.camera;
    poseToBlock(cc.T_imu_cam, c.extr.data());
    const Eigen::VectorXd v = cc.camera.intrinsics();
    c.intr.assign(v.data(), v.data() + v.size());
    b.cams.push_back(c);
  }
  Vec3 g = in.initial.back().g_ref;
  if (!(g.norm() > 1.0) || !g.allFinite())
    throw InputError("refine: the initial estimate has no gravity (states.csv g_x, g_y, g_z)");
  g.normalize();
  b.g_dir = {g.x(), g.y(), g.z()};

  // the views per frame time: tags of the map, an id seen twice by one camera in a frame dropped
  std::map<int64_t, std::vector<TagDetection>> views;
  std::map<int, int> new_tag_views;
  for (const RefineFrame& f : in.frames) {
    std::map<std::pair<int, int>, int> count;
    for (const TagDetection& d : f.detections) ++count[{d.camera, d.id}];
    for (const TagDetection& d : f.detections) {
      if (d.camera < 0 || d.camera >= in.calib.numCameras())
        throw InputError("refine: a detection of camera " + std::to_string(d.camera) + ", the calibration has " +
                         std::to_string(in.calib.numCameras()));
      if (count[{d.camera, d.id}] != 1) continue;
      if (!b.tags.count(d.id)) {
        // a tag the initial map lacks: a candidate when its size is known
        if (o.default_tag_size <= 0.0 && !o.tag_sizes.count(d.id)) continue;
        ++new_tag_views[d.id];
      }
      views[f.t_ns].push_back(d);
      moveCornersOutward(views[f.t_ns].back(), o.corner_bias_px);
    }
  }
  // new tags seen in at least 10 frames enter with a placeholder pose (seeded below); the others' views are dropped
  std::set<int> new_tags;
  for (const auto& [id, n] : new_tag_views) {
    if (n < 10) continue;
    new_tags.insert(id);
    poseToBlock(Pose::Identity(), b.tags[id].data());
    b.sizes[id] = o.tag_sizes.count(id) ? o.tag_sizes.at(id) : o.default_tag_size;
  }
  auto dropViewsOf = [&views](const std::function<bool(int)>& drop) {
    for (auto it = views.begin(); it != views.end();) {
      auto& v = it->second;
      v.erase(std::remove_if(v.begin(), v.end(), [&](const TagDetection& d) { return drop(d.id); }), v.end());
      it = v.empty() ? views.erase(it) : std::next(it);
    }
  };
  dropViewsOf([&b](int id) { return !b.tags.count(id); });
  std::vector<int64_t> times;
  for (const auto& [t, v] : views) times.push_back(t);
  const std::vector<size_t> kf = selectKeyframes(in.initial, times, o.keyframes);
  if (kf.size() < 2)
    throw InputError("refine: fewer than two keyframes: the initial estimate's states and the recording's frames with "
                     "detections share " + std::to_string(kf.size()) + " times (is the initial estimate a run of this "
                     "recording?)");

  RefineResult res;
  res.keyframes = static_cast<int>(kf.size());
  b.sigma0 = o.sigma_px;
  b.offset_sigma = o.tag_offset_sigma_px;
  b.per_radps = o.sigma_px_per_radps;
  for (size_t i : kf) {
    b.nodes.push_back(nodeFrom(in.initial[i], &views.at(in.initial[i].t_ns)));
    b.nodes.back().rate = (gyroAt(in.imu, in.initial[i].t_ns) - in.initial[i].bg).norm();
  }
  const double huber = o.huber_threshold;
  // seed the new tags and re-seed the initial map's wrong ones at the initial keyframe poses; a new tag that then
  // explains fewer than half of its keyframe views is left out
  {
    BuiltProblem bp0 = buildProblem(b, in.imu, imu_noise, huber, true, true, false, false);
    res.tags_reseeded = reseedTags(bp0, b, huber);
    std::set<int> unexplained;
    const double threshold = explainedThreshold(bp0, huber);
    for (const auto& [id, vs] : viewsByTag(bp0)) {
      double cost = 0;
      if (new_tags.count(id) && 2 * static_cast<size_t>(explainedViews(vs, threshold, cost)) < vs.size())
        unexplained.insert(id);
    }
    for (int id : new_tags)
      if (!unexplained.count(id) && std::find(res.tags_reseeded.begin(), res.tags_reseeded.end(), id) == res.tags_reseeded.end())
        unexplained.insert(id);  // never seeded: fewer than 3 keyframe views
    for (int id : unexplained) {
      new_tags.erase(id);
      b.tags.erase(id);
      b.offsets.erase(id);
      b.sizes.erase(id);
    }
    if (!unexplained.empty()) dropViewsOf([&unexplained](int id) { return unexplained.count(id) > 0; });
    res.tags_added.assign(new_tags.begin(), new_tags.end());
    std::vector<int> reseeded;
    for (int id : res.tags_reseeded)
      if (!new_tags.count(id) && !unexplained.count(id)) reseeded.push_back(id);
    res.tags_reseeded = reseeded;
  }
  const Blocks initial_blocks = b;
  auto t0 = Clock::now();
  // solve 1a at the given sigma, to measure the corner noise
  {
    BuiltProblem bp = buildProblem(b, in.imu, imu_noise, huber, true, true, o.estimate_intrinsics,
                                   o.estimate_extrinsics);
    auto s = solve(bp, o, "refine keyframes (corner sigma as configured)");
    res.iterations += static_cast<int>(s.iterations.size()) - 1;
    const std::vector<int> again = reseedTags(bp, b, huber);
    for (int id : again)
      if (std::find(res.tags_reseeded.begin(), res.tags_reseeded.end(), id) == res.tags_reseeded.end())
        res.tags_reseeded.push_back(id);
    if (!again.empty()) {
      if (o.progress) {
        std::ostringstream os;
        os << "refine: " << again.size() << " tag(s) the solution did not explain re-seeded (ids";
        for (int id : again) os << " " << id;
        o.progress(os.str() + ")");
      }
      s = solve(bp, o, "refine keyframes (corner sigma as configured, tags re-seeded)");
      res.iterations += static_cast<int>(s.iterations.size()) - 1;
    }
    std::vector<double> coords;
    residualStats(bp, b, huber, &coords);
    const double measured = 1.4826 * median(coords);
    if (measured > 1e-4) b.scale = measured / b.sigma0;
  }
  res.sigma_px = b.scale * b.sigma0;
  res.sigma_px_per_radps = b.scale * b.per_radps;
  const double scale = b.scale;
  // solve 1b at the measured sigma, from the first's solution; its cost at the initial values for the report
  const Blocks solved_a = b;
  b = initial_blocks;
  b.scale = scale;
  BuiltProblem bp = buildProblem(b, in.imu, imu_noise, huber, true, true, o.estimate_intrinsics,
                                 o.estimate_extrinsics);
  res.cost_initial = evaluateCost(*bp.problem);
  res.initial_residuals = residualStats(bp, b, huber);
  // copy solve 1a's values into the blocks the problem points at
  for (size_t k = 0; k < b.nodes.size(); ++k) {
    b.nodes[k].pose = solved_a.nodes[k].pose;
    b.nodes[k].sb = solved_a.nodes[k].sb;
  }
  // element by element: the problem holds pointers into these blocks
  for (auto& [id, t] : b.tags) t = solved_a.tags.at(id);
  for (auto& [id, c] : b.offsets) c = solved_a.offsets.at(id);
  for (size_t k = 0; k < b.cams.size(); ++k) {
    b.cams[k].extr = solved_a.cams[k].extr;
    std::copy(solved_a.cams[k].intr.begin(), solved_a.cams[k].intr.end(), b.cams[k].intr.begin());
  }
  b.g_dir = solved_a.g_dir;
  {
    std::ostringstream st;
    st << "refine keyframes (corner sigma measured: " << res.sigma_px << " px + " << res.sigma_px_per_radps
       << " px per rad/s)";
    const auto s = solve(bp, o, st.str());
    res.iterations += static_cast<int>(s.iterations.size()) - 1;
    res.cost_final = s.final_cost;
    res.termination = s.BriefReport();
  }
  res.final_residuals = residualStats(bp, b, huber);
  {
    double chi2 = 0;
    for (ceres::ResidualBlockId id : bp.imu_blocks) {
      double r[15];
      bp.problem->EvaluateResidualBlock(id, false, nullptr, r, nullptr);
      for (double x : r) chi2 += x * x;
    }
    res.imu_chi2_per_factor = bp.imu_blocks.empty() ? 0.0 : chi2 / static_cast<double>(bp.imu_blocks.size());
  }
  res.time_keyframes_s = seconds(Clock::now() - t0);

  // the map and its marginal covariances
  t0 = Clock::now();
  std::map<int, int> seen;
  for (const BuiltProblem::View& v : bp.views) ++seen[v.det->id];
  ceres::Covariance::Options co;
  co.num_threads = o.threads;
  ceres::Covariance cov(co);
  std::vector<std::pair<const double*, const double*>> pairs;
  for (const auto& [id, t] : b.tags)
    if (id != ref_id && seen.count(id)) pairs.emplace_back(t.data(), t.data());
  if (!cov.Compute(pairs, bp.problem.get()))
    throw RuntimeFailure("refine: the map's covariance cannot be computed (a tag or keyframe the data do not determine)");
  res.map = in.initial_map;
  for (TagMapEntry& e : res.map.tags) {
    if (!seen.count(e.id) && e.id != ref_id) {
      ++res.tags_fixed;
      continue;
    }
    e.T_ref_tag = poseFromBlock(b.tags.at(e.id).data());
    e.times_seen = seen.count(e.id) ? seen.at(e.id) : 0;
    if (e.id == ref_id) {
      e.covariance.setZero();
      continue;
    }
    Eigen::Matrix<double, 6, 6, Eigen::RowMajor> P;
    cov.GetCovarianceBlockInTangentSpace(b.tags.at(e.id).data(), b.tags.at(e.id).data(), P.data());
    e.covariance = P;
  }
  for (int id : res.tags_added) {
    TagMapEntry e;
    e.id = id;
    e.size = b.sizes.at(id);
    e.T_ref_tag = poseFromBlock(b.tags.at(id).data());
    e.times_seen = seen.count(id) ? seen.at(id) : 0;
    Eigen::Matrix<double, 6, 6, Eigen::RowMajor> P;
    cov.GetCovarianceBlockInTangentSpace(b.tags.at(id).data(), b.tags.at(id).data(), P.data());
    e.covariance = P;
    res.map.tags.push_back(e);
  }
  res.calib = in.calib;
  for (int k = 0; k < in.calib.numCameras(); ++k) {
    const CameraModel m = b.cams[static_cast<size_t>(k)].camera();
    const Pose T = poseFromBlock(b.cams[static_cast<size_t>(k)].extr.data());
    if (k == 0) {
      res.calib.camera = m;
      res.calib.T_imu_cam = T;
    } else {
      res.calib.extra_cameras[static_cast<size_t>(k - 1)].camera = m;
      res.calib.extra_cameras[static_cast<size_t>(k - 1)].T_imu_cam = T;
    }
  }
  res.g_ref = b.gravity * Vec3(b.g_dir[0], b.g_dir[1], b.g_dir[2]);
  res.time_covariance_s = seconds(Clock::now() - t0);

  // solve 2: every frame with an initial state, the map and calibration fixed
  t0 = Clock::now();
  Blocks f = b;  // the map, offsets, calibration, gravity and corner sigma of solve 1; the frames as nodes
  f.nodes.clear();
  size_t k = 0;
  for (const EstState& e : in.initial) {
    while (k + 1 < kf.size() && in.initial[kf[k + 1]].t_ns <= e.t_ns) ++k;
    // the initial state moved by its keyframe's correction (T_new = C T_old, C = T_kf_refined T_kf_initial^-1)
    const Pose C = poseFromBlock(b.nodes[k].pose.data()) * in.initial[kf[k]].T_ref_imu.inverse();
    EstState m = e;
    m.T_ref_imu = C * e.T_ref_imu;
    m.v_ref = C.R() * e.v_ref;
    m.bg = seg(b.nodes[k].sb, 1);
    m.ba = seg(b.nodes[k].sb, 2);
    auto v = views.find(e.t_ns);
    f.nodes.push_back(nodeFrom(m, v == views.end() ? nullptr : &v->second));
    f.nodes.back().rate = (gyroAt(in.imu, e.t_ns) - e.bg).norm();
  }
  BuiltProblem fp = buildProblem(f, in.imu, imu_noise, huber, false, false, false, false);
  {
    const auto s = solve(fp, o, "refine trajectory");
    res.trajectory_cost_initial = s.initial_cost;
    res.trajectory_cost_final = s.final_cost;
  }
  res.trajectory_residuals = residualStats(fp, f, huber);
  res.frames = static_cast<int>(f.nodes.size());
  for (size_t i = 0; i < f.nodes.size(); ++i) {
    EstState e = in.initial[i];
    const Node& n = f.nodes[i];
    e.T_ref_imu = poseFromBlock(n.pose.data());
    e.v_ref = seg(n.sb, 0);
    e.bg = seg(n.sb, 1);
    e.ba = seg(n.sb, 2);
    e.omega_imu = gyroAt(in.imu, e.t_ns) - e.bg;
    e.g_ref = res.g_ref;
    e.P_pose.setZero();
    e.P_vel.setZero();
    res.trajectory.push_back(e);
  }
  res.time_trajectory_s = seconds(Clock::now() - t0);
  return res;
}

}  // namespace tagvio::batch
