// tagvio: fiducial visual-inertial state estimation and its simulation harness.
#include <iostream>
#include <string>

#include "commands.hpp"
#include "tagvio/core/errors.hpp"

int main(int argc, char** argv) {
  CLI::App app{"tagvio — AprilTag visual-inertial state estimator and MuJoCo simulation harness"};
  app.require_subcommand(1);
  tagvio::cli::Action action;
  tagvio::cli::addSimulateCommand(app, action);
  tagvio::cli::addTagsCommand(app, action);
  tagvio::cli::addRunCommand(app, action);
  tagvio::cli::addEvalCommand(app, action);
  tagvio::cli::addMonteCarloCommand(app, action);
  tagvio::cli::addValidateCommand(app, action);
  tagvio::cli::addDetectCommand(app, action);
  tagvio::cli::addRefineCommand(app, action);
  tagvio::cli::addCalibrateCommand(app, action);
  // a first word that is not an option must be a command (CLI11 would print the main help for `tagvio smooth
  // --help` and exit 0)
  if (argc > 1 && argv[1][0] != '-') {
    const std::string cmd = argv[1];
    std::string known;
    bool found = false;
    for (const CLI::App* sub : app.get_subcommands({})) {
      known += (known.empty() ? "" : ", ") + sub->get_name();
      found = found || sub->get_name() == cmd;
    }
    if (!found) {
      std::cerr << "tagvio: error: unknown command `" << cmd << "` (commands: " << known << "; tagvio --help)\n";
      return 2;
    }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version exit 0; every parse error is bad input: exit 2 (CLI11's own codes are 100+)
    return app.exit(e) == 0 ? 0 : 2;
  }
  // map library exceptions to a message and an exit code: 2 bad input/config, 3 runtime failure
  try {
    return action ? action() : 0;
  } catch (const tagvio::InputError& e) {
    std::cerr << "tagvio: error: " << e.what() << "\n";
    return 2;
  } catch (const tagvio::ConfigError& e) {
    std::cerr << "tagvio: configuration error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "tagvio: failure: " << e.what() << "\n";
    return 3;
  }
}
