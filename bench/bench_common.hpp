#pragma once
// What the benchmark programs share: a console reporter that also keeps each run's real time per iteration and its
// counters, by the benchmark's name without the "/min_time:..." suffix.
#include <benchmark/benchmark.h>

#include <cmath>
#include <map>
#include <string>
#include <vector>

namespace tagvio::bench {

class Collect : public benchmark::ConsoleReporter {
 public:
  struct Result {
    double time = 0.0;                      ///< real time per iteration, in the benchmark's unit
    std::map<std::string, double> counters;
  };
  std::map<std::string, Result> runs;

  void ReportRuns(const std::vector<Run>& rs) override {
    for (const auto& r : rs) {
      if (r.error_occurred) continue;
      const std::string name = r.benchmark_name();
      Result& out = runs[name.substr(0, name.find("/min_time"))];
      out.time = r.GetAdjustedRealTime();
      for (const auto& [k, c] : r.counters) out.counters[k] = c.value;
    }
    ConsoleReporter::ReportRuns(rs);
  }
  /// real time per iteration of `name`, NaN if it did not run
  double time(const std::string& name) const {
    const auto it = runs.find(name);
    return it == runs.end() ? std::nan("") : it->second.time;
  }
};

}  // namespace tagvio::bench
