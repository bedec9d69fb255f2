// Seeded mutation fuzzing of the file readers (tests/common/mutator.hpp): the IMU CSV, the EuRoC sensor.yaml pair,
// a corner-CSV folder and the tag map. Every mutated input parses or is refused with InputError / ConfigError.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>

#include <unistd.h>

#include "mutator.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/tag_map.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/io/sources.hpp"

namespace fs = std::filesystem;
using namespace tagvio;

namespace {

const fs::path kCorpus = fs::path(TAGVIO_SOURCE_DIR) / "tests" / "fuzz" / "corpus";
constexpr int kCases = 1500;  // per reader

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void put(const fs::path& p, const std::string& text) { std::ofstream(p, std::ios::binary) << text; }

// kCases mutations of the corpus file `name`, written to `target` before each call of `read`
void fuzz(const std::string& name, const fs::path& target, const std::function<void()>& read, uint64_t seed) {
  const std::string seed_text = slurp(kCorpus / name);
  ASSERT_FALSE(seed_text.empty()) << kCorpus / name;
  put(target, seed_text);
  ASSERT_NO_THROW(read()) << "the unmutated corpus file " << name << " must parse";
  test::Mutator m(seed);
  int refused = 0;
  for (int i = 0; i < kCases; ++i) {
    const std::string text = m.mutate(seed_text);
    put(target, text);
    try {
      read();
    } catch (const InputError&) {
      ++refused;
    } catch (const ConfigError&) {
      ++refused;
    } catch (const std::exception& e) {
      ADD_FAILURE() << name << " case " << i << ": " << typeid(e).name() << ": " << e.what() << "\n--- input:\n"
                    << text;
      return;
    }
  }
  std::printf("[ fuzz ] %s: %d cases, %d refused with a message, %d parsed\n", name.c_str(), kCases, refused,
              kCases - refused);
  EXPECT_GT(refused, kCases / 10) << "the mutations should break most inputs";
}

struct Scratch {
  fs::path dir;
  Scratch() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir = fs::temp_directory_path() / ("tagvio_fuzz_" + std::string(info->name()) + "_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir / "cam0");
  }
  ~Scratch() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

}  // namespace

TEST(Fuzz, ImuCsv) {
  Scratch s;
  fuzz("imu0.csv", s.dir / "imu0.csv", [&] { readImuCsv((s.dir / "imu0.csv").string()); }, 1);
}

TEST(Fuzz, EurocSensorYaml) {
  Scratch s;
  const fs::path cam = s.dir / "cam0_sensor.yaml", imu = s.dir / "imu0_sensor.yaml";
  put(imu, slurp(kCorpus / "imu0_sensor.yaml"));
  fuzz("cam0_sensor.yaml", cam, [&] { readEurocCalibration(cam.string(), imu.string()); }, 2);
  put(cam, slurp(kCorpus / "cam0_sensor.yaml"));
  fuzz("imu0_sensor.yaml", imu, [&] { readEurocCalibration(cam.string(), imu.string()); }, 3);
}

TEST(Fuzz, CornerCsvFolder) {
  Scratch s;
  for (const char* f : {"cam0_sensor.yaml", "imu0_sensor.yaml", "imu0.csv"}) put(s.dir / f, slurp(kCorpus / f));
  auto open = [&] {
    CornerCsvSource src(s.dir.string());
    while (src.next()) {
    }
  };
  fuzz("25000000.csv", s.dir / "cam0" / "25000000.csv", open, 4);
  put(s.dir / "cam0" / "25000000.csv", slurp(kCorpus / "25000000.csv"));
  fuzz("imu0.csv", s.dir / "imu0.csv", open, 5);
}

TEST(Fuzz, TagMap) {
  Scratch s;
  fuzz("tags.yaml", s.dir / "tags.yaml", [&] { loadTagMap((s.dir / "tags.yaml").string()); }, 6);
}
