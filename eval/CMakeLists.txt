# tagvio::eval — metrics against ground truth, NEES/NIS consistency, the Monte Carlo study, corner-noise
# calibration on renders, real-data validation and the PnP baseline. Uses the estimator and the simulator;
# neither of them uses it.
file(GLOB TAGVIO_EVAL_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(tagvio_eval ${TAGVIO_EVAL_SRC})
add_library(tagvio::eval ALIAS tagvio_eval)
set_target_properties(tagvio_eval PROPERTIES EXPORT_NAME eval POSITION_INDEPENDENT_CODE ON)
target_include_directories(tagvio_eval PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(tagvio_eval PUBLIC tagvio_estimator tagvio_sim
  PRIVATE opencv_calib3d opencv_imgproc opencv_imgcodecs yaml-cpp Threads::Threads)
tagvio_warnings(tagvio_eval)
