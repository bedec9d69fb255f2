// The tagvio program as a user runs it: printed tag sheets decode back, bad input exits 2 naming the file.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include "cli_helpers.hpp"
#include "tagvio/frontend/detector.hpp"

namespace {

namespace fs = std::filesystem;

using Result = tagvio::test::CliResult;
using tagvio::test::runCli;

fs::path tempDir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("tagvio_cli_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace

TEST(Cli, TagSheetDecodesBackToTheRequestedIds) {
  const auto d = tempDir("sheet");
  const auto png = (d / "sheet.png").string();
  const Result r = runCli("tags --family tag25h9 --ids 3-6,9 --size 0.03 --dpi 200 --out " + png);
  ASSERT_EQ(r.code, 0) << r.output;
  cv::Mat im = cv::imread(png, cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(im.empty());
  tagvio::DetectorConfig cfg;
  cfg.family = "tag25h9";
  cfg.quad_decimate = 1.0;
  std::set<int> ids;
  for (const auto& det : tagvio::TagDetector(cfg).detect(im)) {
    ids.insert(det.id);
    // printed edge at 200 dpi: 0.03 m / 0.0254 m * 200 = 236.2 px
    EXPECT_NEAR((det.corners_px[1] - det.corners_px[0]).norm(), 0.03 / 0.0254 * 200, 1.5);
  }
  EXPECT_EQ(ids, (std::set<int>{3, 4, 5, 6, 9}));
}

TEST(Cli, BadInputExitsTwoAndNamesTheFileAndLine) {
  const auto d = tempDir("bad");
  // a config with a malformed value
  const auto cfg = (d / "bad.yaml").string();
  std::ofstream(cfg) << "filter:\n  sigma_px: [1\n";
  Result r = runCli("run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml,duration=1,measurement=1 --config " + cfg);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("bad.yaml:"), std::string::npos) << r.output;
  // an unknown tag family in the detector section
  std::ofstream(cfg) << "detector:\n  family: tag99h9\n";
  r = runCli("run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml,duration=1,measurement=1 --config " + cfg);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("bad.yaml:2"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("tag99h9"), std::string::npos) << r.output;
  // a source that does not exist
  r = runCli("run " + (d / "nothing").string());
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("nothing"), std::string::npos) << r.output;
  // an unknown simulation key
  r = runCli("run sim:scene=x.xml,speed=3");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("speed"), std::string::npos) << r.output;
  // an unknown family for a tag sheet
  r = runCli("tags --family tag99h9 --ids 1 --out " + (d / "x.png").string());
  EXPECT_EQ(r.code, 2) << r.output;
  // a negative motion offset, and a filter key out of range
  r = runCli("run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml,duration=1,measurement=1,offset=-2");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("offset"), std::string::npos) << r.output;
  std::ofstream(cfg) << "filter:\n  startup:\n    window_s: -1\n";
  r = runCli("run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml,duration=1,measurement=1 --config " + cfg);
  EXPECT_NE(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("startup.window_s"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(":3"), std::string::npos) << r.output;  // the line of the bad value
}

// a run started 5 s into the motion sees the motion of [5, 7] s: another geometry than from 0, same IMU clock
TEST(Cli, SimulationOffsetStartsLaterInTheMotion) {
  const auto d = tempDir("offset");
  const std::string base = "run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml,duration=2,measurement=1";
  Result a = runCli(base + " --out " + (d / "a").string());
  Result b = runCli(base + ",offset=5 --out " + (d / "b").string());
  ASSERT_EQ(a.code, 0) << a.output;
  ASSERT_EQ(b.code, 0) << b.output;
  std::ifstream fa(d / "a" / "trajectory.tum"), fb(d / "b" / "trajectory.tum");
  std::string la = "#", lb = "#";
  while (!la.empty() && la[0] == '#' && std::getline(fa, la)) {}
  while (!lb.empty() && lb[0] == '#' && std::getline(fb, lb)) {}
  // the same first time stamp, another pose
  EXPECT_EQ(la.substr(0, la.find(' ')), lb.substr(0, lb.find(' ')));
  ASSERT_FALSE(la.empty());
  ASSERT_FALSE(lb.empty());
  EXPECT_NE(la, lb);
}

