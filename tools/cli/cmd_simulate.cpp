#include "commands.hpp"
// placeholder until the simulator lands: the subcommand exists but refuses to run.
#include <iostream>
namespace tagvio::cli {
void addSimulateCommand(CLI::App& app, Action& action) {
  auto* sub = app.add_subcommand("simulate", "Simulate a scene and write an EuRoC/ASL dataset (not yet implemented)");
  sub->callback([&action] { action = [] { std::cerr << "tagvio simulate: not implemented yet\n"; return 3; }; });
}
}  // namespace tagvio::cli
