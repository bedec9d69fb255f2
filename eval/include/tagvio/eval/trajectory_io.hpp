#pragma once
/// @file trajectory_io.hpp
/// Trajectories from other tools, for `tagvio eval`: ground truth from motion capture or another estimator, and
/// estimates from other estimators.
///  - TUM (`t x y z qx qy qz qw` per line, t [s], whitespace-separated, `#` comments): evo, rpg_trajectory_evaluation,
///    `tagvio run`'s trajectory.tum;
///  - EuRoC CSV: a state_groundtruth_estimate0/data.csv (17 columns: pose, velocity, biases) or a pose-only motion
///    capture file (8 columns `timestamp [ns],p xyz [m],q wxyz`, as EuRoC's vicon0/leica0 files with a quaternion);
///  - an EuRoC folder (its mav0/state_groundtruth_estimate0/data.csv).
/// What a format does not have (velocity, body rate, biases, covariance) is NaN, and the metrics built on it are
/// not reported. Every problem is an InputError naming the file and line.
#include <string>
#include <vector>

#include "tagvio/core/states.hpp"

namespace tagvio::eval {

/// Ground truth from a TUM file, an EuRoC CSV or an EuRoC folder (world frame of that file).
std::vector<GtState> readTrajectoryGroundTruth(const std::string& path);

/// An estimate from a TUM file (no covariance: NEES is not reported).
std::vector<EstState> readTumEstimate(const std::string& path);

}  // namespace tagvio::eval