// a rendered AprilGrid with the default configuration (family tag36h11): the detector takes the scene's family
// (and the sizes), so every frame has detections; --no-scene-tags keeps the configuration's family: none
TEST(Cli, RunTakesTheTagFamilyFromTheScene) {
  const auto d = tempDir("family");
  Result r = runCli("simulate --scene " + std::string(TAGVIO_SOURCE_DIR) +
                    "/scenes/aprilgrid.xml --duration 1 --quiet --out " + (d / "D").string());
  ASSERT_EQ(r.code, 0) << r.output;
  r = runCli("run " + (d / "D").string() + " --out " + (d / "E").string());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("detector family aprilgrid taken from the scene description"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("frames 20, with detections 20,"), std::string::npos) << r.output;
  r = runCli("run " + (d / "D").string() + " --no-scene-tags --out " + (d / "F").string());
  EXPECT_NE(r.output.find("with detections 0"), std::string::npos) << r.output;

  // detection only: the same detections (frames.csv: count and ids per frame), no filter, an empty estimate
  r = runCli("run " + (d / "D").string() + " --detect-only --out " + (d / "G").string());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("frames 20, with detections 20,"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("(detection only, no filter)"), std::string::npos) << r.output;
  auto rows = [](const fs::path& p) {
    std::vector<std::string> out;
    std::ifstream in(p);
    for (std::string line; std::getline(in, line);)
      if (!line.empty() && line[0] != '#') out.push_back(line);
    return out;
  };
  const auto full = rows(d / "E" / "frames.csv"), only = rows(d / "G" / "frames.csv");
  ASSERT_EQ(full.size(), 20u);
  ASSERT_EQ(only.size(), full.size());
  for (size_t i = 0; i < full.size(); ++i) {
    // t_ns, detections, accepted, ids: all but the accepted count agree
    auto fields = [](const std::string& l) {
      std::vector<std::string> f;
      std::stringstream ss(l);
      for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
      return f;
    };
    const auto a = fields(full[i]), b = fields(only[i]);
    ASSERT_EQ(a.size(), 4u) << full[i];
    ASSERT_EQ(b.size(), 4u) << only[i];
    EXPECT_EQ(a[0], b[0]);
    EXPECT_EQ(a[1], b[1]);
    EXPECT_EQ(a[3], b[3]);
    EXPECT_EQ(b[2], "0");
    std::stringstream ids(a[3]);
    int n = 0;
    for (int id; ids >> id;) ++n;
    EXPECT_EQ(std::to_string(n), a[1]) << full[i];
  }
  EXPECT_TRUE(rows(d / "G" / "states.csv").empty());
  // no update, so no mean NIS: JSON null, never a bare nan that no JSON reader takes
  std::ifstream sj(d / "G" / "summary.json");
  const std::string summary((std::istreambuf_iterator<char>(sj)), std::istreambuf_iterator<char>());
  EXPECT_NE(summary.find("\"mean_nis\": null,"), std::string::npos) << summary;
  EXPECT_EQ(summary.find("nan"), std::string::npos) << summary;
}

TEST(Cli, RunOnMeasurementLevelSimulationWritesEveryOutput) {
  const auto d = tempDir("run");
  const Result r = runCli("run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) +
                          "/scenes/table.xml,motion=handheld,duration=3,seed=4,measurement=1 --imu-rate --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* f : {"trajectory.tum", "states.csv", "imu_rate.csv", "updates.csv", "frames.csv", "tags.yaml", "summary.json"})
    EXPECT_TRUE(fs::exists(d / f)) << f;
  // 3 s at 20 Hz: one TUM row per frame after start-up (header line excluded)
  std::ifstream tum(d / "trajectory.tum");
  int rows = 0;
  for (std::string line; std::getline(tum, line);) rows += (!line.empty() && line[0] != '#');
  EXPECT_GE(rows, 55);
  EXPECT_LE(rows, 60);
  EXPECT_NE(r.output.find("position RMSE"), std::string::npos) << r.output;
}

// One exit-code contract: 0 success, 2 bad input (command-line errors included), 3 runtime failure.
TEST(Cli, CommandLineErrorsExitTwo) {
  Result r = runCli("smooth --help");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("unknown command `smooth`"), std::string::npos) << r.output;
  r = runCli("run --no-such-option x");
  EXPECT_EQ(r.code, 2) << r.output;
  r = runCli("run");  // the source is required
  EXPECT_EQ(r.code, 2) << r.output;
  r = runCli("simulate --duration abc");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_EQ(runCli("--help").code, 0);
  EXPECT_EQ(runCli("run --help").code, 0);
}

// A config with a key given twice, or a misspelt section, is refused with its line (yaml-cpp would keep the first
// value of a duplicate and ignore an unknown section).
TEST(Cli, DuplicateKeysAndUnknownSectionsAreRefused) {
  const auto d = tempDir("dup");
  const auto cfg = (d / "c.yaml").string();
  const std::string src = "run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml,duration=1,measurement=1 --config " + cfg;
  std::ofstream(cfg) << "filter:\n  update:\n    chi2_threshold: 30\n    chi2_threshold: 40\n";
  Result r = runCli(src);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("c.yaml:4"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("chi2_threshold"), std::string::npos) << r.output;
  std::ofstream(cfg) << "filter:\n  update:\n    chi2_threshold: 30\ndetecter:\n  threads: 2\n";
  r = runCli(src);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("c.yaml:4"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("detecter"), std::string::npos) << r.output;
}

// `run --out` into an earlier run's folder needs --force, which removes the earlier outputs (an imu_rate.csv of a
// run with --imu-rate does not survive a run without it).
TEST(Cli, RunOutNeedsForceOverAnEarlierRun) {
  const auto d = tempDir("force");
  const std::string src = "run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) +
                          "/scenes/table.xml,motion=handheld,duration=2,seed=2,measurement=1 --no-eval --out " + d.string();
  ASSERT_EQ(runCli(src + " --imu-rate").code, 0);
  ASSERT_TRUE(fs::exists(d / "imu_rate.csv"));
  Result r = runCli(src);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("--force"), std::string::npos) << r.output;
  r = runCli(src + " --force");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_FALSE(fs::exists(d / "imu_rate.csv"));
  EXPECT_TRUE(fs::exists(d / "summary.json"));
}

