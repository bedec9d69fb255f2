#pragma once
/// @file euroc_writer.hpp
/// Writes a simulation as an EuRoC/ASL folder that a reader with only the files (and numpy) can use:
///
///   DIR/mav0/cam0/data.csv        `#timestamp [ns],filename`  (camera clock, mid-exposure; dropped frames absent)
///   (and DIR/mav0/cam1/..., cam2/... with the same files for each further camera of a rig)
///   DIR/mav0/cam0/data/<ns>.png   8-bit gray, the raw (distorted, stressed) image
///   DIR/mav0/cam0/sensor.yaml     EuRoC camera yaml: T_BS = T_imu_cam (row-major 4x4), intrinsics [fu fv cu cv]
///                                 (OpenCV pixel centres at integers), distortion, resolution, rate_hz,
///                                 + `timeshift_cam_imu` [s] (t_imu = t_cam + shift)
///   DIR/mav0/imu0/data.csv        `#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],
///                                 a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]` (measured, IMU frame)
///   DIR/mav0/imu0/sensor.yaml     EuRoC imu yaml (T_BS identity, noise densities, rate_hz, + `gravity`)
///   DIR/mav0/state_groundtruth_estimate0/data.csv
///                                 `#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [],
///                                 q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1],
///                                 b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1],
///                                 b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]`
///                                 one row per IMU sample (IMU clock); R = world (z up), S = IMU; q Hamilton wxyz,
///                                 p_RS_R and q_RS give T_world_imu.
///   DIR/mav0/state_groundtruth_estimate0/body_rates.csv (tagvio extension)
///                                 `#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],
///                                 alpha_RS_S_x [rad s^-2],alpha_RS_S_y [rad s^-2],alpha_RS_S_z [rad s^-2],
///                                 a_RS_R_x [m s^-2],a_RS_R_y [m s^-2],a_RS_R_z [m s^-2],
///                                 w_exact_x [rad s^-1],...,f_exact_x [m s^-2],...`
///                                 true angular rate / acceleration (IMU frame), true acceleration (world, no
///                                 gravity), and the noise-free IMU reading (angular rate, specific force).
///   DIR/mav0/cam0/groundtruth.csv (tagvio extension)
///                                 `#timestamp [ns],t_imu [ns],p_WC_x [m],p_WC_y [m],p_WC_z [m],q_WC_w [],q_WC_x [],
///                                 q_WC_y [],q_WC_z [],occluded,exposure_scale` for every delivered frame:
///                                 T_world_cam at mid-exposure (tagvio camera frame: x right, y down, z forward).
///   DIR/mav0/tags_groundtruth/data.csv
///                                 `#id,family,size [m],p_WT_x [m],p_WT_y [m],p_WT_z [m],q_WT_w [],q_WT_x [],
///                                 q_WT_y [],q_WT_z []` (tag frame: x right, y up, z out of the face; corner i at
///                                 (-s,-s),(+s,-s),(+s,+s),(-s,+s), s = size/2 = AprilTag p[i])
///   DIR/mav0/sim_metadata.yaml    scene, motion, seed and every parameter, derived seeds, counts, tagvio version
///
/// Numbers: timestamps are integer ns; every real is printed with `%.17g` (exact double round trip).
/// PNGs are encoded on background threads (EurocWriterOptions::png_threads); each file's bytes depend only on
/// its image, so the output stays deterministic.
/// Output is a pure function of the SimConfig (and the scene file): two runs give byte-identical files.
#include <cstdint>
#include <cstdio>
#include <functional>
#include <memory>
#include <string>

#include "tagvio/sim/simulator.hpp"

namespace tagvio::sim {

/// tagvio version written into sim_metadata.yaml.
const char* tagvioVersion();

struct EurocWriterOptions {
  int png_compression = 3;   ///< zlib level of the PNGs [0..9]
  bool png_huffman_only = true;  ///< zlib Huffman-only strategy: about 2x faster and smaller on rendered frames
  int png_threads = 1;       ///< background threads encoding PNGs (0: encode on the caller's thread)
  bool overwrite = false;    ///< remove an existing DIR/mav0 first (otherwise its presence is a ConfigError)
};

/// What a run wrote.
struct EurocWriteSummary {
  int64_t imu_rows = 0;         ///< rows of imu0/data.csv
  int64_t gt_rows = 0;          ///< rows of state_groundtruth_estimate0/data.csv
  int64_t frames_written = 0;   ///< PNGs and rows of the camN/data.csv, every camera
  int64_t frames_dropped = 0;   ///< frames not delivered
  int64_t frames_occluded = 0;  ///< delivered frames with an occluder
};

/// Streaming writer: open the folder, feed every event in order, finish(). The dataset is written as
/// DIR/mav0.partial and renamed to DIR/mav0 by finish(): without it (an error, an interrupted run) it stays
/// mav0.partial, so a folder named mav0 is always complete.
class EurocWriter {
 public:
  /// Creates DIR/mav0.partial/... and writes sensor.yaml files and tags ground truth. Throws ConfigError if DIR/mav0
  /// or DIR/mav0.partial exists and !opts.overwrite (with it both are removed), RuntimeFailure if a file cannot be
  /// created.
  EurocWriter(const std::string& out_dir, const Simulator& sim, const EurocWriterOptions& opts = {});
  ~EurocWriter();
  EurocWriter(const EurocWriter&) = delete;
  EurocWriter& operator=(const EurocWriter&) = delete;

  /// Append one event (IMU row + ground truth row, or a frame). Throws RuntimeFailure on I/O errors.
  void write(const SimEvent& e);
  /// Flush and close the CSVs, write sim_metadata.yaml and rename mav0.partial to mav0 (idempotent). Throws
  /// RuntimeFailure on I/O errors.
  void finish();
  const EurocWriteSummary& summary() const { return summary_; }
  /// DIR/mav0
  const std::string& mav0() const { return mav0_; }

 private:
  struct Files;
  struct PngQueue;
  const Simulator& sim_;
  EurocWriterOptions opts_;
  std::string mav0_, work_;
  std::unique_ptr<Files> files_;
  std::unique_ptr<PngQueue> png_;
  EurocWriteSummary summary_;
  bool finished_ = false;
};

/// Run the whole simulation into DIR. `progress(done, total)` is called after each event (may be empty).
EurocWriteSummary writeEurocDataset(Simulator& sim, const std::string& out_dir, const EurocWriterOptions& opts = {},
                                    const std::function<void(int64_t, int64_t)>& progress = {});

}  // namespace tagvio::sim
