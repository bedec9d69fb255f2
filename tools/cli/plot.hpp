#pragma once
/// @file plot.hpp
/// The plot scripts of tools/ (matplotlib), run with Debian's python (/usr/bin/python3, which has matplotlib and
/// numpy), not whatever python3 is first on PATH.
#include <string>
#include <vector>

namespace tagvio::cli {

/// tools/<name> from the current folder or above the tagvio executable; empty if not found.
std::string findToolScript(const std::string& name);

/// Run tools/<script> with `args`. A missing script is a note on stderr (no plots); a script that fails (e.g. a
/// full disk) is a RuntimeFailure naming it and quoting its last line of output, which goes to stderr in full.
void runPlotScript(const std::string& script, const std::vector<std::string>& args);

/// A plot script started before its data exists, so that python and matplotlib load (about 0.4 s) while the caller
/// works, not after it: plot() hands the script its arguments (one per line on its stdin; the script takes
/// `--args-on-stdin`) and waits for it. Destroyed without plot(), the script gets no arguments and exits. The script's
/// output goes to stderr. A missing script is a note on stderr and plot() does nothing.
class PendingPlot {
 public:
  explicit PendingPlot(const std::string& script);
  ~PendingPlot();
  PendingPlot(const PendingPlot&) = delete;
  PendingPlot& operator=(const PendingPlot&) = delete;
  /// Throws RuntimeFailure naming the script when it fails or has died.
  void plot(const std::vector<std::string>& args);

 private:
  std::string path_;
  int fd_ = -1;     ///< our end of the socket that is the script's stdin
  int pid_ = -1;
  int wait();       ///< reap the script: its exit status
};

}  // namespace tagvio::cli