// SIGINT mid-run: exit 3, every CSV row complete, summary.json valid and marked incomplete.
TEST(Cli, InterruptedRunLeavesMarkedOutputs) {
  const auto base = tempDir("sigint"), d = base / "E";
  const std::string cmd = std::string(TAGVIO_BINARY) + " run sim:scene=" + std::string(TAGVIO_SOURCE_DIR) +
                          "/scenes/table.xml,motion=handheld,duration=600,seed=3,measurement=1 --no-eval --out " +
                          d.string() + " > " + (base / "log.txt").string() + " 2>&1";
  // the shell's exec replaces it by tagvio, so the pid is tagvio's
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  // wait until the run has written some rows, then interrupt it
  for (int i = 0; i < 200 && !(fs::exists(d / "states.csv") && fs::file_size(d / "states.csv") > 100000); ++i)
    usleep(50000);
  kill(pid, SIGINT);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  std::ifstream log(base / "log.txt");
  const std::string out((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_EQ(WEXITSTATUS(status), 3) << out;
  EXPECT_NE(out.find("interrupted"), std::string::npos) << out;
  std::ifstream sj(d / "summary.json");
  const std::string summary((std::istreambuf_iterator<char>(sj)), std::istreambuf_iterator<char>());
  EXPECT_NE(summary.find("\"complete\": false"), std::string::npos) << summary;
  EXPECT_NE(summary.find("\"end\": \"interrupted\""), std::string::npos) << summary;
  ASSERT_FALSE(summary.empty());
  EXPECT_EQ(summary.back(), '\n');
  std::ifstream st(d / "states.csv");
  std::string line;
  size_t columns = 0, rows = 0;
  while (std::getline(st, line)) {
    if (line.empty() || line[0] == '#') continue;
    const size_t c = static_cast<size_t>(std::count(line.begin(), line.end(), ',')) + 1;
    if (columns == 0) columns = c;
    EXPECT_EQ(c, columns) << "row " << rows;
    ++rows;
  }
  EXPECT_EQ(columns, 68u);
  EXPECT_GT(rows, 100u);
  EXPECT_LT(rows, 600u * 20u);  // it did stop early
}

// Values out of any sensible range are refused before anything is computed or allocated (exit 2, naming the key).
TEST(Cli, ImpossibleValuesExitTwoBeforeAnyWork) {
  const std::string scene = "sim:scene=" + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml,measurement=1";
  Result r = runCli("run " + scene + ",duration=1,seed=-1");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("seed"), std::string::npos) << r.output;
  r = runCli("run " + scene + ",duration=1e7");  // refused at once, not after minutes of precomputation
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("duration"), std::string::npos) << r.output;
  const auto d = tempDir("range");
  const auto cfg = (d / "c.yaml").string();
  std::ofstream(cfg) << "filter:\n  tags:\n    default_size: .inf\n";
  r = runCli("run " + scene + ",duration=1 --config " + cfg);
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("c.yaml:3"), std::string::npos) << r.output;
  // an --out below a file: bad input for both commands that write folders
  std::ofstream(d / "file") << "x";
  EXPECT_EQ(runCli("run " + scene + ",duration=1 --out " + (d / "file" / "E").string()).code, 2);
  EXPECT_EQ(runCli("simulate --scene " + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml --duration 1 --out " +
                   (d / "file" / "D").string()).code, 2);
}

// the Monte Carlo's plot is written before the command returns, `--no-plot` writes none, and a study that fails
// writes no plot
TEST(Cli, MonteCarloWritesItsPlotBeforeItReturns) {
  const fs::path d = tempDir("mc_plot");
  const std::string scene = std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml";  // ctest runs in the build folder
  const Result r = runCli("montecarlo --runs 2 --duration 2 --scene " + scene + " --out " + (d / "M").string());
  EXPECT_TRUE(r.code == 0 || r.code == 1) << r.output;  // 1: the target missed by so short a study
  ASSERT_TRUE(fs::exists(d / "M" / "anees.png")) << r.output;
  EXPECT_FALSE(cv::imread((d / "M" / "anees.png").string()).empty());
  const Result quiet =
      runCli("montecarlo --runs 2 --duration 2 --no-plot --scene " + scene + " --out " + (d / "Q").string());
  EXPECT_TRUE(quiet.code == 0 || quiet.code == 1) << quiet.output;
  EXPECT_TRUE(fs::exists(d / "Q" / "anees.csv"));
  EXPECT_FALSE(fs::exists(d / "Q" / "anees.png"));
  const Result bad = runCli("montecarlo --runs 2 --duration 2 --scene scenes/nonexistent.xml --out " +
                            (d / "B").string());
  EXPECT_EQ(bad.code, 2) << bad.output;
  EXPECT_FALSE(fs::exists(d / "B" / "anees.png"));
  fs::remove_all(d);
}
