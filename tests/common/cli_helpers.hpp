#pragma once
// Running the tagvio program from a test and reading what it wrote: the command line through the shell with its
// output and exit code, a whole file, the numeric rows of a CSV.
#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>

namespace tagvio::test {

struct CliResult {
  int code = -1;            ///< exit code (-1: did not exit normally)
  std::string output;       ///< stdout and stderr
};

/// `tagvio ARGS` (TAGVIO_BINARY) through the shell, capturing stdout+stderr and the exit code.
inline CliResult runCli(const std::string& args) {
  CliResult r;
  FILE* p = popen((std::string(TAGVIO_BINARY) + " " + args + " 2>&1").c_str(), "r");
  if (!p) return r;
  std::array<char, 512> buf{};
  while (fgets(buf.data(), static_cast<int>(buf.size()), p)) r.output += buf.data();
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

/// The whole file (empty if it cannot be read).
inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// The rows of a numeric CSV (states.csv), `#` lines skipped.
inline std::vector<std::vector<double>> csvRows(const std::filesystem::path& p) {
  std::vector<std::vector<double>> out;
  std::ifstream in(p);
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    std::vector<double> r;
    std::stringstream ss(line);
    for (std::string f; std::getline(ss, f, ',');) r.push_back(std::stod(f));
    out.push_back(r);
  }
  return out;
}

}  // namespace tagvio::test
