// Scene loading: tag discovery by name, geometry checks, errors that name the file, rig/camera placement.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <string>

#include "test_paths.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/sim/scene.hpp"
#include "tagvio/frontend/tag_family.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

using tagvio::test::scenePath;

// a minimal scene with one tag plane of the given half size and family
std::string oneTagXml(const std::string& tag_name, double half, int texels = 240) {
  return "<mujoco><asset>"
         "<texture name='" + tag_name + "' type='2d' builtin='flat' width='" + std::to_string(texels) +
         "' height='" + std::to_string(texels) + "' rgb1='1 1 1'/>"
         "<material name='" + tag_name + "' texture='" + tag_name + "' texrepeat='1 1'/>"
         "</asset><worldbody>"
         "<geom name='" + tag_name + "' type='plane' size='" + std::to_string(half) + " " + std::to_string(half) +
         " 0.01' material='" + tag_name + "' pos='0.1 0.2 0.3' euler='0.3 0.2 0.1'/>"
         "<body name='rig' mocap='true'><site name='imu' size='0.01'/><camera name='cam0'/></body>"
         "</worldbody></mujoco>";
}

void expectThrowsNaming(const std::function<void()>& f, const std::string& a, const std::string& b) {
  try {
    f();
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(a), std::string::npos) << msg;
    EXPECT_NE(msg.find(b), std::string::npos) << msg;
  }
}

}  // namespace

struct SceneSpec {
  std::string name;
  size_t num_tags;
  std::string family;
  double min_size, max_size;
};

class SceneFiles : public ::testing::TestWithParam<SceneSpec> {};

TEST_P(SceneFiles, LoadsExpectedTags) {
  const SceneSpec& spec = GetParam();
  Scene s = Scene::fromFile(scenePath(spec.name));
  ASSERT_EQ(s.tags().size(), spec.num_tags);
  std::set<int> ids;
  for (const auto& t : s.tags()) {
    EXPECT_EQ(t.family, spec.family);
    EXPECT_GE(t.size, spec.min_size - 1e-12);
    EXPECT_LE(t.size, spec.max_size + 1e-12);
    ids.insert(t.id);
    // corners: a square of side `size` in a plane, counter-clockwise seen from +z of the tag
    const Vec3 c0 = t.corner(0), c1 = t.corner(1), c2 = t.corner(2), c3 = t.corner(3);
    EXPECT_NEAR((c1 - c0).norm(), t.size, 1e-9);
    EXPECT_NEAR((c2 - c1).norm(), t.size, 1e-9);
    EXPECT_NEAR((c3 - c0).norm(), t.size, 1e-9);
    const Vec3 n = (c1 - c0).cross(c3 - c0).normalized();
    EXPECT_NEAR(n.dot(t.T_world_tag.R().col(2)), 1.0, 1e-9);
    // the pose is the geom's world pose in MuJoCo
    const int g = mj_name2id(s.model(), mjOBJ_GEOM,
                             ("tag:" + t.family + ":" + std::to_string(t.id) + ":" +
                              [&] { char b[32]; std::snprintf(b, sizeof b, "%.10g", t.size); return std::string(b); }())
                                 .c_str());
    ASSERT_GE(g, 0);
    EXPECT_NEAR((t.T_world_tag.p - Vec3(s.data()->geom_xpos[3 * g], s.data()->geom_xpos[3 * g + 1],
                                        s.data()->geom_xpos[3 * g + 2])).norm(), 0.0, 1e-12);
  }
  EXPECT_EQ(ids.size(), spec.num_tags) << "ids must be distinct";
  // anchor: centre of the tags, a positive spread and a clamped distance
  const MotionAnchor a = s.anchor(Pose());
  EXPECT_GT(a.spread, 0.0);
  EXPECT_GE(a.distance, 0.4);
  EXPECT_LE(a.distance, 2.0);
}

INSTANTIATE_TEST_SUITE_P(AllScenes, SceneFiles,
                         ::testing::Values(SceneSpec{"table", 3, "tag36h11", 0.16, 0.16},
                                           SceneSpec{"room", 3, "tag36h11", 0.16, 0.16},
                                           SceneSpec{"dense", 24, "tag36h11", 0.08, 0.24},
                                           SceneSpec{"aprilgrid", 36, "aprilgrid", 0.088, 0.088}),
                         [](const auto& info) { return info.param.name; });

TEST(Scene, TableTagsAreFlatAndAligned) {
  Scene s = Scene::fromFile(scenePath("table"));
  for (const auto& t : s.tags()) {
    EXPECT_NEAR(t.T_world_tag.R().col(2).dot(Vec3::UnitZ()), 1.0, 1e-12);
    EXPECT_NEAR(t.T_world_tag.R().col(0).dot(Vec3::UnitX()), 1.0, 1e-12);
  }
}

