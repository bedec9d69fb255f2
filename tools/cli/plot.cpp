#include "plot.hpp"

#include <array>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "tagvio/core/errors.hpp"

namespace tagvio::cli {
namespace fs = std::filesystem;

std::string findToolScript(const std::string& name) {
  std::vector<fs::path> cands = {fs::path("tools") / name};
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec)
    for (fs::path d = exe.parent_path(); !d.empty() && d != d.root_path(); d = d.parent_path())
      cands.push_back(d / "tools" / name);
  for (const auto& c : cands)
    if (fs::exists(c)) return c.string();
  return {};
}

void runPlotScript(const std::string& script, const std::vector<std::string>& args) {
  const std::string path = findToolScript(script);
  if (path.empty()) {
    std::cerr << "tagvio: tools/" << script << " not found; no plots\n";
    return;
  }
  // each argument single-quoted for the shell, its own single quotes as '\''
  auto quoted = [](const std::string& a) {
    std::string q = "'";
    for (char ch : a) q += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
    return q + "'";
  };
  std::string cmd = "/usr/bin/python3 " + quoted(path);
  for (const auto& a : args) cmd += " " + quoted(a);
  cmd += " 2>&1";
  std::string output;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) throw RuntimeFailure("cannot run " + path);
  std::array<char, 4096> buf{};
  while (std::fgets(buf.data(), static_cast<int>(buf.size()), p)) output += buf.data();
  const int status = ::pclose(p);
  if (status == 0) {
    std::cerr << output;
    return;
  }
  std::string last = output;
  while (!last.empty() && last.back() == '\n') last.pop_back();
  if (const auto nl = last.rfind('\n'); nl != std::string::npos) last = last.substr(nl + 1);
  std::cerr << output;
  throw RuntimeFailure("plotting failed (" + path + "): " + (last.empty() ? "exit status " + std::to_string(status) : last));
}

}  // namespace tagvio::cli
