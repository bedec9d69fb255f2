#include "plot.hpp"

#include <array>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <cerrno>
#include <cstring>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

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

PendingPlot::PendingPlot(const std::string& script) : path_(findToolScript(script)) {
  if (path_.empty()) {
    std::cerr << "tagvio: tools/" << script << " not found; no plots\n";
    return;
  }
  // a socket, not a pipe: a script that died makes send() fail with EPIPE instead of raising SIGPIPE here
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0)
    throw RuntimeFailure(std::string("cannot start ") + path_ + ": " + std::strerror(errno));
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, sv[1], 0);  // its stdin (dup2 clears close-on-exec)
  posix_spawn_file_actions_adddup2(&fa, 2, 1);      // its stdout to our stderr
  std::string python = "/usr/bin/python3", flag = "--args-on-stdin";
  char* argv[] = {python.data(), path_.data(), flag.data(), nullptr};
  pid_t pid = -1;
  const int rc = ::posix_spawn(&pid, python.c_str(), &fa, nullptr, argv, environ);
  posix_spawn_file_actions_destroy(&fa);
  ::close(sv[1]);
  if (rc != 0) {
    ::close(sv[0]);
    throw RuntimeFailure("cannot start " + python + " " + path_ + ": " + std::strerror(rc));
  }
  pid_ = pid;
  fd_ = sv[0];
}

PendingPlot::~PendingPlot() {
  if (fd_ >= 0) ::close(fd_);
  if (pid_ > 0) wait();
}

int PendingPlot::wait() {
  int status = 0;
  while (::waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
  }
  pid_ = -1;
  return status;
}

void PendingPlot::plot(const std::vector<std::string>& args) {
  if (pid_ <= 0) return;
  std::string text;
  for (std::string a : args) {
    for (char& ch : a)
      if (ch == '\n') ch = ' ';  // one argument per line
    text += a + "\n";
  }
  bool sent = true;
  for (size_t done = 0; done < text.size();) {
    const ssize_t n = ::send(fd_, text.data() + done, text.size() - done, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      sent = false;
      break;
    }
    done += static_cast<size_t>(n);
  }
  ::close(fd_);  // end of its arguments
  fd_ = -1;
  const int status = wait();
  if (!sent || !WIFEXITED(status) || WEXITSTATUS(status) != 0)
    throw RuntimeFailure("plotting failed (" + path_ + "): " +
                         (WIFEXITED(status) ? "exit status " + std::to_string(WEXITSTATUS(status))
                                            : std::string("killed by a signal")) +
                         " (its output is above)");
}

}  // namespace tagvio::cli
