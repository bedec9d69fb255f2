# The estimator, one library per concern; each may use only the ones listed before it:
#   core      geometry, camera models, sensor types, errors, CSV, progress, tag maps
#   frontend  tag families, AprilTag detection, PnP, corner prediction, tag sheets (core)
#   io        sensor sources (EuRoC/ASL, corner CSV, ROS 1 bag), calibration readers/writers  (core)
#   filter    the tag EKF: options, state, propagation, tag measurement, tag initialisation, start-up (core, frontend)
#   batch     batch refinement of a whole recording with Ceres: preintegration, factors, the solve (core, frontend, filter)
#   estimator the pipeline: a source through the detector into the filter, and its outputs; calibration from a board
#             recording (all of the above)
# None of them links MuJoCo or OSMesa: simulation reaches the estimator only through the sensor interface.
function(tagvio_library name dir)
  file(GLOB _src CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/${dir}/*.cpp)
  add_library(tagvio_${name} ${_src})
  add_library(tagvio::${name} ALIAS tagvio_${name})
  set_target_properties(tagvio_${name} PROPERTIES EXPORT_NAME ${name} POSITION_INDEPENDENT_CODE ON)
  target_include_directories(tagvio_${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
  tagvio_warnings(tagvio_${name})
endfunction()

tagvio_library(core core)
target_link_libraries(tagvio_core PUBLIC Eigen3::Eigen opencv_core PRIVATE yaml-cpp)
target_compile_options(tagvio_core PUBLIC ${TAGVIO_ARCH_FLAGS})  # cmake/TagvioArch.cmake

tagvio_library(frontend frontend)
target_link_libraries(tagvio_frontend PUBLIC tagvio_core opencv_imgproc
  PRIVATE opencv_calib3d apriltag::apriltag)

tagvio_library(io io)
target_link_libraries(tagvio_io PUBLIC tagvio_core PRIVATE opencv_imgcodecs yaml-cpp ${TAGVIO_ROSBAG_LIBRARIES})
target_include_directories(tagvio_io SYSTEM PRIVATE ${TAGVIO_ROSBAG_INCLUDE_DIRS})

tagvio_library(filter filter)
target_link_libraries(tagvio_filter PUBLIC tagvio_core tagvio_frontend PRIVATE yaml-cpp)

tagvio_library(batch batch)
# Debian's Ceres is a static library whose objects carry Eigen's kernels as weak symbols, compiled for the generic
# instruction set. The linker keeps the first definition it meets: where libceres.a comes before the filter on a
# link line, the filter runs Ceres's copies against its own -march=native layouts and crashes. So only `batch`
# links Ceres, and nothing the filter's users link (the estimator library in particular) depends on `batch`.
target_link_libraries(tagvio_batch PUBLIC tagvio_core tagvio_frontend tagvio_filter Ceres::ceres)

add_library(tagvio_estimator src/pipeline.cpp src/health.cpp src/calibrate.cpp)
add_library(tagvio::estimator ALIAS tagvio_estimator)
set_target_properties(tagvio_estimator PROPERTIES EXPORT_NAME estimator POSITION_INDEPENDENT_CODE ON)
target_include_directories(tagvio_estimator PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(tagvio_estimator PUBLIC tagvio_core tagvio_frontend tagvio_io tagvio_filter
  PRIVATE opencv_calib3d opencv_imgcodecs Threads::Threads)
tagvio_warnings(tagvio_estimator)
