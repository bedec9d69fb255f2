#pragma once
/// @file commands.hpp
/// Each subcommand of `tagvio` lives in its own cmd_<name>.cpp and registers itself here.
/// A subcommand sets `action`, which main() runs after parsing; it returns the process exit code.
#include <functional>

#include <CLI/CLI.hpp>

namespace tagvio::cli {

using Action = std::function<int()>;

void addSimulateCommand(CLI::App& app, Action& action);
void addTagsCommand(CLI::App& app, Action& action);
void addRunCommand(CLI::App& app, Action& action);
void addEvalCommand(CLI::App& app, Action& action);
void addMonteCarloCommand(CLI::App& app, Action& action);
void addValidateCommand(CLI::App& app, Action& action);
void addDetectCommand(CLI::App& app, Action& action);
void addRefineCommand(CLI::App& app, Action& action);
void addCalibrateCommand(CLI::App& app, Action& action);

}  // namespace tagvio::cli