TEST(Scene, AprilGridLayoutLikeKalibr) {
  // id 0 bottom-left, ids along x then y, pitch = size * (1 + 0.3)
  Scene s = Scene::fromFile(scenePath("aprilgrid"));
  const TagInfo* t0 = s.findTag(0);
  ASSERT_NE(t0, nullptr);
  const double pitch = 0.088 * 1.3;
  for (int id = 0; id < 36; ++id) {
    const TagInfo* t = s.findTag(id);
    ASSERT_NE(t, nullptr) << id;
    const Vec3 d = t0->T_world_tag.inverse() * t->T_world_tag.p;
    EXPECT_NEAR(d.x(), (id % 6) * pitch, 1e-9) << id;
    EXPECT_NEAR(d.y(), (id / 6) * pitch, 1e-9) << id;
    EXPECT_NEAR(d.z(), 0.0, 1e-9) << id;
  }
}

TEST(Scene, TexelsAreWrittenFromTheCodeTables) {
  const std::string n = "tag:tag36h11:7:0.16";
  Scene s = Scene::fromString(oneTagXml(n, 0.1), "inline.xml");
  const mjModel* m = s.model();
  const int tex = mj_name2id(m, mjOBJ_TEXTURE, n.c_str());
  ASSERT_GE(tex, 0);
  const cv::Mat ref = TagFamily("tag36h11").render(7, 24);
  ASSERT_EQ(m->tex_width[tex], ref.cols);
  int mismatches = 0;
  for (int r = 0; r < ref.rows; ++r)
    for (int c = 0; c < ref.cols; ++c)
      mismatches += m->tex_rgb[m->tex_adr[tex] + 3 * (r * ref.cols + c)] != ref.at<uint8_t>(r, c);
  EXPECT_EQ(mismatches, 0);
  // and the placeholder was white: the border ring must be black now
  EXPECT_EQ(m->tex_rgb[m->tex_adr[tex] + 3 * (30 * ref.cols + 30)], 0);
}

TEST(Scene, WrongHalfSizeThrowsNamingFileAndGeom) {
  const std::string n = "tag:tag36h11:3:0.16";
  expectThrowsNaming([&] { Scene::fromString(oneTagXml(n, 0.08), "bad_half.xml"); }, "bad_half.xml", n);
}

TEST(Scene, UnknownFamilyThrowsNamingFile) {
  const std::string n = "tag:tag99h1:3:0.16";
  expectThrowsNaming([&] { Scene::fromString(oneTagXml(n, 0.1), "bad_family.xml"); }, "bad_family.xml", "tag99h1");
}

TEST(Scene, IdOutOfRangeThrows) {
  const std::string n = "tag:tag16h5:30:0.12";  // tag16h5 has 30 ids: 0..29
  expectThrowsNaming([&] { Scene::fromString(oneTagXml(n, 0.08), "bad_id.xml"); }, "bad_id.xml", n);
}

TEST(Scene, TooFewTexelsThrows) {
  const std::string n = "tag:tag36h11:3:0.16";
  expectThrowsNaming([&] { Scene::fromString(oneTagXml(n, 0.1, 100), "coarse.xml"); }, "coarse.xml", "texels");
}

TEST(Scene, BadFileOnDiskNamesTheFile) {
  // a scene file with a wrong half size, written to the build tree
  const std::string path = std::string(::testing::TempDir()) + "/tagvio_bad_scene.xml";
  {
    FILE* f = std::fopen(path.c_str(), "w");
    ASSERT_NE(f, nullptr);
    const std::string xml = oneTagXml("tag:tag36h11:1:0.16", 0.09);
    std::fwrite(xml.data(), 1, xml.size(), f);
    std::fclose(f);
  }
  expectThrowsNaming([&] { Scene::fromFile(path); }, path, "tag:tag36h11:1:0.16");
}

TEST(Scene, MissingRigThrows) {
  const std::string xml = "<mujoco><worldbody><geom type='plane' size='1 1 0.1'/></worldbody></mujoco>";
  expectThrowsNaming([&] { Scene::fromString(xml, "norig.xml"); }, "norig.xml", "rig");
}

