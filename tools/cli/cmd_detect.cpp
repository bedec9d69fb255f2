// tagvio detect: the AprilTag detector alone, over images (a folder of images, an EuRoC folder or a ROS bag), into
// per-frame corner CSVs that `tagvio run` replays, with optional overlays.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "commands.hpp"
#include "run_common.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/core/csv.hpp"
#include "tagvio/core/progress.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/io/sources.hpp"

namespace tagvio::cli {
namespace {
namespace fs = std::filesystem;

struct DetectArgs {
  std::string input, out, config, calib, imu_calib, board;
  BagTopics topics;
  bool overlay = false, force = false, quiet = false;
};

// the detections drawn on the image: each quad, its corner 0 (bottom-left in the tag frame) and its id
cv::Mat overlayImage(const cv::Mat& gray, const std::vector<TagDetection>& dets) {
  cv::Mat out;
  cv::cvtColor(gray, out, cv::COLOR_GRAY2BGR);
  for (const TagDetection& d : dets) {
    std::vector<cv::Point> q;
    for (const Vec2& c : d.corners_px) q.emplace_back(cvRound(c.x() * 16), cvRound(c.y() * 16));  // 4 fractional bits
    cv::polylines(out, q, true, cv::Scalar(0, 220, 0), 1, cv::LINE_AA, 4);
    cv::circle(out, q[0], 3 * 16, cv::Scalar(0, 0, 255), 1, cv::LINE_AA, 4);
    const Vec2 centre = 0.25 * (d.corners_px[0] + d.corners_px[1] + d.corners_px[2] + d.corners_px[3]);
    // yellow on a black outline: readable on the tag's black and white cells alike
    const cv::Point at(cvRound(centre.x()) - 7, cvRound(centre.y()) + 5);
    cv::putText(out, std::to_string(d.id), at, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(out, std::to_string(d.id), at, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 255, 255), 1, cv::LINE_AA);
  }
  return out;
}

// the time [ns] in an image's name: the whole name, or its digits after the last '_' (cam0_1403709395937837056.png)
bool nameTime(const fs::path& p, int64_t& t) {
  const std::string s = p.stem().string();
  const auto u = s.rfind('_');
  return parseInt64(u == std::string::npos ? s : s.substr(u + 1), t);
}

// an image folder: *.png / *.jpg / *.jpeg / *.pgm / *.bmp, in name order; names that hold a number are times [ns]
// (nameTime), else the images are numbered in order
std::vector<std::pair<int64_t, fs::path>> imageFiles(const std::string& dir) {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".pgm" || ext == ".bmp"))
      files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  std::vector<std::pair<int64_t, fs::path>> out;
  bool numeric = !files.empty();
  for (const auto& f : files) {
    int64_t t = 0;
    numeric = numeric && nameTime(f, t);
  }
  for (size_t i = 0; i < files.size(); ++i) {
    int64_t t = static_cast<int64_t>(i);
    if (numeric) nameTime(files[i], t);
    out.emplace_back(t, files[i]);
  }
  return out;
}

