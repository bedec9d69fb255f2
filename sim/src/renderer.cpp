#include "tagvio/sim/renderer.hpp"

#include <GL/osmesa.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {

struct Renderer::Impl {
  Scene* scene = nullptr;
  CameraModel cam;
  RenderOptions opts;
  bool remap = false;

  // intermediate (MuJoCo) pinhole camera before supersampling: Wi x Hi, focal fi, centred
  int wi = 0, hi = 0;
  double fi = 0;
  double fovy = 0;  // of the intermediate camera [deg]; set on every render (renderers may share a scene)
  // undistorted normalised bounds of the target image
  double xmin = 0, xmax = 0, ymin = 0, ymax = 0;
  // per target pixel: sample position in the intermediate image
  cv::Mat map_x, map_y;  // CV_64FC1

  OSMesaContext osmesa = nullptr;
  std::vector<unsigned char> osmesa_buf;
  mjrContext con;
  mjvScene scn;
  mjvOption opt;
  mjvCamera vcam;
  bool gl_made = false;
  std::vector<unsigned char> rgb;

  int rawW() const { return wi * opts.supersample; }
  int rawH() const { return hi * opts.supersample; }

  void makeCurrent() {
    if (!OSMesaMakeCurrent(osmesa, osmesa_buf.data(), GL_UNSIGNED_BYTE, rawW(), rawH()))
      throw RuntimeFailure("OSMesaMakeCurrent failed");
  }

  ~Impl() {
    if (gl_made) {
      if (osmesa) OSMesaMakeCurrent(osmesa, osmesa_buf.data(), GL_UNSIGNED_BYTE, rawW(), rawH());
      mjr_freeContext(&con);
      mjv_freeScene(&scn);
    }
    if (osmesa) OSMesaDestroyContext(osmesa);
  }
};

namespace {

bool isDirectPinhole(const CameraModel& c) {
  return c.model == DistortionModel::None && std::abs(c.fx - c.fy) < 1e-9 &&
         std::abs(c.cx - (c.width - 1) / 2.0) < 1e-9 && std::abs(c.cy - (c.height - 1) / 2.0) < 1e-9;
}

// bilinear sample of a float image at (x, y) in OpenCV pixel coordinates; edge pixels are repeated
inline float sampleBilinear(const cv::Mat& img, double x, double y) {
  const int W = img.cols, H = img.rows;
  x = std::clamp(x, 0.0, W - 1.0);
  y = std::clamp(y, 0.0, H - 1.0);
  const int x0 = std::min(static_cast<int>(x), W - 2 < 0 ? 0 : W - 2);
  const int y0 = std::min(static_cast<int>(y), H - 2 < 0 ? 0 : H - 2);
  const double ax = x - x0, ay = y - y0;
  const float* r0 = img.ptr<float>(y0);
  const float* r1 = img.ptr<float>(std::min(y0 + 1, H - 1));
  const int x1 = std::min(x0 + 1, W - 1);
  const double top = (1 - ax) * r0[x0] + ax * r0[x1];
  const double bot = (1 - ax) * r1[x0] + ax * r1[x1];
  return static_cast<float>((1 - ay) * top + ay * bot);
}

}  // namespace

