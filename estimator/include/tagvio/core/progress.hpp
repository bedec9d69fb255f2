#pragma once
/// @file progress.hpp
/// A terminal progress bar for long tools (simulate, run): drawn on stderr only when stderr is a TTY,
/// throttled (at most one redraw per `min_interval_s`), with rate and ETA. When stderr is not a terminal
/// (CI logs, pipes, files) it prints nothing at all, so captured output stays clean and deterministic.
/// Not thread-safe: one ProgressBar per loop, updated from one thread.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace tagvio {

class ProgressBar {
 public:
  /// `total` units of work (<= 0: unknown, shows a counter without percentage/ETA); `label` prefixes the bar.
  /// `enabled`: -1 auto (stderr is a TTY), 0 never, 1 always (tests).
  ProgressBar(int64_t total, std::string label, int enabled = -1, double min_interval_s = 0.1,
              std::FILE* out = stderr);
  ~ProgressBar();  ///< finishes the line if anything was drawn
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  /// Set the number of units done so far; redraws if the throttle interval has passed.
  void update(int64_t done);
  /// Draw the final state and end the line (idempotent).
  void finish();
  /// Whether the bar draws anything.
  bool enabled() const { return enabled_; }

  /// The text of one bar line (no carriage return), e.g. "simulate [#####     ]  50.0% 100/200 12.3/s ETA 0:08".
  /// Pure function, exposed for tests. `elapsed_s` since start [s]; `width` bar cells.
  static std::string format(const std::string& label, int64_t done, int64_t total, double elapsed_s,
                            int width = 30);

 private:
  void draw(bool force);
  int64_t total_;
  int64_t done_ = 0;
  std::string label_;
  bool enabled_;
  bool drawn_ = false;
  bool finished_ = false;
  double min_interval_s_;
  std::FILE* out_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
};

}  // namespace tagvio
