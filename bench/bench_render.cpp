// Frames per second of bare rendering of the table scene: MuJoCo + OSMesa render and readPixels, and the full
// Renderer::render() into EuRoC intrinsics (remap path) and into radtan-distorted intrinsics.
#include <benchmark/benchmark.h>

#include <cmath>
#include <filesystem>
#include <string>

#include "tagvio/sim/renderer.hpp"
#include "tagvio/sim/scene.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

// the repo root: TAGVIO_SOURCE_DIR when the build defines it, else two levels above this file
std::string tablePath() {
#ifdef TAGVIO_SOURCE_DIR
  const std::filesystem::path root(TAGVIO_SOURCE_DIR);
#else
  const std::filesystem::path root = std::filesystem::path(__FILE__).parent_path().parent_path();
#endif
  return (root / "scenes" / "table.xml").string();
}

Pose viewPose(double t) {
  // camera 0.7 m above the table looking down, drifting sideways so every frame differs
  Mat3 R;
  R << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  return Pose(R, Vec3(0.1 * std::sin(t), -0.05, 0.7));
}

void runLoop(benchmark::State& state, const CameraModel& cam, bool raw) {
  Scene s = Scene::fromFile(tablePath());
  Renderer r(s, cam);
  double t = 0;
  for (auto _ : state) {
    s.setRigPose(viewPose(t));
    if (raw) {
      benchmark::DoNotOptimize(r.renderRawRgb().data);
    } else {
      benchmark::DoNotOptimize(r.renderCurrent().data);
    }
    t += 0.01;
  }
  state.counters["fps"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["raw_w"] = r.rawWidth();
  state.counters["raw_h"] = r.rawHeight();
}

CameraModel directCamera() {
  CameraModel c;
  c.fx = c.fy = 458.0;
  c.cx = (c.width - 1) / 2.0;
  c.cy = (c.height - 1) / 2.0;
  return c;
}

}  // namespace

// bare MuJoCo render + readPixels + row flip, 752x480
static void BM_RenderReadPixels(benchmark::State& state) { runLoop(state, directCamera(), true); }
BENCHMARK(BM_RenderReadPixels)->Unit(benchmark::kMillisecond)->UseRealTime();

// Renderer::render into EuRoC pinhole intrinsics (off-centre principal point: remap path)
static void BM_RenderEurocPinhole(benchmark::State& state) { runLoop(state, CameraModel(), false); }
BENCHMARK(BM_RenderEurocPinhole)->Unit(benchmark::kMillisecond)->UseRealTime();

// Renderer::render into EuRoC radtan intrinsics
static void BM_RenderEurocRadTan(benchmark::State& state) {
  CameraModel c;
  c.model = DistortionModel::RadTan;
  c.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  runLoop(state, c, false);
}
BENCHMARK(BM_RenderEurocRadTan)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
