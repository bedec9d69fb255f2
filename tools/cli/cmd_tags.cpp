#include "commands.hpp"
#include <iostream>
namespace tagvio::cli {
void addTagsCommand(CLI::App& app, Action& action) {
  auto* sub = app.add_subcommand("tags", "Print a tag sheet image (not yet implemented)");
  sub->callback([&action] { action = [] { std::cerr << "tagvio tags: not implemented yet\n"; return 3; }; });
}
}  // namespace tagvio::cli