Renderer::Renderer(Scene& scene, const CameraModel& camera, const RenderOptions& opts)
    : impl_(std::make_unique<Impl>()) {
  Impl& I = *impl_;
  I.scene = &scene;
  I.cam = camera;
  I.opts = opts;
  if (camera.width <= 0 || camera.height <= 0) throw ConfigError("camera image size must be positive");
  if (!(camera.fx > 0 && camera.fy > 0)) throw ConfigError("camera focal lengths must be positive");
  if (opts.supersample < 1 || opts.supersample > 8) throw ConfigError("supersample must be in 1..8");
  if (opts.msaa_samples < 0 || opts.msaa_samples > 16) throw ConfigError("msaa_samples must be in 0..16");
  if (!(opts.optics_blur_px >= 0 && opts.optics_blur_px <= 5))
    throw ConfigError("optics_blur_px must be in [0, 5] px");

  // intermediate camera: the target itself, or a centred pinhole covering the whole target view
  I.remap = opts.force_remap || opts.supersample > 1 || opts.optics_blur_px > 0 || !isDirectPinhole(camera);
  if (!I.remap) {
    I.wi = camera.width;
    I.hi = camera.height;
    I.fi = camera.fy;
    I.xmin = -camera.cx / camera.fx;
    I.xmax = (camera.width - 1 - camera.cx) / camera.fx;
    I.ymin = -camera.cy / camera.fy;
    I.ymax = (camera.height - 1 - camera.cy) / camera.fy;
  } else {
    // bounds of the target view in undistorted normalised coordinates, from the image border
    I.xmin = I.ymin = 1e9;
    I.xmax = I.ymax = -1e9;
    auto grow = [&](double u, double v) {
      const Vec2 xn = camera.unprojectNormalized(Vec2(u, v));
      I.xmin = std::min(I.xmin, xn.x());
      I.xmax = std::max(I.xmax, xn.x());
      I.ymin = std::min(I.ymin, xn.y());
      I.ymax = std::max(I.ymax, xn.y());
    };
    const double W1 = camera.width - 1, H1 = camera.height - 1;
    for (double u = 0; u <= W1; u += 2) {
      grow(u, 0);
      grow(u, H1);
    }
    for (double v = 0; v <= H1; v += 2) {
      grow(0, v);
      grow(W1, v);
    }
    grow(W1, 0);
    grow(0, H1);
    grow(W1, H1);
    const double tx = std::max(std::abs(I.xmin), std::abs(I.xmax)) * (1 + opts.fov_margin);
    const double ty = std::max(std::abs(I.ymin), std::abs(I.ymax)) * (1 + opts.fov_margin);
    if (!std::isfinite(tx) || !std::isfinite(ty) || tx > 8 || ty > 8)
      throw ConfigError("camera field of view is too wide to render through a pinhole (>= ~165 deg)");
    I.fi = std::max(camera.fx, camera.fy);
    I.wi = 2 * static_cast<int>(std::ceil(I.fi * tx)) + 2;
    I.hi = 2 * static_cast<int>(std::ceil(I.fi * ty)) + 2;
    // focal length exactly from the chosen height (fovy is what MuJoCo takes)
    // keep fi: hi/2 >= fi*ty + 1 holds by construction
  }
  I.fovy = 2.0 * std::atan((I.hi * 0.5) / I.fi) * 180.0 / M_PI;
  scene.setCameraFovy(I.fovy);

  // per target pixel: where to sample the intermediate image (undistortion by the camera model itself)
  if (I.remap) {
    I.map_x.create(camera.height, camera.width, CV_64FC1);
    I.map_y.create(camera.height, camera.width, CV_64FC1);
    const double ci_x = (I.wi - 1) / 2.0, ci_y = (I.hi - 1) / 2.0;
    for (int v = 0; v < camera.height; ++v)
      for (int u = 0; u < camera.width; ++u) {
        const Vec2 xn = camera.unprojectNormalized(Vec2(u, v));
        I.map_x.at<double>(v, u) = I.fi * xn.x() + ci_x;
        I.map_y.at<double>(v, u) = I.fi * xn.y() + ci_y;
      }
  }

  // model settings that must precede the GL context: offscreen size, samples, lights
  mjModel* m = scene.model();
  m->vis.global.offwidth = std::max(m->vis.global.offwidth, I.rawW());
  m->vis.global.offheight = std::max(m->vis.global.offheight, I.rawH());
  m->vis.quality.offsamples = opts.msaa_samples;
  m->vis.headlight.active = 1;
  for (int i = 0; i < 3; ++i) {
    if (opts.headlight_ambient >= 0) m->vis.headlight.ambient[i] = static_cast<float>(opts.headlight_ambient);
    if (opts.headlight_diffuse >= 0) m->vis.headlight.diffuse[i] = static_cast<float>(opts.headlight_diffuse);
    m->vis.headlight.specular[i] = 0.f;
  }

  // OSMesa context (see ANCHORS section 6), then MuJoCo's
  I.osmesa = OSMesaCreateContextExt(OSMESA_RGBA, 24, 8, 8, nullptr);
  if (!I.osmesa) throw RuntimeFailure("OSMesaCreateContextExt failed");
  I.osmesa_buf.assign(static_cast<size_t>(I.rawW()) * I.rawH() * 4, 0);
  I.makeCurrent();
  mjr_defaultContext(&I.con);
  mjv_defaultScene(&I.scn);
  mjv_defaultOption(&I.opt);
  mjv_defaultCamera(&I.vcam);
  mjr_makeContext(m, &I.con, mjFONTSCALE_100);
  mjv_makeScene(m, &I.scn, 4000);
  I.gl_made = true;
  mjr_setBuffer(mjFB_OFFSCREEN, &I.con);
  if (I.con.currentBuffer != mjFB_OFFSCREEN) throw RuntimeFailure("MuJoCo offscreen buffer is not available");
  if (I.con.offWidth < I.rawW() || I.con.offHeight < I.rawH())
    throw RuntimeFailure("MuJoCo offscreen buffer is smaller than the image");

  // no visual clutter: no shadows, reflections, skybox, fog or haze
  I.scn.flags[mjRND_SHADOW] = 0;
  I.scn.flags[mjRND_REFLECTION] = 0;
  I.scn.flags[mjRND_SKYBOX] = 0;
  I.scn.flags[mjRND_FOG] = 0;
  I.scn.flags[mjRND_HAZE] = 0;
  // hide sites (the imu marker) and MuJoCo's decorations
  for (int g = 0; g < mjNGROUP; ++g) I.opt.sitegroup[g] = 0;
  I.vcam.type = mjCAMERA_FIXED;
  I.vcam.fixedcamid = scene.cameraId();
  I.rgb.resize(static_cast<size_t>(I.rawW()) * I.rawH() * 3);
}

