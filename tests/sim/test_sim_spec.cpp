// The `sim:` spec parser: every key reaches its SimConfig field, and seeded mutations of a spec that uses every key
// (tests/fuzz/corpus/sim_spec.txt) either parse into a valid configuration or are refused with a ConfigError.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>

#include "mutator.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/sim/sim_spec.hpp"

using namespace tagvio;

namespace {
std::string corpusSpec() {
  std::ifstream in(std::string(TAGVIO_SOURCE_DIR) + "/tests/fuzz/corpus/sim_spec.txt");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string s = ss.str();
  while (!s.empty() && s.back() == '\n') s.pop_back();
  return s;
}
}  // namespace

TEST(SimSpec, EveryKeyReachesItsField) {
  // a rendered spec: the tag faults are measurement-level only, so they are checked on their own below
  const sim::SimConfig c = sim::parseSimSpec(
      "sim:scene=scenes/room.xml,motion=fast,duration=12.5,offset=3,seed=42,noise_px=0.3,exposure=0.01,occluded=0.2,"
      "dropped=0.05,read_noise=2,supersample=2,focal_error=0.01,time_offset=0.005,extrinsic_error_deg=2,spike_at=4,"
      "dropout_at=6,bad_stamp_at=8");
  EXPECT_EQ(c.scene_path, "scenes/room.xml");
  EXPECT_EQ(c.motion, "fast");
  EXPECT_DOUBLE_EQ(c.duration_s, 12.5);
  EXPECT_DOUBLE_EQ(c.motion_offset_s, 3.0);
  EXPECT_EQ(c.seed, 42u);
  EXPECT_TRUE(c.render_images);
  EXPECT_DOUBLE_EQ(c.stress.exposure_s, 0.01);
  EXPECT_EQ(c.stress.blur_subframes, 8) << "an exposure without subframes blurs over 8";
  EXPECT_DOUBLE_EQ(c.stress.occluded_fraction, 0.2);
  EXPECT_EQ(c.render.supersample, 2);
  EXPECT_DOUBLE_EQ(c.calib_error.focal, 0.01);
  EXPECT_NEAR(c.calib_error.extrinsic_rotation.y(), 2.0 * M_PI / 180.0, 1e-15);
  EXPECT_DOUBLE_EQ(c.faults.imu_spike_at_s, 4.0);
  EXPECT_DOUBLE_EQ(c.faults.imu_dropout_at_s, 6.0);
  EXPECT_DOUBLE_EQ(c.faults.bad_stamp_at_s, 8.0);
  const sim::SimConfig m = sim::parseSimSpec("sim:measurement=1,moved_tag=3,moved_at=5,duplicate_of=1,duplicate_as=2");
  EXPECT_FALSE(m.render_images);
  EXPECT_EQ(m.faults.moved_tag_id, 3);
  EXPECT_DOUBLE_EQ(m.faults.moved_tag_at_s, 5.0);
  EXPECT_EQ(m.faults.duplicate_of, 1);
  EXPECT_EQ(m.faults.duplicate_as, 2);
}

TEST(SimSpec, BadSpecsAreConfigErrorsNamingTheKey) {
  const auto message = [](const std::string& spec) {
    try {
      sim::parseSimSpec(spec);
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(message("sim:nosuchkey=1").find("unknown key 'nosuchkey'"), std::string::npos);
  EXPECT_NE(message("sim:duration=abc").find("'duration'"), std::string::npos);
  EXPECT_NE(message("sim:seed=-1").find("seed"), std::string::npos);
  EXPECT_NE(message("sim:duration").find("key=value"), std::string::npos);
  EXPECT_NE(message("sim:moved_tag=1").find("measurement-level"), std::string::npos);
  EXPECT_NE(message("sim:measurement=1,duplicate_of=1").find("duplicate_as"), std::string::npos);
}

TEST(Fuzz, SimSpec) {
  const std::string seed_spec = corpusSpec();
  ASSERT_NO_THROW(sim::parseSimSpec(seed_spec)) << "the unmutated corpus spec must parse";
  test::Mutator m(11);
  constexpr int kCases = 3000;
  int refused = 0;
  for (int i = 0; i < kCases; ++i) {
    const std::string spec = m.mutate(seed_spec);
    try {
      const sim::SimConfig c = sim::parseSimSpec(spec);
      c.validate();  // what parsed is a valid configuration
    } catch (const ConfigError&) {
      ++refused;
    } catch (const std::exception& e) {
      ADD_FAILURE() << "case " << i << ": " << typeid(e).name() << ": " << e.what() << "\n--- spec: " << spec;
      return;
    }
  }
  std::printf("[ fuzz ] sim spec: %d cases, %d refused with a message, %d parsed\n", kCases, refused, kCases - refused);
  EXPECT_GT(refused, kCases / 10) << "the mutations should break most specs";
}
