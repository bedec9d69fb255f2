// Speed of `tagvio simulate` against the renderer alone, in one run (not a test: prints figures and ratios).
//
//   BM_BareRender        Renderer::render (mjr_render + readPixels + conversion into the camera model) at the
//                        frame poses of the same scene and motion: the floor any simulator pays per frame
//   BM_Simulate          the full simulate loop: Simulator (IMU + noise + frames) + EurocWriter (CSV + PNG)
//   BM_SimulateBlur      the same with 20 ms exposure and 8 blur sub-frames
// Summary: frames/s of each, the ratio simulate / bare render (target >= 0.9), and seconds per simulated
// minute with and without blur.
//
// Usage: bench_simulate [--scene scenes/table.xml] [google benchmark flags]
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <string>
#include <unistd.h>
#include <vector>

#include "tagvio/sim/euroc_writer.hpp"
#include "tagvio/sim/renderer.hpp"
#include "tagvio/sim/scene.hpp"
#include "tagvio/sim/simulator.hpp"

namespace fs = std::filesystem;
using namespace tagvio;
using namespace tagvio::sim;

namespace {

std::string g_scene = "scenes/table.xml";  // run from the repository root, or pass --scene
// simulated seconds per iteration [s]: long enough to amortise start-up like a real run; blur is 8x slower
constexpr double kDuration = 10.0, kDurationBlur = 2.0;

SimConfig config(bool blur) {
  SimConfig c;
  c.scene_path = g_scene;
  c.motion = "handheld";
  c.duration_s = blur ? kDurationBlur : kDuration;
  c.seed = 1;
  if (blur) {
    c.stress.exposure_s = 0.02;
    c.stress.blur_subframes = 8;
  }
  return c;
}

void BM_BareRender(benchmark::State& state) {
  // same scene, camera and frame poses as the simulation, nothing else
  const SimConfig c = config(false);
  Scene scene = Scene::fromFile(c.scene_path);
  scene.setCameraExtrinsics(c.T_imu_cam);
  std::vector<Pose> poses;
  {
    Simulator sim(SimConfig([&] {
      SimConfig m = c;
      m.render_images = false;
      return m;
    }()));
    while (auto e = sim.next())
      if (auto* f = std::get_if<SimFrame>(&*e)) poses.push_back(f->T_world_imu);
  }
  Renderer r(scene, c.camera, c.render);
  size_t i = 0;
  int64_t frames = 0;
  for (auto _ : state) {
    cv::Mat img = r.render(poses[i++ % poses.size()]);
    benchmark::DoNotOptimize(img.data);
    ++frames;
  }
  state.counters["frames_per_s"] = benchmark::Counter(double(frames), benchmark::Counter::kIsRate);
}

void simulateLoop(benchmark::State& state, bool blur) {
  const fs::path dir = fs::temp_directory_path() / ("tagvio_bench_sim_" + std::to_string(::getpid()));
  int64_t frames = 0;
  for (auto _ : state) {
    // construction (scene load, GL context) is part of the command's cost
    Simulator sim(config(blur));
    EurocWriterOptions o;
    o.overwrite = true;
    const auto sum = writeEurocDataset(sim, dir.string(), o);
    frames += sum.frames_written;
  }
  fs::remove_all(dir);
  state.counters["frames_per_s"] = benchmark::Counter(double(frames), benchmark::Counter::kIsRate);
}
void BM_Simulate(benchmark::State& state) { simulateLoop(state, false); }
void BM_SimulateBlur(benchmark::State& state) { simulateLoop(state, true); }

BENCHMARK(BM_BareRender)->Unit(benchmark::kMillisecond)->MinTime(3.0)->UseRealTime();
BENCHMARK(BM_Simulate)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SimulateBlur)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

// keeps the frames/s counters to print the ratio at the end
class Collect : public benchmark::ConsoleReporter {
 public:
  std::map<std::string, double> fps;
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      const std::string name = r.benchmark_name();
      if (auto it = r.counters.find("frames_per_s"); it != r.counters.end()) fps[name] = it->second;
    }
    ConsoleReporter::ReportRuns(runs);
  }
};

