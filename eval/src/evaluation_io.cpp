#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>

#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/eval/evaluation.hpp"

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
    t.family = row.fields[1];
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
  // a value the comparison does not have (no velocity in the truth, NEES after an alignment): n/a
  const auto f = [](double v, const char* fmt) {
    if (!std::isfinite(v)) return std::string("n/a");
    char b[64];
    std::snprintf(b, sizeof b, fmt, v);
    return std::string(b);
  };
  std::snprintf(buf, sizeof buf,
                "  compared states        %d\n"
                "  position RMSE          %.2f mm   (max %.2f mm)\n"
                "  orientation RMSE       %.3f deg\n"
                "  velocity RMSE          %s cm/s\n"
                "  body-rate RMSE         %s rad/s\n"
                "  mean NEES pose/pos/rot/vel  %s / %s / %s / %s   (d = 6 / 3 / 3 / 3)\n",
                m.n, m.ate_pos_rmse * 1e3, m.pos_max * 1e3, m.ate_rot_rmse_deg, f(m.vel_rmse * 1e2, "%.2f").c_str(),
                f(m.rate_rmse, "%.4f").c_str(), f(m.mean_nees_pose, "%.2f").c_str(), f(m.mean_nees_pos, "%.2f").c_str(),
                f(m.mean_nees_rot, "%.2f").c_str(), f(m.mean_nees_vel, "%.2f").c_str());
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

