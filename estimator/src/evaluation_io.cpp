#include <cmath>
#include <cstdio>
#include <filesystem>

#include "tagvio/csv.hpp"
#include "tagvio/errors.hpp"
#include "tagvio/evaluation.hpp"

namespace tagvio::eval {

std::vector<GtState> readEurocGroundTruth(const std::string& dir) {
  const std::string path = dir + "/mav0/state_groundtruth_estimate0/data.csv";
  CsvReader rd(path, 17);
  std::vector<GtState> gt;
  CsvRow row;
  while (rd.next(row)) {
    GtState g;
    g.t_ns = rd.integer(row, 0, "timestamp");
    auto n = [&](int c) { return rd.number(row, c); };
    g.T_world_imu = Pose(Quat(n(4), n(5), n(6), n(7)), Vec3(n(1), n(2), n(3)));
    g.v_world = Vec3(n(8), n(9), n(10));
    g.bg = Vec3(n(11), n(12), n(13));
    g.ba = Vec3(n(14), n(15), n(16));
    g.omega_imu = Vec3::Constant(std::nan(""));
    if (!gt.empty() && g.t_ns <= gt.back().t_ns) rd.fail(row, "timestamps not increasing");
    gt.push_back(g);
  }
  // optional tagvio extension: true body rates, same timestamps
  const std::string rates = dir + "/mav0/state_groundtruth_estimate0/body_rates.csv";
  if (std::filesystem::exists(rates)) {
    CsvReader rr(rates);
    size_t i = 0;
    while (rr.next(row)) {
      if (row.fields.size() < 4) rr.fail(row, "expected at least 4 columns");
      const int64_t t = rr.integer(row, 0, "timestamp");
      while (i < gt.size() && gt[i].t_ns < t) ++i;
      if (i < gt.size() && gt[i].t_ns == t) gt[i].omega_imu = Vec3(rr.number(row, 1), rr.number(row, 2), rr.number(row, 3));
    }
  }
  return gt;
}

std::vector<TagPose> readTagsGroundTruth(const std::string& dir) {
  const std::string path = dir + "/mav0/tags_groundtruth/data.csv";
  CsvReader rd(path, 10);
  std::vector<TagPose> tags;
  CsvRow row;
  while (rd.next(row)) {
    TagPose t;
    t.id = static_cast<int>(rd.integer(row, 0, "id"));
    t.size = rd.number(row, 2, "size");
    auto n = [&](int c) { return rd.number(row, c); };
    t.T = Pose(Quat(n(6), n(7), n(8), n(9)), Vec3(n(3), n(4), n(5)));
    tags.push_back(t);
  }
  return tags;
}

std::string formatMetrics(const Metrics& m) {
  char buf[2048];
  std::string s;
  std::snprintf(buf, sizeof buf,
                "  compared states        %d\n"
                "  position RMSE          %.2f mm   (max %.2f mm)\n"
                "  orientation RMSE       %.3f deg\n"
                "  velocity RMSE          %.2f cm/s\n"
                "  body-rate RMSE         %.4f rad/s\n"
                "  mean NEES pose/pos/rot/vel  %.2f / %.2f / %.2f / %.2f   (d = 6 / 3 / 3 / 3)\n",
                m.n, m.ate_pos_rmse * 1e3, m.pos_max * 1e3, m.ate_rot_rmse_deg, m.vel_rmse * 1e2, m.rate_rmse,
                m.mean_nees_pose, m.mean_nees_pos, m.mean_nees_rot, m.mean_nees_vel);
  s += buf;
  for (const auto& [d, v] : m.rpe_pos_rmse) {
    std::snprintf(buf, sizeof buf, "  RPE over %.1f m         %.2f mm, %.3f deg\n", d, v * 1e3, m.rpe_rot_rmse_deg.at(d));
    s += buf;
  }
  if (!m.tag_pairs.empty()) {
    std::snprintf(buf, sizeof buf,
                  "  tag-to-tag distance    RMSE %.3f mm, max %.3f mm  (%zu pairs)\n"
                  "  tag relative rotation  RMSE %.4f deg, max %.4f deg\n",
                  m.tag_distance_rmse * 1e3, m.tag_distance_max * 1e3, m.tag_pairs.size(), m.tag_rotation_rmse_deg,
                  m.tag_rotation_max_deg);
    s += buf;
  }
  return s;
}

}  // namespace tagvio::eval