TEST(Scene, RigAndCameraPoseFollowExtrinsics) {
  Scene s = Scene::fromString(oneTagXml("tag:tag36h11:0:0.16", 0.1), "inline.xml");
  const Pose T_imu_cam(expQuat(Vec3(0.1, -0.2, 0.3)), Vec3(0.02, -0.06, 0.01));
  const Pose T_world_imu(expQuat(Vec3(-0.4, 0.5, 1.2)), Vec3(1.0, 2.0, 3.0));
  s.setCameraExtrinsics(T_imu_cam);
  s.setRigPose(T_world_imu);
  const mjData* d = s.data();
  const int c = s.cameraId();
  // MuJoCo's camera = tagvio camera * diag(1, -1, -1): x equal, y and z negated
  const Pose T_world_cam = T_world_imu * T_imu_cam;
  Mat3 Rmj;
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) Rmj(r, k) = d->cam_xmat[9 * c + 3 * r + k];
  const Mat3 R = T_world_cam.R();
  EXPECT_NEAR((Rmj.col(0) - R.col(0)).norm(), 0.0, 1e-9);
  EXPECT_NEAR((Rmj.col(1) + R.col(1)).norm(), 0.0, 1e-9);
  EXPECT_NEAR((Rmj.col(2) + R.col(2)).norm(), 0.0, 1e-9);
  EXPECT_NEAR((Vec3(d->cam_xpos[3 * c], d->cam_xpos[3 * c + 1], d->cam_xpos[3 * c + 2]) - T_world_cam.p).norm(), 0.0,
              1e-9);
  EXPECT_NEAR((s.cameraPose().p - T_world_cam.p).norm(), 0.0, 1e-12);
}

// tools/make_scenes.py --aprilgrid-twin: the AprilGrid placed at a given T_world_board; every tag where the board
// frame (origin at tag 0's bottom-left corner, x right, y up, z out) puts it (skipped without Debian's python3)
TEST(Scene, AprilGridTwinPutsTheBoardWhereItIsAsked) {
  const std::string py = "/usr/bin/python3";
  if (!std::filesystem::exists(py)) GTEST_SKIP() << "no " << py;
  const std::string out = (std::filesystem::temp_directory_path() /
                           ("tagvio_twin_scene_" + std::to_string(::getpid()) + ".xml")).string();
  const Quat q = Quat(0.781035, 0.624487, -0.000801, 0.000640).normalized();
  const Vec3 p(-0.33, -0.07, 0.88);
  char pose[256];
  std::snprintf(pose, sizeof pose, "%.9f %.9f %.9f %.12f %.12f %.12f %.12f", p.x(), p.y(), p.z(), q.w(), q.x(), q.y(),
                q.z());
  const std::string base = py + " " + std::string(TAGVIO_SOURCE_DIR) + "/tools/make_scenes.py --aprilgrid-twin " +
                           out + " --board-pose " + pose;
  const std::string cmd = base + " > /dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const Scene s = Scene::fromFile(out);
  ASSERT_EQ(s.tags().size(), 36u);
  const Pose T_world_board(q, p);
  const double size = 0.088, pitch = 0.088 * 1.3;
  for (const TagInfo& t : s.tags()) {
    EXPECT_EQ(t.family, "aprilgrid");
    EXPECT_NEAR(t.size, size, 1e-12);
    const Vec3 centre_board(pitch * (t.id % 6) + size / 2, pitch * (t.id / 6) + size / 2, 0.0);
    EXPECT_LT((t.T_world_tag.p - T_world_board * centre_board).norm(), 1e-6) << t.id;
    EXPECT_LT(logQuat(T_world_board.q.conjugate() * t.T_world_tag.q).norm(), 1e-6) << t.id;
  }
  // --tag-poses: a board that is not flat; tag 7 moved and tilted in the board frame, the others where they are
  const std::string tags = out + ".tags.yaml";
  const Quat q7 = expQuat(Vec3(0.01, -0.005, 0.002));
  const Vec3 p7(pitch + size / 2 + 0.0008, pitch + size / 2 - 0.0004, -0.0011);
  {
    std::ofstream f(tags);
    f << "tags:\n";
    char line[256];
    std::snprintf(line, sizeof line, "  - {id: 7, p: [%.9f, %.9f, %.9f], q_wxyz: [%.12f, %.12f, %.12f, %.12f]}\n",
                  p7.x(), p7.y(), p7.z(), q7.w(), q7.x(), q7.y(), q7.z());
    f << line;
  }
  ASSERT_EQ(std::system((base + " --tag-poses " + tags + " > /dev/null").c_str()), 0);
  const Scene bent = Scene::fromFile(out);
  std::filesystem::remove(out);
  std::filesystem::remove(tags);
  for (const TagInfo& t : bent.tags()) {
    const Pose T_board_tag = t.id == 7 ? Pose(q7, p7)
                                       : Pose(Quat::Identity(), Vec3(pitch * (t.id % 6) + size / 2,
                                                                     pitch * (t.id / 6) + size / 2, 0.0));
    const Pose T = T_world_board * T_board_tag;
    EXPECT_LT((t.T_world_tag.p - T.p).norm(), 1e-6) << t.id;
    EXPECT_LT(logQuat(T.q.conjugate() * t.T_world_tag.q).norm(), 1e-6) << t.id;
  }
}
