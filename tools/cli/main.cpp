// tagvio: fiducial visual-inertial state estimation and its simulation harness.
#include <iostream>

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
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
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
