// anees.png from anees.csv: one panel per quantity group, each ANEES over time with its exact 95 % band.
#include <algorithm>
#include <map>
#include <string>
#include <vector>

#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/chart.hpp"
#include "tagvio/eval/montecarlo.hpp"

namespace tagvio::eval {
namespace {

struct Quantity {
  int dim = 0;
  std::vector<double> t, anees, lo, hi;
};

}  // namespace

void plotAnees(const std::string& anees_csv, const std::string& png, const std::string& title) {
  std::map<std::string, Quantity> rows;
  CsvReader in(anees_csv, 7);
  for (CsvRow r; in.next(r);) {
    Quantity& q = rows[r.fields[0]];
    const int dim = int(in.integer(r, 1, "dim"));
    if (q.dim != 0 && dim != q.dim) in.fail(r, "quantity " + r.fields[0] + " changes its dimension");
    q.dim = dim;
    const double t = in.number(r, 2, "t_s");
    if (!q.t.empty() && t < q.t.back()) in.fail(r, "time goes backwards for " + r.fields[0]);
    q.t.push_back(t);
    q.anees.push_back(in.number(r, 3, "anees"));
    q.lo.push_back(in.number(r, 5, "band_lo"));
    q.hi.push_back(in.number(r, 6, "band_hi"));
  }
  std::vector<std::string> tags;
  for (const auto& [name, q] : rows)
    if (name.rfind("tag", 0) == 0) tags.push_back(name);
  std::sort(tags.begin(), tags.end(), [](const std::string& a, const std::string& b) {
    return a.size() != b.size() ? a.size() < b.size() : a < b;  // tag2 before tag10
  });
  const std::vector<std::pair<std::string, std::vector<std::string>>> groups = {
      {"pose", {"pose"}},
      {"position / orientation", {"position", "orientation"}},
      {"velocity", {"velocity"}},
      {"tag poses (each vs reference tag)", tags},
      {"NIS of tag updates", {"nis"}}};
  std::vector<ChartPanel> panels;
  for (const auto& [name, names] : groups) {
    std::vector<std::string> qs;
    for (const auto& n : names)
      if (rows.count(n) && !rows[n].t.empty()) qs.push_back(n);
    if (qs.empty()) continue;
    ChartPanel p;
    p.title = name;
    const int d = rows[qs[0]].dim;
    p.y_label = name == "NIS of tag updates" ? "ANIS (d=" + std::to_string(d) + ")" : "ANEES (d=" + std::to_string(d) + ")";
    p.reference = d;
    p.has_reference = true;
    double peak = 0.0;
    for (size_t i = 0; i < qs.size(); ++i) {
      const Quantity& q = rows[qs[i]];
      p.lines.push_back({qs.size() <= 6 ? qs[i] : std::string(), q.t, q.anees});
      // the band of this quantity's per-step count; for many tags, the first one's only
      if (i == 0 || qs.size() <= 2) p.bands.push_back({i == 0 ? "95 % band" : "", q.t, q.lo, q.hi});
      for (double a : q.anees) peak = std::max(peak, a);
    }
    if (peak > 20.0 * d) {  // far off the band: a log axis keeps the whole curve visible
      p.log_y = true;
      p.y_min = 0.3 * d;
      p.y_max = 2.0 * peak;
    } else {
      p.y_min = 0.0;
      p.y_max = std::max(3.0 * d, 1.05 * peak);
    }
    panels.push_back(std::move(p));
  }
  if (panels.empty()) throw InputError(anees_csv, 0, "no ANEES rows to plot");
  ChartOptions o;
  o.x_label = "time [s]";
  o.title = title;
  writeChart(panels, o, png);
}

}  // namespace tagvio::eval
