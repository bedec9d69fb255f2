// tagvio refine as a user runs it: after `tagvio run` on a measurement-level simulation, the refined map against the
// truth and the filter's, its covariances, localising in it with `tagvio run --map`, and bad inputs.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>


#include "cli_helpers.hpp"
#include "test_paths.hpp"
#include "tagvio/sim/simulator.hpp"
#include "tagvio/core/geometry.hpp"
#include "tagvio/core/tag_map.hpp"

namespace {

namespace fs = std::filesystem;
using tagvio::test::runCli;
using tagvio::test::slurp;

fs::path freshDir(const std::string& name) { return tagvio::test::scratch("refine_" + name); }

// a number after `"key": ` in a JSON text (the first occurrence); NaN if absent
double jsonNumber(const std::string& text, const std::string& key) {
  std::smatch m;
  if (!std::regex_search(text, m, std::regex("\"" + key + "\": ([-0-9.eE+]+)"))) return std::nan("");
  return std::stod(m[1].str());
}

const std::string kSim = "\"sim:scene=" + std::string(TAGVIO_SOURCE_DIR) +
                         "/scenes/aprilgrid.xml,motion=handheld,duration=20,seed=3,measurement=1\"";

TEST(Refine, MapsAsWellAsTheFilterWithConsistentCovariancesAndServesAsAPriorMap) {
  const fs::path d = freshDir("sim");
  const auto run = runCli("run " + kSim + " --no-extrinsic-check --out " + (d / "run").string());
  ASSERT_EQ(run.code, 0) << run.output;
  const auto ref = runCli("refine " + kSim + " --init " + (d / "run").string() + " --out " + (d / "ref").string());
  ASSERT_EQ(ref.code, 0) << ref.output;
  EXPECT_NE(ref.output.find("against the simulation's truth"), std::string::npos) << ref.output;
  const std::string summary = slurp(d / "ref" / "summary.json");
  const double pos = jsonNumber(summary, "tag_pos_rms_m"), pos_filter = jsonNumber(summary, "filter_tag_pos_rms_m");
  const double rot = jsonNumber(summary, "tag_rot_rms_deg"), rot_filter = jsonNumber(summary, "filter_tag_rot_rms_deg");
  const double nees = jsonNumber(summary, "tag_nees");
  // white corners, both consistent: the batch's map error is the filter's up to the share of the views it keeps
  // (keyframes of the frames, an error as 1 / sqrt(views)), with 10 % for the seed; both are in the reference tag's
  // frame, whose rotation only the reference tag's own views fix
  const double views = std::sqrt(jsonNumber(summary, "frames") / jsonNumber(summary, "keyframes"));
  EXPECT_LT(pos, 1.1 * views * pos_filter) << summary;
  EXPECT_LT(rot, 1.1 * views * rot_filter) << summary;
  // the marginals are honest: the mean tag NEES of one run over ~35 tags (6 dof) near 6, far from the filter's
  EXPECT_GT(nees, 3.0) << summary;
  EXPECT_LT(nees, 12.0) << summary;
  // the solve improved its cost, and the corner sigma it measured is the simulation's (measurement=1: 0.5 px)
  EXPECT_LT(jsonNumber(summary, "cost_final"), jsonNumber(summary, "cost_initial"));
  EXPECT_NEAR(jsonNumber(summary, "sigma_px"), 0.5, 0.05) << summary;
  // the map carries positive-definite covariances except for the reference tag
  const tagvio::TagMap map = tagvio::loadTagMap((d / "ref" / "tags.yaml").string());
  ASSERT_GE(map.tags.size(), 30u);
  for (const auto& t : map.tags) {
    if (t.id == map.reference_tag) continue;
    EXPECT_GT(t.covariance.llt().matrixL().determinant(), 0.0) << "tag " << t.id;
    EXPECT_GT(t.times_seen, 0) << "tag " << t.id;
  }
  // every frame of the run has a refined pose
  const std::string tum = slurp(d / "ref" / "trajectory.tum");
  EXPECT_EQ(std::count(tum.begin(), tum.end(), '\n'), tagvio::test::csvRows(d / "run" / "states.csv").size());
  // map once, localise after: the filter in the refined map (its covariances in the state) tracks within 5 mm
  const auto loc = runCli("run " + kSim + " --no-extrinsic-check --map " + (d / "ref" / "tags.yaml").string() +
                          " --out " + (d / "loc").string());
  ASSERT_EQ(loc.code, 0) << loc.output;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(loc.output, m, std::regex("position RMSE +([0-9.]+) mm"))) << loc.output;
  EXPECT_LT(std::stod(m[1].str()), 5.0) << loc.output;
  fs::remove_all(d);
}

