// Seeded mutation fuzzing of the filter configuration parser (tests/common/mutator.hpp), seeded with the shipped
// config/vi_sensor.yaml: every mutated file parses or is refused with InputError / ConfigError.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "mutator.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/filter/filter_config.hpp"

using namespace tagvio;

TEST(Fuzz, FilterConfig) {
  std::ifstream in(std::string(TAGVIO_SOURCE_DIR) + "/config/vi_sensor.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string seed_text = ss.str();
  ASSERT_FALSE(seed_text.empty());
  ASSERT_NO_THROW(parseFilterConfig(seed_text, "vi_sensor.yaml"));
  test::Mutator m(7);
  constexpr int kCases = 1500;
  int refused = 0;
  for (int i = 0; i < kCases; ++i) {
    const std::string text = m.mutate(seed_text);
    try {
      parseFilterConfig(text, "vi_sensor.yaml");
    } catch (const InputError&) {
      ++refused;
    } catch (const ConfigError&) {
      ++refused;
    } catch (const std::exception& e) {
      ADD_FAILURE() << "case " << i << ": " << typeid(e).name() << ": " << e.what() << "\n--- input:\n" << text;
      return;
    }
  }
  std::printf("[ fuzz ] vi_sensor.yaml: %d cases, %d refused with a message, %d parsed\n", kCases, refused,
              kCases - refused);
  EXPECT_GT(refused, kCases / 10);
}
