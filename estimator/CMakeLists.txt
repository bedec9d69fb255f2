# tagvio::estimator — geometry, camera models, tag families and detection, sensor interface, filter.
# Must never link MuJoCo or OSMesa: simulation reaches it only through the sensor interface.
file(GLOB TAGVIO_ESTIMATOR_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(tagvio_estimator ${TAGVIO_ESTIMATOR_SRC})
add_library(tagvio::estimator ALIAS tagvio_estimator)
set_target_properties(tagvio_estimator PROPERTIES EXPORT_NAME estimator POSITION_INDEPENDENT_CODE ON)
target_include_directories(tagvio_estimator PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(tagvio_estimator
  PUBLIC Eigen3::Eigen opencv_core opencv_imgproc
  PRIVATE opencv_calib3d opencv_imgcodecs apriltag::apriltag yaml-cpp Threads::Threads)
tagvio_warnings(tagvio_estimator)
