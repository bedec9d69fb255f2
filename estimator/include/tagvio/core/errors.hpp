#pragma once
/// @file errors.hpp
/// Typed exceptions. The libraries throw; only a tool's main() maps them to a message and an exit code.
#include <stdexcept>
#include <string>

namespace tagvio {

/// Bad user input: a file that is missing or malformed. The message names the file and, when known, the line.
class InputError : public std::runtime_error {
 public:
  explicit InputError(const std::string& what) : std::runtime_error(what) {}
  InputError(const std::string& file, long line, const std::string& what)
      : std::runtime_error(file + (line > 0 ? ":" + std::to_string(line) : std::string()) + ": " + what) {}
};

/// A configuration value that is out of range or unknown (e.g. an unknown tag family).
class ConfigError : public std::runtime_error {
 public:
  explicit ConfigError(const std::string& what) : std::runtime_error(what) {}
};

/// A failure of an external library (MuJoCo, OSMesa, AprilTag) or an internal invariant.
class RuntimeFailure : public std::runtime_error {
 public:
  explicit RuntimeFailure(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace tagvio
