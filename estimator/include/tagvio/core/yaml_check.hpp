#pragma once
// Checks every YAML file tagvio reads goes through (yaml-cpp accepts what a user cannot have meant).
#include <string>

#include <yaml-cpp/yaml.h>

namespace tagvio {

/// Throws InputError(file, line) at the second occurrence of a key in any map of the document: yaml-cpp keeps both
/// and a lookup returns the first, so `sigma_px: 1` followed by `sigma_px: 0.1` would silently mean 1.
void rejectDuplicateKeys(const YAML::Node& root, const std::string& file);

}  // namespace tagvio