int runDetect(const DetectArgs& a) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(a.out, ec) && !fs::is_empty(a.out, ec)) {
    if (!a.force) throw InputError(a.out, 0, "--out is not empty (use --force to replace it)");
    fs::remove_all(a.out, ec);
    if (ec) throw RuntimeFailure("cannot remove " + a.out + ": " + ec.message());
  }
  fs::create_directories(fs::path(a.out) / "cam0", ec);
  if (ec) throw InputError(a.out, 0, "cannot create the output folder: " + ec.message());
  if (a.overlay) fs::create_directories(fs::path(a.out) / "overlay", ec);

  RunOptions opts;
  if (!a.config.empty()) loadRunConfig(a.config, opts);
  OutFile table(a.out + "/detections.csv");
  std::fprintf(table.f, "#t_ns,image,detections,tag_ids\n");
  long frames = 0, with = 0, total = 0;
  double detect_s = 0;
  std::unique_ptr<TagDetector> detector;
  std::optional<AprilGridSpec> board;
  // the board: --board, or a Kalibr AprilGrid target.yaml beside a folder of images (as Kalibr keeps them)
  std::string board_path = a.board;
  const std::string beside = (fs::path(a.input) / "target.yaml").string();
  if (board_path.empty() && fs::is_directory(a.input) && fs::is_regular_file(beside)) {
    try {
      board = readAprilGridTarget(beside);
      board_path = beside;
    } catch (const InputError& e) {
      std::cout << "detect: " << beside << " is not an AprilGrid target, not used (" << e.what() << ")\n";
    }
  }
  if (!board_path.empty()) {
    if (!board) board = readAprilGridTarget(board_path);
    opts.filter.tags.default_size = board->tag_size;
    // an AprilGrid's tags have a two-cell black border: only the aprilgrid family reads them
    if (opts.detector.family != "aprilgrid")
      std::cout << "detect: family aprilgrid, for the board of " << board_path << " (not " << opts.detector.family
                << ")\n";
    opts.detector.family = "aprilgrid";
  }
  // one image: detect, write its corner CSV, its table row and its overlay
  // (`model`: the image's camera, whose distortion the corner re-fits undo; nullptr for a folder of images)
  auto one = [&](int64_t t_ns, const cv::Mat& gray, const std::string& name, bool print, int camera,
                 const CameraModel* model) {
    if (!detector) detector = std::make_unique<TagDetector>(opts.detector);
    const auto t0 = std::chrono::steady_clock::now();
    const std::vector<TagDetection> dets = detector->detect(gray, model);
    detect_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ++frames;
    with += dets.empty() ? 0 : 1;
    total += static_cast<long>(dets.size());
    const std::string stem = std::to_string(t_ns), cam = "cam" + std::to_string(camera);
    if (camera > 0) fs::create_directories(fs::path(a.out) / cam, ec);
    writeCornerCsvFrame(a.out + "/" + cam + "/" + stem + ".csv", t_ns, dets,
                        [&](int id) { return opts.filter.tags.sizeOf(id); }, board ? &*board : nullptr);
    std::string ids;
    for (const auto& d : dets) ids += (ids.empty() ? "" : " ") + std::to_string(d.id);
    std::fprintf(table.f, "%lld,%s,%zu,%s\n", static_cast<long long>(t_ns), name.c_str(), dets.size(), ids.c_str());
    const std::string overlay = a.out + "/overlay/" + (camera > 0 ? cam + "_" : std::string()) + stem + ".png";
    if (print) std::cout << name << ": " << dets.size() << " tags" << (ids.empty() ? "" : " (" + ids + ")") << "\n";
    if (a.overlay && !cv::imwrite(overlay, overlayImage(gray, dets))) throw RuntimeFailure("cannot write " + overlay);
  };

  if (fs::is_directory(a.input) && !fs::is_directory(a.input + "/mav0") && !fs::exists(a.input + "/imu0.csv")) {
    // a folder of images: corners only (no IMU, nothing to replay)
    const auto files = imageFiles(a.input);
    if (files.empty()) throw InputError(a.input, 0, "no images (.png, .jpg, .jpeg, .pgm, .bmp) in the folder");
    for (const auto& [t, path] : files) {
      const cv::Mat gray = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
      if (gray.empty()) throw InputError(path.string(), 0, "cannot read image");
      one(t, gray, path.filename().string(), !a.quiet, 0, nullptr);
    }
  } else {
    // a recording: its frames through the detector, its IMU and calibration copied, so that `tagvio run OUT` replays it
    SourceOptions so;
    so.calibration = commandLineCalibration(a.calib, a.imu_calib, a.input);
    OpenedSource src = openSource(a.input, so, a.topics);
    if (src.kind != "euroc" && src.kind != "bag")
      throw InputError(a.input, 0, "tagvio detect reads images: a folder of images, an EuRoC folder or a ROS bag");
    if (!src.gt_tags.empty()) applySceneTags(src.gt_tags, opts, "detect");
    src.dropTruth();
    const Calibration& calib = src.source->calibration();
    for (int k = 0; k < calib.numCameras(); ++k)
      writeEurocCameraYaml(a.out + "/cam" + std::to_string(k) + "_sensor.yaml", calib, k);
    writeEurocImuYaml(a.out + "/imu0_sensor.yaml", calib);
    std::vector<ImuSample> imu;
    ProgressBar bar(src.source->sizeHint(), "detect", a.quiet ? 0 : -1);
    long events = 0;
    while (auto e = src.source->next()) {
      if ((++events & 255) == 0) bar.update(events);
      if (const auto* s = std::get_if<ImuSample>(&*e)) {
        imu.push_back(*s);
        continue;
      }
      const auto& f = std::get<CameraFrame>(*e);
      const CameraModel model = calib.cameraCalibration(f.camera).camera;
      one(f.t_ns, f.image, f.source_name, false, f.camera, &model);
    }
    bar.finish();
    writeImuCsv(a.out + "/imu0.csv", imu);
  }
  table.close();
  std::cout << "detect: " << frames << " images, " << with << " with tags, " << total << " detections (family "
            << opts.detector.family << "); detection " << detect_s << " s, "
            << (detect_s > 0 ? static_cast<double>(frames) / detect_s : 0.0) << " images/s\n"
            << "corners in " << a.out << "/cam0/<t_ns>.csv, per image in " << a.out << "/detections.csv"
            << (a.overlay ? ", overlays in " + a.out + "/overlay/" : std::string()) << "\n";
  return 0;
}

}  // namespace

