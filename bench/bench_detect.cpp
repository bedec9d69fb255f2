// Detection time per frame on the real EuRoC AprilGrid image (../shared/data/euroc_aprilgrid_image) and on AprilTag's
// real photos, for each stage the detector adds to AprilTag (not a test: prints figures and ratios).
//
//   BM_AprilGrid/0   one AprilTag pass, no corner check (the detector as AprilTag alone)
//   BM_AprilGrid/1   + the corner outlier check
//   BM_AprilGrid/2   + the AprilGrid completion passes (the default)
//   BM_Photo/0, /1   tag36h11 on a real photo, without and with the corner check
//
// Usage: bench_detect [google benchmark flags]
#include <benchmark/benchmark.h>

#include <cstdio>
#include <map>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "tagvio/frontend/detector.hpp"
#include "bench_common.hpp"

using namespace tagvio;

namespace {

#ifdef TAGVIO_SOURCE_DIR
const std::string kData = std::string(TAGVIO_SOURCE_DIR) + "/../shared/data";
#else
const std::string kData = "../shared/data";
#endif

void run(benchmark::State& state, const std::string& path, DetectorConfig c) {
  const cv::Mat gray = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (gray.empty()) {
    state.SkipWithError(("cannot read " + path).c_str());
    return;
  }
  TagDetector det(c);
  size_t n = 0;
  for (auto _ : state) {
    n = det.detect(gray).size();
    benchmark::DoNotOptimize(n);
  }
  state.counters["tags"] = static_cast<double>(n);
}

void BM_AprilGrid(benchmark::State& state) {
  DetectorConfig c;
  c.family = "aprilgrid";
  const int stage = static_cast<int>(state.range(0));
  if (stage < 2) c.grid_spacing = 0.0;
  if (stage < 1) c.max_edge_offset_px = 0.0;
  run(state, kData + "/euroc_aprilgrid_image/cam0_1403709395937837056.png", c);
}

void BM_Photo(benchmark::State& state) {
  DetectorConfig c;
  if (state.range(0) == 0) c.max_edge_offset_px = 0.0;
  run(state, kData + "/apriltag_photos/34085369442_304b6bafd9_c.jpg", c);
}

BENCHMARK(BM_AprilGrid)->DenseRange(0, 2)->Unit(benchmark::kMillisecond)->MinTime(0.5);
BENCHMARK(BM_Photo)->DenseRange(0, 1)->Unit(benchmark::kMillisecond)->MinTime(0.5);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  bench::Collect rep;
  benchmark::RunSpecifiedBenchmarks(&rep);
  auto row = [&](const char* what, const std::string& name, const std::string& base) {
    const auto it = rep.runs.find(name), b = rep.runs.find(base);
    if (it == rep.runs.end() || b == rep.runs.end()) return;
    std::printf("%-58s %6.2f ms per frame (%.2fx AprilTag alone), %.0f tags\n", what, it->second.time,
                it->second.time / b->second.time, it->second.counters["tags"]);
  };
  std::printf("\nreal EuRoC AprilGrid image (752x480, 36 tags):\n");
  row("  AprilTag alone (one pass)", "BM_AprilGrid/0", "BM_AprilGrid/0");
  row("  + corner outlier check", "BM_AprilGrid/1", "BM_AprilGrid/0");
  row("  + AprilGrid completion (the default)", "BM_AprilGrid/2", "BM_AprilGrid/0");
  std::printf("real AprilTag photo (799x533, tag36h11):\n");
  row("  AprilTag alone", "BM_Photo/0", "BM_Photo/0");
  row("  + corner outlier check (the default)", "BM_Photo/1", "BM_Photo/0");
  benchmark::Shutdown();
  return 0;
}
