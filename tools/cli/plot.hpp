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

}  // namespace tagvio::cli
