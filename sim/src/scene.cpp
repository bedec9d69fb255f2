#include "tagvio/sim/scene.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/tag_family.hpp"

namespace tagvio::sim {
namespace {

// parsed `tag:<family>:<id>:<size_m>`; false when the name does not start with "tag:"
bool parseTagName(const std::string& name, std::string& family, int& id, double& size, std::string& why) {
  if (name.rfind("tag:", 0) != 0) return false;
  std::vector<std::string> parts;
  std::stringstream ss(name);
  std::string item;
  while (std::getline(ss, item, ':')) parts.push_back(item);
  if (parts.size() != 4) {
    why = "tag geom name must be tag:<family>:<id>:<size_m>";
    return true;
  }
  family = parts[1];
  try {
    size_t pos = 0;
    id = std::stoi(parts[2], &pos);
    if (pos != parts[2].size()) throw std::invalid_argument("id");
    size = std::stod(parts[3], &pos);
    if (pos != parts[3].size()) throw std::invalid_argument("size");
  } catch (const std::exception&) {
    why = "cannot parse id/size in tag geom name";
    return true;
  }
  if (!(size > 0) || !std::isfinite(size)) why = "tag size must be positive";
  return true;
}

Pose poseFromMj(const mjtNum* pos, const mjtNum* xmat) {
  Mat3 R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = xmat[3 * r + c];
  return Pose(R, Vec3(pos[0], pos[1], pos[2]));
}

}  // namespace

Vec3 TagInfo::corner(int i) const {
  const double s = size / 2;
  static constexpr double kSx[4] = {-1, 1, 1, -1};
  static constexpr double kSy[4] = {-1, -1, 1, 1};
  if (i < 0 || i > 3) throw ConfigError("tag corner index must be 0..3");
  return T_world_tag * Vec3(kSx[i] * s, kSy[i] * s, 0.0);
}

Scene Scene::fromFile(const std::string& path) { return Scene(loadModelFile(path), path); }

Scene Scene::fromString(const std::string& xml, const std::string& name_for_errors) {
  return Scene(loadModelString(xml, name_for_errors), name_for_errors);
}

Scene::Scene(Scene&&) noexcept = default;
Scene& Scene::operator=(Scene&&) noexcept = default;
Scene::~Scene() = default;

Scene::Scene(ModelPtr model, std::string name) : model_(std::move(model)), name_(std::move(name)) {
  mjModel* m = model_.get();
  auto fail = [&](const std::string& what) { throw InputError(name_, 0, what); };

  // the rig and its camera
  rig_body_ = mj_name2id(m, mjOBJ_BODY, "rig");
  if (rig_body_ < 0) fail("no body named 'rig' (the mocap IMU rig)");
  rig_mocap_ = m->body_mocapid[rig_body_];
  if (rig_mocap_ < 0) fail("body 'rig' must be a mocap body (mocap=\"true\")");
  cam_id_ = mj_name2id(m, mjOBJ_CAMERA, "cam0");
  if (cam_id_ < 0) fail("no camera named 'cam0'");
  if (m->cam_bodyid[cam_id_] != rig_body_) fail("camera 'cam0' must be a direct child of body 'rig'");
  if (m->cam_mode[cam_id_] != mjCAMLIGHT_FIXED) fail("camera 'cam0' must have mode=\"fixed\"");

  // tags: parse names, check geometry, write texels
  for (int g = 0; g < m->ngeom; ++g) {
    const char* gname = mj_id2name(m, mjOBJ_GEOM, g);
    if (!gname) continue;
    const std::string gn(gname);
    std::string family, why;
    int id = -1;
    double size = 0;
    if (!parseTagName(gn, family, id, size, why)) continue;
    const std::string where = "geom '" + gn + "': ";
    if (!why.empty()) fail(where + why);
    if (m->geom_type[g] != mjGEOM_PLANE) fail(where + "a tag must be a plane geom");

    std::unique_ptr<TagFamily> fam;
    try {
      fam = std::make_unique<TagFamily>(family);
    } catch (const ConfigError& e) {
      fail(where + e.what());
    }
    if (id < 0 || id >= fam->numIds())
      fail(where + "id " + std::to_string(id) + " outside family " + family + " (0.." +
           std::to_string(fam->numIds() - 1) + ")");

    // half size = size/2 * totalWidth/widthAtBorder (quiet zone included)
    const double half = size / 2 * fam->imageToTagRatio();
    const double hx = m->geom_size[3 * g], hy = m->geom_size[3 * g + 1];
    const double tol = 1e-6 + 1e-5 * half;
    if (std::abs(hx - half) > tol || std::abs(hy - half) > tol) {
      std::ostringstream os;
      os.precision(9);
      os << where << "plane half size (" << hx << ", " << hy << ") must be size/2*totalWidth/widthAtBorder = "
         << half << " for a " << family << " tag of size " << size << " m";
      fail(os.str());
    }

    // the texture placeholder: same name, 2d, referenced by the geom's material
    const int tex = mj_name2id(m, mjOBJ_TEXTURE, gname);
    if (tex < 0) fail(where + "no texture named '" + gn + "' (declare it with builtin=\"flat\")");
    if (m->tex_type[tex] != mjTEXTURE_2D) fail(where + "texture must be type=\"2d\"");
    const int mat = m->geom_matid[g];
    if (mat < 0 || m->mat_texid[mat] != tex) fail(where + "the geom's material must use texture '" + gn + "'");
    if (m->mat_texuniform[mat] || std::abs(m->mat_texrepeat[2 * mat] - 1.f) > 1e-6f ||
        std::abs(m->mat_texrepeat[2 * mat + 1] - 1.f) > 1e-6f)
      fail(where + "the tag material must have texrepeat=\"1 1\" and texuniform=\"false\"");
    const int tw = m->tex_width[tex], th = m->tex_height[tex];
    const int W = fam->totalWidth();
    if (tw != th || tw % W != 0 || tw / W < kMinTexelsPerCell)
      fail(where + "texture must be square with a multiple of " + std::to_string(W) + " texels and >= " +
           std::to_string(kMinTexelsPerCell) + " texels per cell (e.g. width=height=" +
           std::to_string(W * kMinTexelsPerCell) + "), got " + std::to_string(tw) + "x" + std::to_string(th));

    // texel row 0 is the top of the printed tag at +y, column 0 at -x (see file comment): copy as is
    const cv::Mat img = fam->render(id, tw / W);
    mjtByte* rgb = m->tex_rgb + m->tex_adr[tex];
    for (int r = 0; r < th; ++r)
      for (int c = 0; c < tw; ++c) {
        const uint8_t v = img.at<uint8_t>(r, c);
        mjtByte* px = rgb + 3 * (static_cast<size_t>(r) * tw + c);
        px[0] = px[1] = px[2] = v;
      }

    TagInfo info;
    info.id = id;
    info.family = fam->name();
    info.size = size;
    tags_.push_back(info);
    tags_.back().T_world_tag = Pose();  // filled after kinematics below
    // remember the geom id in a parallel pass below
  }

  // duplicated (family, id) pairs would make data association ambiguous
  for (size_t i = 0; i < tags_.size(); ++i)
    for (size_t j = i + 1; j < tags_.size(); ++j)
      if (tags_[i].id == tags_[j].id && tags_[i].family == tags_[j].family)
        fail("tag " + tags_[i].family + ":" + std::to_string(tags_[i].id) + " appears twice");

  // exact tag poses from the model's kinematics
  data_ = makeData(m);
  mj_kinematics(m, data_.get());
  mj_camlight(m, data_.get());
  size_t k = 0;
  for (int g = 0; g < m->ngeom && k < tags_.size(); ++g) {
    const char* gname = mj_id2name(m, mjOBJ_GEOM, g);
    if (!gname || std::strncmp(gname, "tag:", 4) != 0) continue;
    if (m->geom_bodyid[g] == rig_body_) fail(std::string("geom '") + gname + "': a tag cannot sit on the rig");
    tags_[k++].T_world_tag = poseFromMj(data_->geom_xpos + 3 * g, data_->geom_xmat + 9 * g);
  }

  // start with the camera at the rig origin and the rig at the world origin
  setCameraExtrinsics(Pose());
  setRigPose(Pose());
}

const TagInfo* Scene::findTag(int id, const std::string& family) const {
  for (const auto& t : tags_)
    if (t.id == id && (family.empty() || t.family == family)) return &t;
  return nullptr;
}

MotionAnchor Scene::anchor(const Pose& T_imu_cam) const {
  MotionAnchor a;
  a.T_imu_cam = T_imu_cam;
  if (tags_.empty()) return a;
  Vec3 c = Vec3::Zero();
  Vec3 n = Vec3::Zero();
  for (const auto& t : tags_) {
    c += t.T_world_tag.p;
    n += t.T_world_tag.R().col(2);  // face normal (tag z out of the face)
  }
  c /= double(tags_.size());
  double spread = 0;
  for (const auto& t : tags_) spread = std::max(spread, (t.T_world_tag.p - c).norm() + t.size / 2);
  a.target = c;
  a.spread = spread;
  // view from the side the tags face: the mean face normal (tags on a table: +z; on a floor and two walls: into
  // the room's corner). Faces that cancel out (tags back to back) leave no preferred side: keep +z.
  if (n.norm() > 0.2 * double(tags_.size())) a.normal = n.normalized();
  // the layout fills ~80 % of a 55 deg vertical view
  const double d = spread / (0.8 * std::tan(27.5 * M_PI / 180.0));
  a.distance = std::clamp(d, 0.4, 2.0);
  return a;
}

void Scene::setCameraExtrinsics(const Pose& T_imu_cam) {
  T_imu_cam_ = T_imu_cam;
  // MuJoCo camera frame: x right, y up, z backwards = tagvio camera frame * diag(1,-1,-1)
  const Mat3 R = T_imu_cam.R() * Eigen::Vector3d(1, -1, -1).asDiagonal();
  const Quat q(R);
  mjModel* m = model_.get();
  for (int i = 0; i < 3; ++i) m->cam_pos[3 * cam_id_ + i] = T_imu_cam.p[i];
  m->cam_quat[4 * cam_id_ + 0] = q.w();
  m->cam_quat[4 * cam_id_ + 1] = q.x();
  m->cam_quat[4 * cam_id_ + 2] = q.y();
  m->cam_quat[4 * cam_id_ + 3] = q.z();
  if (data_) mj_camlight(m, data_.get());
}

void Scene::setCameraFovy(double fovy_deg) {
  if (!(fovy_deg > 0 && fovy_deg < 180)) throw ConfigError("camera fovy must be in (0, 180) deg");
  model_->cam_fovy[cam_id_] = fovy_deg;
}

void Scene::setRigPose(const Pose& T_world_imu) {
  T_world_imu_ = T_world_imu;
  mjData* d = data_.get();
  for (int i = 0; i < 3; ++i) d->mocap_pos[3 * rig_mocap_ + i] = T_world_imu.p[i];
  const Quat q = T_world_imu.q.normalized();
  d->mocap_quat[4 * rig_mocap_ + 0] = q.w();
  d->mocap_quat[4 * rig_mocap_ + 1] = q.x();
  d->mocap_quat[4 * rig_mocap_ + 2] = q.y();
  d->mocap_quat[4 * rig_mocap_ + 3] = q.z();
  mj_kinematics(model_.get(), d);
  mj_camlight(model_.get(), d);
}

}  // namespace tagvio::sim