// bare render and the simulate loop alternated in blocks of 10 frames, so a changing machine load hits both
// alike; steady state (start-up excluded). Returns {bare fps, simulate fps}.
std::pair<double, double> interleaved() {
  using clk = std::chrono::steady_clock;
  const SimConfig c = config(false);
  Scene scene = Scene::fromFile(c.scene_path);
  scene.setCameraExtrinsics(c.T_imu_cam);
  Renderer bare(scene, c.camera, c.render);
  const fs::path dir = fs::temp_directory_path() / ("tagvio_bench_int_" + std::to_string(::getpid()));
  Simulator sim(c);
  EurocWriterOptions o;
  o.overwrite = true;
  double t_bare = 0, t_sim = 0;
  long n_bare = 0, n_sim = 0;
  {
    EurocWriter w(dir.string(), sim, o);
    std::vector<Pose> poses;
    bool more = true;
    while (more) {
      // simulate until 10 more frames
      auto t0 = clk::now();
      long got = 0;
      while (got < 10) {
        auto e = sim.next();
        if (!e) {
          more = false;
          break;
        }
        w.write(*e);
        if (auto* f = std::get_if<SimFrame>(&*e)) {
          poses.push_back(f->T_world_imu);
          ++got;
        }
      }
      if (!more) w.finish();  // the last PNGs count
      t_sim += std::chrono::duration<double>(clk::now() - t0).count();
      n_sim += got;
      // the same poses, bare
      t0 = clk::now();
      for (long i = 0; i < got; ++i) {
        cv::Mat img = bare.render(poses[poses.size() - size_t(got) + size_t(i)]);
        benchmark::DoNotOptimize(img.data);
      }
      t_bare += std::chrono::duration<double>(clk::now() - t0).count();
      n_bare += got;
    }
  }
  fs::remove_all(dir);
  return {n_bare / t_bare, n_sim / t_sim};
}

}  // namespace

int main(int argc, char** argv) {
  // our own flag first, the rest to Google Benchmark
  std::vector<char*> rest{argv[0]};
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--scene") == 0 && i + 1 < argc)
      g_scene = argv[++i];
    else
      rest.push_back(argv[i]);
  }
  int n = int(rest.size());
  benchmark::Initialize(&n, rest.data());
  Collect rep;
  benchmark::RunSpecifiedBenchmarks(&rep);
  const auto find = [&](const std::map<std::string, double>& m, const char* prefix) {
    for (const auto& [k, v] : m)
      if (k.rfind(prefix, 0) == 0) return v;
    return 0.0;
  };
  const double bare = find(rep.fps, "BM_BareRender"), sim = find(rep.fps, "BM_Simulate/"),
               blur = find(rep.fps, "BM_SimulateBlur");
  const double sim_fps = sim;
  std::printf("\nscene %s, 752x480 EuRoC cam0 intrinsics\n", g_scene.c_str());
  std::printf("bare render+readPixels: %.1f frames/s\n", bare);
  std::printf("tagvio simulate loop:   %.1f frames/s  ratio %.3f (target >= 0.9; start-up included)\n", sim_fps,
              bare > 0 ? sim_fps / bare : 0.0);
  const auto [ib, is] = interleaved();
  std::printf("interleaved, steady state: bare %.1f frames/s, simulate %.1f frames/s, ratio %.3f (target >= 0.9)\n",
              ib, is, is / ib);
  // a simulated minute is 1200 frames at 20 Hz
  if (sim_fps > 0) std::printf("seconds per simulated minute, no blur: %.1f s\n", 1200.0 / sim_fps);
  if (blur > 0) std::printf("seconds per simulated minute, 20 ms exposure, 8 blur sub-frames: %.1f s\n", 1200.0 / blur);
  benchmark::Shutdown();
  return 0;
}
