#pragma once
/// @file mujoco_handles.hpp
/// Owning RAII handles for MuJoCo's C objects, and model loading that throws instead of printing.
#include <memory>
#include <string>

struct mjModel_;
struct mjData_;

namespace tagvio::sim {

struct MjModelDeleter { void operator()(mjModel_* m) const; };
struct MjDataDeleter { void operator()(mjData_* d) const; };
using ModelPtr = std::unique_ptr<mjModel_, MjModelDeleter>;
using DataPtr = std::unique_ptr<mjData_, MjDataDeleter>;

/// Load an MJCF file; throws InputError naming the file and MuJoCo's message.
ModelPtr loadModelFile(const std::string& path);
/// Load MJCF from a string (tests, generated scenes); throws InputError with MuJoCo's message.
ModelPtr loadModelString(const std::string& xml, const std::string& name_for_errors = "<inline MJCF>");
/// Allocate data for a model; throws RuntimeFailure on failure.
DataPtr makeData(const mjModel_* m);

}  // namespace tagvio::sim