namespace tagvio::eval {
namespace {

std::string num(double v) {
  if (!std::isfinite(v)) return "null";
  char b[40];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

// ZYX Euler angles (roll, pitch, yaw) of a rotation [rad]
Vec3 rpy(const Mat3& R) {
  return Vec3(std::atan2(R(2, 1), R(2, 2)), std::asin(std::max(-1.0, std::min(1.0, -R(2, 0)))),
              std::atan2(R(1, 0), R(0, 0)));
}

}  // namespace

void writeMetricsJson(const Metrics& m, const std::string& path, const std::string& extra) {
  OutFile f(path);
  std::fprintf(f.f, "{\n");
  if (!extra.empty()) std::fprintf(f.f, "  %s,\n", extra.c_str());
  std::fprintf(f.f,
               "  \"states_compared\": %d,\n  \"ate_position_rmse_m\": %s,\n  \"ate_rotation_rmse_deg\": %s,\n"
               "  \"position_max_m\": %s,\n  \"velocity_rmse_mps\": %s,\n  \"body_rate_rmse_radps\": %s,\n"
               "  \"mean_nees\": {\"pose\": %s, \"position\": %s, \"orientation\": %s, \"velocity\": %s},\n",
               m.n, num(m.ate_pos_rmse).c_str(), num(m.ate_rot_rmse_deg).c_str(), num(m.pos_max).c_str(),
               num(m.vel_rmse).c_str(), num(m.rate_rmse).c_str(), num(m.mean_nees_pose).c_str(),
               num(m.mean_nees_pos).c_str(), num(m.mean_nees_rot).c_str(), num(m.mean_nees_vel).c_str());
  std::fprintf(f.f, "  \"rpe\": [");
  bool first = true;
  for (const auto& [d, e] : m.rpe_pos_rmse) {
    const auto r = m.rpe_rot_rmse_deg.find(d);
    std::fprintf(f.f, "%s\n    {\"distance_m\": %s, \"position_rmse_m\": %s, \"rotation_rmse_deg\": %s}",
                 first ? "" : ",", num(d).c_str(), num(e).c_str(),
                 num(r == m.rpe_rot_rmse_deg.end() ? NAN : r->second).c_str());
    first = false;
  }
  std::fprintf(f.f, "\n  ],\n  \"tags\": {\"distance_rmse_m\": %s, \"distance_max_m\": %s, \"rotation_rmse_deg\": %s, "
               "\"rotation_max_deg\": %s,\n    \"per_tag\": [",
               num(m.tag_distance_rmse).c_str(), num(m.tag_distance_max).c_str(), num(m.tag_rotation_rmse_deg).c_str(),
               num(m.tag_rotation_max_deg).c_str());
  first = true;
  for (const auto& t : m.tags) {
    std::fprintf(f.f, "%s\n      {\"id\": %d, \"position_error_m\": %s, \"rotation_error_deg\": %s, \"nees\": %s}",
                 first ? "" : ",", t.id, num(t.e.head<3>().norm()).c_str(),
                 num(t.e.tail<3>().norm() * 180.0 / M_PI).c_str(), num(t.nees).c_str());
    first = false;
  }
  std::fprintf(f.f, "\n    ],\n    \"pairs\": [");
  first = true;
  for (const auto& p : m.tag_pairs) {
    std::fprintf(f.f, "%s\n      {\"a\": %d, \"b\": %d, \"distance_gt_m\": %s, \"distance_error_m\": %s, "
                 "\"rotation_error_deg\": %s}",
                 first ? "" : ",", p.a, p.b, num(p.distance_gt).c_str(), num(p.distance_error).c_str(),
                 num(p.rotation_error_deg).c_str());
    first = false;
  }
  std::fprintf(f.f, "\n    ]\n  }\n}\n");
  f.close();
}

void writeErrorTable(const Metrics& m, const std::vector<GtState>& gt_ref, const std::string& path) {
  OutFile f(path);
  std::fprintf(f.f, "#t_s,gt_px,gt_py,gt_pz,e_px,e_py,e_pz,s_px,s_py,s_pz,gt_roll,gt_pitch,gt_yaw,est_roll,est_pitch,"
               "est_yaw,e_rx,e_ry,e_rz,s_rx,s_ry,s_rz,gt_vx,gt_vy,gt_vz,e_vx,e_vy,e_vz,s_vx,s_vy,s_vz,gt_wx,gt_wy,"
               "gt_wz,e_wx,e_wy,e_wz,nees_pose,nees_pos,nees_rot,nees_vel\n");
  for (const ErrorRow& r : m.rows) {
    const auto g = interpolate(gt_ref, r.t_ns);
    if (!g) continue;
    const Mat3 R_gt = g->T_world_imu.R();
    const Mat3 R_est = R_gt * expSO3(r.e_theta).transpose();  // R_gt = R_est Exp(e)
    const Vec3 a = rpy(R_gt), b = rpy(R_est);
    std::fprintf(f.f, "%.9f", r.t_ns * 1e-9);
    auto put3 = [&](const Vec3& v) { std::fprintf(f.f, ",%.9g,%.9g,%.9g", v.x(), v.y(), v.z()); };
    put3(g->T_world_imu.p);
    put3(r.e_p);
    put3(r.sigma_p);
    put3(a);
    put3(b);
    put3(r.e_theta);
    put3(r.sigma_theta);
    put3(g->v_world);
    put3(r.e_v);
    put3(r.sigma_v);
    put3(g->omega_imu);
    put3(r.e_w);
    std::fprintf(f.f, ",%.9g,%.9g,%.9g,%.9g\n", r.nees_pose, r.nees_pos, r.nees_rot, r.nees_vel);
  }
  f.close();
}

void writeTagTables(const Metrics& m, const std::string& tags_path, const std::string& pairs_path) {
  {
    OutFile f(tags_path);
    std::fprintf(f.f, "#id,e_px,e_py,e_pz,e_rx,e_ry,e_rz,nees\n");
    for (const auto& t : m.tags)
      std::fprintf(f.f, "%d,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g\n", t.id, t.e[0], t.e[1], t.e[2], t.e[3], t.e[4], t.e[5],
                   t.nees);
    f.close();
  }
  OutFile f(pairs_path);
  std::fprintf(f.f, "#a,b,distance_gt,distance_error,rotation_error_deg\n");
  for (const auto& p : m.tag_pairs)
    std::fprintf(f.f, "%d,%d,%.9g,%.9g,%.9g\n", p.a, p.b, p.distance_gt, p.distance_error, p.rotation_error_deg);
  f.close();
}

}  // namespace tagvio::eval

namespace tagvio::eval {

long writeTagPairsOverTime(const std::string& path, const std::vector<TagPose>& gt_world, int ref_id,
                           const std::string& out_csv) {
  std::map<int, Pose> gt;
  for (const auto& t : gt_world) gt[t.id] = t.T;
  if (!gt.count(ref_id)) throw InputError("reference tag " + std::to_string(ref_id) + " is not in the ground truth");
  const Pose T_ref_world = gt[ref_id].inverse();
  CsvReader rd(path, 11);
  OutFile out(out_csv);
  std::FILE* f = out.f;
  std::fprintf(f, "#t_ns,a,b,distance_gt,distance_error,rotation_error_deg\n");
  long rows = 0;
  // one frame's tags at a time; the reference tag is the identity in every frame
  auto flush = [&](int64_t t, std::map<int, Pose>& est) {
    est[ref_id] = Pose();
    for (auto a = est.begin(); a != est.end(); ++a) {
      if (!gt.count(a->first)) continue;
      for (auto b = std::next(a); b != est.end(); ++b) {
        if (!gt.count(b->first)) continue;
        const Pose ga = T_ref_world * gt[a->first], gb = T_ref_world * gt[b->first];
        const double d_gt = (ga.p - gb.p).norm();
        const double d_err = (a->second.p - b->second.p).norm() - d_gt;
        const Quat rel_est = a->second.q.conjugate() * b->second.q;
        const Quat rel_gt = ga.q.conjugate() * gb.q;
        const double r_err = logQuat(rel_est.conjugate() * rel_gt).norm() * 180.0 / M_PI;
        std::fprintf(f, "%lld,%d,%d,%.9f,%.9g,%.9g\n", static_cast<long long>(t), a->first, b->first, d_gt, d_err, r_err);
        ++rows;
      }
    }
    est.clear();
  };
  std::map<int, Pose> frame;
  int64_t t_frame = INT64_MIN;
  CsvRow row;
  while (rd.next(row)) {
    const int64_t t = rd.integer(row, 0, "t_ns");
    if (t < t_frame) rd.fail(row, "timestamps not increasing");
    if (t != t_frame && !frame.empty()) flush(t_frame, frame);
    t_frame = t;
    auto n = [&](int c) { return rd.number(row, c); };
    frame[static_cast<int>(rd.integer(row, 1, "id"))] = Pose(Quat(n(5), n(6), n(7), n(8)), Vec3(n(2), n(3), n(4)));
  }
  if (!frame.empty()) flush(t_frame, frame);
  out.close();
  return rows;
}

}  // namespace tagvio::eval