Renderer::~Renderer() = default;
Renderer::Renderer(Renderer&&) noexcept = default;
Renderer& Renderer::operator=(Renderer&&) noexcept = default;

cv::Mat Renderer::renderRawRgb() {
  Impl& I = *impl_;
  I.makeCurrent();
  I.scene->setCameraFovy(I.fovy);
  mjModel* m = I.scene->model();
  mjv_updateScene(m, I.scene->data(), &I.opt, nullptr, &I.vcam, mjCAT_ALL, &I.scn);
  const mjrRect vp{0, 0, I.rawW(), I.rawH()};
  mjr_render(vp, &I.scn, &I.con);
  mjr_readPixels(I.rgb.data(), nullptr, vp, &I.con);
  // GL rows are bottom-up: flip to top-down
  cv::Mat up(I.rawH(), I.rawW(), CV_8UC3, I.rgb.data());
  cv::Mat out;
  cv::flip(up, out, 0);
  return out;
}

cv::Mat Renderer::renderCurrent() {
  Impl& I = *impl_;
  const cv::Mat rgb = renderRawRgb();
  if (!I.remap) {
    cv::Mat gray;
    cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
    return gray;
  }
  // luminance in float, box filter of the supersampling, then exact bilinear resampling
  cv::Mat rgbf, grayf;
  rgb.convertTo(rgbf, CV_32FC3);
  cv::cvtColor(rgbf, grayf, cv::COLOR_RGB2GRAY);
  // intermediate pixels per target pixel
  const double scale = I.fi / std::min(I.cam.fx, I.cam.fy);
  const int s = I.opts.supersample;
  if (s > 1) {
    // oversampled: the target pixel's footprint (a 1 px box, as a Gaussian of sigma sqrt(1/12) px) and the optics
    // blur applied at the raw resolution, then sampled there: a band-limited image that bilinear sampling follows,
    // without the phase beat of resampling a nearly aliased image (docs/architecture.md, rendering path)
    const double sigma_t = std::sqrt(I.opts.optics_blur_px * I.opts.optics_blur_px + 1.0 / 12.0);
    const double sigma_raw = sigma_t * scale * s;
    cv::GaussianBlur(grayf, grayf, cv::Size(0, 0), sigma_raw, sigma_raw, cv::BORDER_REPLICATE);
  } else if (I.opts.optics_blur_px > 0) {
    const double sigma_i = I.opts.optics_blur_px * scale;
    cv::GaussianBlur(grayf, grayf, cv::Size(0, 0), sigma_i, sigma_i, cv::BORDER_REPLICATE);
  }
  const double off = 0.5 * (s - 1);  // raw coordinate of intermediate pixel centre 0
  cv::Mat out(I.cam.height, I.cam.width, CV_8UC1);
  for (int v = 0; v < out.rows; ++v) {
    const double* mx = I.map_x.ptr<double>(v);
    const double* my = I.map_y.ptr<double>(v);
    uint8_t* o = out.ptr<uint8_t>(v);
    for (int u = 0; u < out.cols; ++u)
      o[u] = cv::saturate_cast<uint8_t>(sampleBilinear(grayf, s * mx[u] + off, s * my[u] + off));
  }
  return out;
}

cv::Mat Renderer::render(const Pose& T_world_imu) {
  impl_->scene->setRigPose(T_world_imu);
  return renderCurrent();
}

bool Renderer::project(const Pose& T_world_imu, const Vec3& p_world, Vec2& px, double margin) const {
  const Impl& I = *impl_;
  const Pose T_cam_world = (T_world_imu * I.scene->cameraExtrinsics()).inverse();
  const Vec3 pc = T_cam_world * p_world;
  if (pc.z() <= 1e-3) return false;
  // outside the rendered view the distortion polynomial may fold back: reject there
  const double xn = pc.x() / pc.z(), yn = pc.y() / pc.z();
  if (xn < I.xmin - 1e-3 || xn > I.xmax + 1e-3 || yn < I.ymin - 1e-3 || yn > I.ymax + 1e-3) return false;
  px = I.cam.project(pc);
  return I.cam.inImage(px, margin);
}

bool Renderer::projectTag(const Pose& T_world_imu, const TagInfo& tag, std::array<Vec2, 4>& corners_px,
                          double margin) const {
  for (int i = 0; i < 4; ++i)
    if (!project(T_world_imu, tag.corner(i), corners_px[i], margin)) return false;
  return true;
}

const CameraModel& Renderer::camera() const { return impl_->cam; }
bool Renderer::usesRemap() const { return impl_->remap; }
int Renderer::rawWidth() const { return impl_->rawW(); }
int Renderer::rawHeight() const { return impl_->rawH(); }
double Renderer::rawFocal() const { return impl_->fi * impl_->opts.supersample; }

}  // namespace tagvio::sim