// a start the data contradict: one tag turned 90 deg and moved 20 cm, another missing from the map. The first is
// re-seeded from its views, the second seeded and added; the refined map is as good as from a clean start.
TEST(Refine, ReseedsAWrongTagAndAddsAMissingOne) {
  const fs::path d = freshDir("reseed");
  ASSERT_EQ(runCli("run " + kSim + " --no-extrinsic-check --out " + (d / "run").string()).code, 0);
  tagvio::TagMap map = tagvio::loadTagMap((d / "run" / "tags.yaml").string());
  ASSERT_GE(map.tags.size(), 30u);
  int wrong = -1, missing = -1;
  for (size_t i = 0; i < map.tags.size() && (wrong < 0 || missing < 0); ++i) {
    auto& t = map.tags[i];
    if (t.id == map.reference_tag) continue;
    if (wrong < 0) {
      wrong = t.id;
      t.T_ref_tag = t.T_ref_tag * tagvio::Pose(tagvio::expQuat(tagvio::Vec3(M_PI / 2, 0, 0)), tagvio::Vec3(0.2, 0, 0));
    } else {
      missing = t.id;
      map.tags.erase(map.tags.begin() + static_cast<long>(i));
    }
  }
  fs::create_directories(d / "bad");
  fs::copy_file(d / "run" / "states.csv", d / "bad" / "states.csv");
  tagvio::saveTagMap(map, (d / "bad" / "tags.yaml").string());
  const auto ref = runCli("refine " + kSim + " --init " + (d / "bad").string() + " --out " + (d / "ref").string());
  ASSERT_EQ(ref.code, 0) << ref.output;
  const std::string summary = slurp(d / "ref" / "summary.json");
  EXPECT_NE(summary.find("\"tags_reseeded\": [" + std::to_string(wrong)), std::string::npos) << summary;
  EXPECT_NE(summary.find("\"tags_added\": [" + std::to_string(missing) + "]"), std::string::npos) << summary;
  EXPECT_LT(jsonNumber(summary, "tag_pos_rms_m"), 0.003) << summary;
  EXPECT_LT(jsonNumber(summary, "tag_nees"), 12.0) << summary;
  fs::remove_all(d);
}

// the calibration on request: fx, fy handed 1 % too large, and a camera turned 2 deg about its y axis, each
// recovered by the refinement of a run that trusted the calibration
TEST(Refine, EstimatesIntrinsicsAndExtrinsicsOnRequest) {
  const fs::path d = freshDir("calib");
  const std::string sim = kSim.substr(0, kSim.size() - 1);  // without the closing quote
  const std::string focal = sim + ",focal_error=0.01\"", turned = sim + ",extrinsic_error_deg=2\"";
  ASSERT_EQ(runCli("run " + focal + " --no-extrinsic-check --out " + (d / "run1").string()).code, 0);
  auto r = runCli("refine " + focal + " --init " + (d / "run1").string() + " --out " + (d / "ref1").string() +
                  " --estimate-intrinsics");
  ASSERT_EQ(r.code, 0) << r.output;
  std::smatch m;
  const std::string s1 = slurp(d / "ref1" / "summary.json");
  ASSERT_TRUE(std::regex_search(s1, m, std::regex("\"intrinsics\": \\[([-0-9.eE+]+), ([-0-9.eE+]+)"))) << s1;
  const tagvio::CameraModel truth = tagvio::sim::SimConfig::eurocCam0Camera(false);
  EXPECT_NEAR(std::stod(m[1].str()) / truth.fx, 1.0, 0.001) << s1;  // from 1.01
  EXPECT_NEAR(std::stod(m[2].str()) / truth.fy, 1.0, 0.001) << s1;
  ASSERT_EQ(runCli("run " + turned + " --no-extrinsic-check --out " + (d / "run2").string()).code, 0);
  r = runCli("refine " + turned + " --init " + (d / "run2").string() + " --out " + (d / "ref2").string() +
             " --estimate-extrinsics");
  ASSERT_EQ(r.code, 0) << r.output;
  const std::string s2 = slurp(d / "ref2" / "summary.json");
  ASSERT_TRUE(std::regex_search(
      s2, m, std::regex("\"q_wxyz\": \\[([-0-9.eE+]+), ([-0-9.eE+]+), ([-0-9.eE+]+), ([-0-9.eE+]+)\\]")))
      << s2;
  const tagvio::Quat q(std::stod(m[1].str()), std::stod(m[2].str()), std::stod(m[3].str()), std::stod(m[4].str()));
  const double deg = tagvio::boxminus(q.normalized(), tagvio::sim::SimConfig::eurocCam0Extrinsics().q).norm() * 180.0 / M_PI;
  EXPECT_LT(deg, 0.1) << s2;  // from 2 deg
  fs::remove_all(d);
}

TEST(Refine, BadInitialEstimatesNameTheFile) {
  const fs::path d = freshDir("bad");
  auto r = runCli("refine " + kSim + " --init " + (d / "missing").string() + " --out " + (d / "o1").string());
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find((d / "missing").string()), std::string::npos) << r.output;
  fs::create_directories(d / "half");
  { std::ofstream((d / "half" / "states.csv").string()) << "#t_ns\n"; }
  r = runCli("refine " + kSim + " --init " + (d / "half").string() + " --out " + (d / "o2").string());
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("tags.yaml"), std::string::npos) << r.output;
  fs::remove_all(d);
}

}  // namespace
