#include "tagvio/eval/trajectory_io.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/evaluation.hpp"

namespace tagvio::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct TumRow {
  int64_t t_ns;
  Pose T;
};

std::vector<TumRow> readTum(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, 0, "cannot open the trajectory file");
  std::vector<TumRow> rows;
  long line_no = 0;
  for (std::string line; std::getline(in, line);) {
    ++line_no;
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream ss(line);
    std::vector<std::string> f;
    for (std::string w; ss >> w;) f.push_back(w);
    if (f.size() != 8) throw InputError(path, line_no, "a TUM row has 8 fields (t x y z qx qy qz qw), found " + std::to_string(f.size()));
    double v[8];
    for (int k = 0; k < 8; ++k)
      if (!parseFiniteDouble(f[size_t(k)], v[k])) throw InputError(path, line_no, "'" + f[size_t(k)] + "' is not a finite number");
    const Quat q(v[7], v[4], v[5], v[6]);
    if (std::abs(q.norm() - 1.0) > 1e-3) throw InputError(path, line_no, "the quaternion is not of unit length");
    const int64_t t_ns = std::llround(v[0] * 1e9);
    if (!rows.empty() && t_ns <= rows.back().t_ns) throw InputError(path, line_no, "timestamps not increasing");
    rows.push_back({t_ns, Pose(q.normalized(), Vec3(v[1], v[2], v[3]))});
  }
  if (rows.empty()) throw InputError(path, 0, "no poses in the trajectory file");
  return rows;
}

}  // namespace

std::vector<GtState> readTrajectoryGroundTruth(const std::string& path) {
  namespace fs = std::filesystem;
  if (fs::is_directory(path)) return readEurocGroundTruth(path);
  std::vector<GtState> out;
  if (fs::path(path).extension() == ".csv") {
    CsvReader rd(path);
    CsvRow row;
    while (rd.next(row)) {
      if (row.fields.size() != 8 && row.fields.size() < 17)
        rd.fail(row, "expected 8 columns (timestamp, p xyz, q wxyz) or the 17 of an EuRoC ground truth, found " +
                         std::to_string(row.fields.size()));
      GtState g;
      g.t_ns = rd.integer(row, 0, "timestamp [ns]");
      auto n = [&](int c) { return rd.number(row, c); };
      const Quat q(n(4), n(5), n(6), n(7));
      if (std::abs(q.norm() - 1.0) > 1e-3) rd.fail(row, "the quaternion is not of unit length");
      g.T_world_imu = Pose(q.normalized(), Vec3(n(1), n(2), n(3)));
      g.v_world = row.fields.size() >= 17 ? Vec3(n(8), n(9), n(10)) : Vec3::Constant(kNaN);
      g.bg = row.fields.size() >= 17 ? Vec3(n(11), n(12), n(13)) : Vec3::Constant(kNaN);
      g.ba = row.fields.size() >= 17 ? Vec3(n(14), n(15), n(16)) : Vec3::Constant(kNaN);
      g.omega_imu = Vec3::Constant(kNaN);
      if (!out.empty() && g.t_ns <= out.back().t_ns) rd.fail(row, "timestamps not increasing");
      out.push_back(g);
    }
    if (out.empty()) throw InputError(path, 0, "no poses in the trajectory file");
    return out;
  }
  for (const TumRow& r : readTum(path)) {
    GtState g;
    g.t_ns = r.t_ns;
    g.T_world_imu = r.T;
    g.v_world = g.omega_imu = g.bg = g.ba = Vec3::Constant(kNaN);
    out.push_back(g);
  }
  return out;
}

std::vector<EstState> readTumEstimate(const std::string& path) {
  std::vector<EstState> out;
  for (const TumRow& r : readTum(path)) {
    EstState e;
    e.t_ns = r.t_ns;
    e.T_ref_imu = r.T;
    e.v_ref = e.omega_imu = e.bg = e.ba = Vec3::Constant(kNaN);
    e.P_pose = Mat6::Constant(kNaN);
    e.P_vel = Mat3::Constant(kNaN);
    out.push_back(e);
  }
  return out;
}

}  // namespace tagvio::eval
