// Filter cost per frame against the number of tags in the state and the number seen per frame (not a test: prints
// figures, ratios and PASS/MISS against the budgets of docs/performance.md).
//
//   BM_FilterFrame/N/K   one camera frame of TagEkf: 10 IMU samples (200 Hz at 20 Hz frames) and K tag updates,
//                        with N tags in the state (a known map loaded with covariance, so all N are estimated)
//   BM_PendingFrame/K    one frame of a started filter in which, besides the reference tag, K tags are seen that
//                        cannot be initialised (tilted 87 degrees, seen almost edge-on); K = 0 is
//                        the same frame without them
//
// World: tags of 5 cm on a floor grid (8 cm pitch), the camera 0.6 m above its centre looking down, at rest. The
// K tags nearest the image centre are seen, their corners projected through the EuRoC cam0 model plus 0.3 px of
// seeded noise. Summary: time per frame for each N and K, the fitted exponent of time against N, and the budgets
// "100 tags in state, 30 seen <= 10 ms" and "pending tags <= 1 ms per frame".
//
// Usage: bench_filter [google benchmark flags]
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "tagvio/filter/tag_ekf.hpp"
#include "tagvio/frontend/pnp.hpp"
#include "bench_common.hpp"

using namespace tagvio;

namespace {

constexpr double kSize = 0.05, kPitch = 0.08, kHeight = 0.6;

struct World {
  Calibration calib;
  std::vector<TagMapEntry> tags;  // id, size, T_ref_tag (floor, z up)
  Pose T_ref_imu;
  ImuSample rest;
};

Calibration euroc() {
  Calibration c;
  c.camera.model = DistortionModel::RadTan;
  c.camera.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  Mat3 R;
  R << 0.0148655429818, -0.999880929698, 0.00414029679422, 0.999557249008, 0.0149672133247, 0.025715529948,
      -0.0257744366974, 0.00375618835797, 0.999660727178;
  c.T_imu_cam = Pose(R, Vec3(-0.0216401454975, -0.064676986768, 0.00981073058949));
  return c;
}

// n tags on a square floor grid around the origin, tag 0 (the reference) nearest the middle
World makeWorld(int n) {
  World w;
  w.calib = euroc();
  const int side = static_cast<int>(std::ceil(std::sqrt(double(n))));
  std::vector<Vec3> pos;
  for (int i = 0; i < side; ++i)
    for (int j = 0; j < side; ++j)
      pos.emplace_back((i - 0.5 * (side - 1)) * kPitch, (j - 0.5 * (side - 1)) * kPitch, 0.0);
  std::sort(pos.begin(), pos.end(), [](const Vec3& a, const Vec3& b) { return a.norm() < b.norm(); });
  for (int id = 0; id < n; ++id) {
    TagMapEntry e;
    e.id = id;
    e.size = kSize;
    e.T_ref_tag = Pose(Mat3::Identity(), pos[static_cast<size_t>(id)]);
    e.covariance = Mat6::Identity() * 1e-6;
    w.tags.push_back(e);
  }
  Mat3 R_ref_cam;
  R_ref_cam << 1, 0, 0, 0, -1, 0, 0, 0, -1;  // looking down
  const Pose T_ref_cam(R_ref_cam, Vec3(0.004, -0.003, kHeight));
  w.T_ref_imu = T_ref_cam * w.calib.T_imu_cam.inverse();
  w.rest.accel = w.T_ref_imu.R().transpose() * Vec3(0, 0, w.calib.gravity);
  return w;
}

// the k tags nearest the image centre, projected, with 0.3 px noise
std::vector<TagDetection> detections(const World& w, int k, std::mt19937_64& rng) {
  std::normal_distribution<double> noise(0.0, 0.3);
  const Pose T_cam_ref = (w.T_ref_imu * w.calib.T_imu_cam).inverse();
  std::vector<TagDetection> out;
  for (const auto& t : w.tags) {
    if (static_cast<int>(out.size()) >= k) break;
    TagDetection d;
    d.id = t.id;
    bool in = true;
    for (int i = 0; i < 4; ++i) {
      const Vec3 p = T_cam_ref * (t.T_ref_tag * tagCornerInTag(i, t.size));
      if (p.z() <= 0.05) {
        in = false;
        break;
      }
      d.corners_px[static_cast<size_t>(i)] = w.calib.camera.project(p) + Vec2(noise(rng), noise(rng));
      in = in && w.calib.camera.inImage(d.corners_px[static_cast<size_t>(i)], 2.0);
    }
    if (in) out.push_back(d);
  }
  return out;
}

struct Frame {
  TagEkf ekf;
  int64_t t = 0;
  Frame(const World& w, const FilterConfig& cfg) : ekf(w.calib, cfg) {}
  void step(const World& w, const std::vector<TagDetection>& dets) {
    for (int i = 0; i < 10; ++i) {
      ImuSample s = w.rest;
      t += 5'000'000;
      s.t_ns = t;
      ekf.addImu(s);
    }
    ekf.addFrame(t, dets);
  }
};

void BM_FilterFrame(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0)), k = static_cast<int>(state.range(1));
  const World w = makeWorld(n);
  TagMap map;
  map.reference_tag = 0;
  map.tags = w.tags;
  FilterConfig cfg;
  Frame f(w, cfg);
  f.ekf.loadMap(map, MapPriorMode::WithCovariance);
  std::mt19937_64 rng(7);
  std::vector<std::vector<TagDetection>> frames;
  for (int i = 0; i < 64; ++i) frames.push_back(detections(w, k, rng));
  for (int i = 0; i < 20; ++i) f.step(w, frames[static_cast<size_t>(i)]);  // start-up and settling
  if (!f.ekf.initialised()) {
    state.SkipWithError("filter did not start");
    return;
  }
  size_t i = 0;
  for (auto _ : state) f.step(w, frames[i++ % frames.size()]);
  state.counters["state_dim"] = f.ekf.stateDim();
  state.counters["seen"] = static_cast<double>(frames[0].size());
}

