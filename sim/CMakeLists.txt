# tagvio::sim — MuJoCo scenes, OSMesa rendering, trajectories, exact IMU, noise, EuRoC and ROS bag writers.
file(GLOB TAGVIO_SIM_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(tagvio_sim ${TAGVIO_SIM_SRC})
add_library(tagvio::sim ALIAS tagvio_sim)
set_target_properties(tagvio_sim PROPERTIES EXPORT_NAME sim POSITION_INDEPENDENT_CODE ON)
target_include_directories(tagvio_sim PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_include_directories(tagvio_sim PRIVATE ${OSMESA_INCLUDE_DIR})
target_link_libraries(tagvio_sim
  PUBLIC tagvio_core tagvio_frontend tagvio_io
  PRIVATE mujoco::mujoco ${OSMESA_LIBRARY} opencv_imgcodecs yaml-cpp Threads::Threads ZLIB::ZLIB ${TAGVIO_ROSBAG_LIBRARIES})
target_include_directories(tagvio_sim SYSTEM PRIVATE ${TAGVIO_ROSBAG_INCLUDE_DIRS})
target_compile_definitions(tagvio_sim PRIVATE TAGVIO_VERSION_STRING="${PROJECT_VERSION}")
tagvio_warnings(tagvio_sim)