void addDetectCommand(CLI::App& app, Action& action) {
  auto args = std::make_shared<DetectArgs>();
  auto* sub = app.add_subcommand(
      "detect", "Run the AprilTag detector alone: images in, per-frame corner CSVs out (the folder `tagvio run` replays)");
  sub->footer(
      "Input: a folder of images (names that are numbers are times [ns], else the order counts), an EuRoC folder or a\n"
      "ROS bag. Output: OUT/cam0/<t_ns>.csv (ts,tag_rows,tag_cols,tag_size,tag_spacing,kp_x,kp_y,p_x,p_y,p_z,tag_id,\n"
      "corner_idx with tag_rows = tag_cols = 0 without --board), OUT/detections.csv (count and ids per image), with --overlay\n"
      "OUT/overlay/<t_ns>.png; from a recording also imu0.csv, cam0_sensor.yaml and imu0_sensor.yaml, so that\n"
      "`tagvio run OUT` runs the filter on these corners. A rig's further cameras go to OUT/cam1/, cam1_sensor.yaml,\n"
      "OUT/overlay/cam1_<t_ns>.png, ...");
  sub->add_option("input", args->input, "a folder of images, an EuRoC folder (with mav0/) or a ROS bag (.bag)")->required();
  sub->add_option("--out", args->out, "output folder")->required();
  sub->add_flag("--force", args->force, "replace a non-empty --out");
  sub->add_option("--config", args->config, "YAML config: its `detector:` section and `filter: tags:` sizes");
  sub->add_flag("--overlay", args->overlay, "also write each image with its detections drawn (OUT/overlay/)");
  sub->add_flag("--quiet", args->quiet, "no progress bar and no per-image lines");
  sub->add_option("--calib", args->calib, "Kalibr camchain-imucam.yaml (as for tagvio run)");
  sub->add_option("--board", args->board,
                  "Kalibr AprilGrid target.yaml (default: INPUT/target.yaml when a folder of images has one): the "
                  "detector family aprilgrid, and the corner CSVs carry every corner's position on the board (as a "
                  "Kalibr/yac recording does; `tagvio validate` then checks the map and the trajectory against it); "
                  "tags not on the board are left out")
      ->check(CLI::ExistingFile);
  sub->add_option("--imu", args->imu_calib, "Kalibr imu.yaml, with --calib");
  sub->add_option("--image-topic", args->topics.image, "ROS bag: the image topic")->capture_default_str();
  sub->add_option("--imu-topic", args->topics.imu, "ROS bag: the IMU topic")->capture_default_str();
  sub->callback([args, &action] { action = [args] { return runDetect(*args); }; });
}

}  // namespace tagvio::cli