void BM_PendingFrame(benchmark::State& state) {
  const int k = static_cast<int>(state.range(0));
  // the reference tag under the camera starts the filter; k more tags around it, each tilted 87 degrees (seen
  // almost edge-on, 3 x 50 px), are seen in every frame by a camera at rest, and no view is good enough to
  // initialise them
  World w = makeWorld(1);
  const World grid = makeWorld(k + 1);
  for (int id = 1; id <= k; ++id) {
    TagMapEntry e = grid.tags[static_cast<size_t>(id)];
    e.T_ref_tag = Pose(Mat3(Eigen::AngleAxisd(87.0 * M_PI / 180.0, Vec3::UnitX())), 2.0 * e.T_ref_tag.p);
    w.tags.push_back(e);
  }
  FilterConfig cfg;
  Frame f(w, cfg);
  std::mt19937_64 rng(11);
  std::vector<std::vector<TagDetection>> frames;
  for (int i = 0; i < 64; ++i) frames.push_back(detections(w, k + 1, rng));
  for (int i = 0; i < 20; ++i) f.step(w, frames[static_cast<size_t>(i)]);
  if (!f.ekf.initialised()) {
    state.SkipWithError("filter did not start");
    return;
  }
  size_t i = 0;
  for (auto _ : state) f.step(w, frames[i++ % frames.size()]);
  state.counters["seen"] = static_cast<double>(frames[0].size());
  state.counters["tags_in_state"] = static_cast<double>(f.ekf.tagIds().size());
}

BENCHMARK(BM_FilterFrame)
    ->ArgsProduct({{10, 20, 40, 80, 100, 160}, {10, 30}})
    ->Unit(benchmark::kMillisecond)
    ->MinTime(0.3);
BENCHMARK(BM_PendingFrame)->Arg(0)->Arg(10)->Arg(30)->Unit(benchmark::kMillisecond)->MinTime(0.3);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  bench::Collect rep;
  benchmark::RunSpecifiedBenchmarks(&rep);
  auto get = [&](const std::string& name) { return rep.time(name); };
  std::printf("\nfilter time per frame [ms] (10 IMU samples + the updates), tags in state x tags seen:\n");
  std::printf("%8s %10s %10s\n", "in state", "10 seen", "30 seen");
  std::vector<double> lx, ly;
  for (int n : {10, 20, 40, 80, 100, 160}) {
    const double a = get("BM_FilterFrame/" + std::to_string(n) + "/10"),
                 b = get("BM_FilterFrame/" + std::to_string(n) + "/30");
    std::printf("%8d %10.3f %10.3f\n", n, a, b);
    if (n >= 40 && std::isfinite(b)) lx.push_back(std::log(n)), ly.push_back(std::log(b));
  }
  // least-squares slope of log time against log tags in state, 30 seen, from 40 tags up
  double exponent = std::nan("");
  if (lx.size() >= 2) {
    double mx = 0, my = 0, sxy = 0, sxx = 0;
    for (size_t i = 0; i < lx.size(); ++i) mx += lx[i] / lx.size(), my += ly[i] / lx.size();
    for (size_t i = 0; i < lx.size(); ++i) sxy += (lx[i] - mx) * (ly[i] - my), sxx += (lx[i] - mx) * (lx[i] - mx);
    exponent = sxy / sxx;
  }
  std::printf("cost grows as (tags in state)^%.2f at 30 seen (fit over 40-160 tags)\n", exponent);
  const double t100 = get("BM_FilterFrame/100/30");
  std::printf("budget: 100 tags in state, 30 seen: %.2f ms per frame (<= 10 ms): %s\n", t100,
              t100 <= 10.0 ? "PASS" : "MISS");
  const double p0 = get("BM_PendingFrame/0");
  for (int k : {10, 30}) {
    const double p = get("BM_PendingFrame/" + std::to_string(k)) - p0;
    std::printf("budget: %d tags seen that cannot be initialised: +%.3f ms per frame over the same frame without "
                "them (<= 1 ms): %s\n", k, p, p <= 1.0 ? "PASS" : "MISS");
  }
  benchmark::Shutdown();
  return 0;
}
