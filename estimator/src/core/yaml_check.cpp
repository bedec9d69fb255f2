#include "tagvio/core/yaml_check.hpp"

#include <map>

#include "tagvio/core/errors.hpp"

namespace tagvio {

void rejectDuplicateKeys(const YAML::Node& node, const std::string& file) {
  if (node.IsMap()) {
    std::map<std::string, long> seen;
    for (const auto& kv : node) {
      const long line = kv.first.Mark().line + 1;
      if (kv.first.IsScalar()) {
        const std::string key = kv.first.Scalar();
        const auto [it, fresh] = seen.emplace(key, line);
        if (!fresh)
          throw InputError(file, line, "key `" + key + "` given twice (first on line " + std::to_string(it->second) +
                                           ")");
      }
      rejectDuplicateKeys(kv.second, file);
    }
  } else if (node.IsSequence()) {
    for (const auto& v : node) rejectDuplicateKeys(v, file);
  }
}

}  // namespace tagvio
