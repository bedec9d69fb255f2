#include "tagvio/core/progress.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <utility>

namespace tagvio {
namespace {

// seconds as h:mm:ss or m:ss
std::string clockString(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  const long t = static_cast<long>(std::lround(s));
  char buf[32];
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%ld:%02ld", t / 60, t % 60);
  return buf;
}

}  // namespace

ProgressBar::ProgressBar(int64_t total, std::string label, int enabled, double min_interval_s, std::FILE* out)
    : total_(total),
      label_(std::move(label)),
      enabled_(enabled < 0 ? (out != nullptr && ::isatty(::fileno(out)) == 1) : enabled > 0),
      min_interval_s_(min_interval_s),
      out_(out),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

ProgressBar::~ProgressBar() { finish(); }

void ProgressBar::update(int64_t done) {
  done_ = done;
  if (enabled_) draw(false);
}

void ProgressBar::finish() {
  if (finished_) return;
  finished_ = true;
  if (!enabled_) return;
  draw(true);
  std::fputc('\n', out_);
  std::fflush(out_);
}

std::string ProgressBar::format(const std::string& label, int64_t done, int64_t total, double elapsed_s,
                                int width) {
  std::string line = label;
  const double rate = elapsed_s > 0 ? double(done) / elapsed_s : 0.0;
  char buf[128];
  if (total > 0) {
    // bar cells, percentage, counts, rate, remaining time at the mean rate so far
    const double frac = std::clamp(double(done) / double(total), 0.0, 1.0);
    const int full = static_cast<int>(std::floor(frac * width));
    line += " [" + std::string(full, '#') + std::string(width - full, ' ') + "]";
    const double eta = rate > 0 ? double(total - done) / rate : -1.0;
    std::snprintf(buf, sizeof buf, " %5.1f%% %lld/%lld %.1f/s ETA %s", 100.0 * frac,
                  static_cast<long long>(done), static_cast<long long>(total), rate,
                  done >= total ? "0:00" : clockString(eta).c_str());
  } else {
    std::snprintf(buf, sizeof buf, " %lld %.1f/s %s", static_cast<long long>(done), rate,
                  clockString(elapsed_s).c_str());
  }
  return line + buf;
}

void ProgressBar::draw(bool force) {
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_draw_).count();
  if (!force && drawn_ && since < min_interval_s_) return;
  last_draw_ = now;
  drawn_ = true;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  // carriage return and clear-to-end-of-line so shorter lines leave no residue
  std::fprintf(out_, "\r%s\x1b[K", format(label_, done_, total_, elapsed).c_str());
  std::fflush(out_);
}

}  // namespace tagvio
