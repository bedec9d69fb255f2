find_package(GTest REQUIRED)
include(GoogleTest)

# One test program per module, mirroring the source tree; system/ holds whole runs (CLI, real data, accuracy).
# Paths the tests read from: the project's own scenes/config and the shared real data (never copied in).
set(TAGVIO_TEST_DEFS
  TAGVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  TAGVIO_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")

# tagvio_test(NAME COST LIBS...): COST orders a fresh ctest run (higher first) so the long whole-run tests of system/
# and eval/ start at once instead of forming a serial tail (ctest keeps measured costs after its first run)
function(tagvio_test name cost)
  file(GLOB _src CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${name}/*.cpp)
  list(FILTER _src EXCLUDE REGEX "test_real_euroc\\.cpp$")
  add_executable(test_${name} ${_src})
  target_link_libraries(test_${name} PRIVATE ${ARGN} GTest::gtest_main GTest::gmock opencv_imgcodecs opencv_calib3d yaml-cpp)
  target_include_directories(test_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/common)
  target_compile_definitions(test_${name} PRIVATE ${TAGVIO_TEST_DEFS} TAGVIO_BINARY="$<TARGET_FILE:tagvio>")
  tagvio_warnings(test_${name})
  gtest_discover_tests(test_${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${name} COST ${cost})
endfunction()

tagvio_test(core 1 tagvio::core tagvio::frontend)
tagvio_test(frontend 1 tagvio::frontend)
tagvio_test(io 1 tagvio::io)
tagvio_test(filter 1 tagvio::filter)
tagvio_test(batch 1 tagvio::batch tagvio::filter)
tagvio_test(sim 2 tagvio::sim tagvio::estimator mujoco::mujoco)
tagvio_test(eval 50 tagvio::eval mujoco::mujoco)
tagvio_test(system 100 tagvio::eval mujoco::mujoco)

# the real EuRoC recording: every test reads one 72 s estimator run made once per process (a gtest fixture), so
# ctest runs the program once instead of once per test
add_executable(test_real_euroc ${CMAKE_CURRENT_SOURCE_DIR}/system/test_real_euroc.cpp)
target_link_libraries(test_real_euroc PRIVATE tagvio::eval tagvio::batch GTest::gtest_main yaml-cpp)
target_include_directories(test_real_euroc PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_compile_definitions(test_real_euroc PRIVATE ${TAGVIO_TEST_DEFS})
tagvio_warnings(test_real_euroc)
add_test(NAME RealEuroc COMMAND test_real_euroc)
set_tests_properties(RealEuroc PROPERTIES LABELS system COST 100)

# the ROS node against `tagvio run`, through a rosmaster the test starts on loopback
# (and the bag source on colour and compressed images, which only ROS code can write)
file(GLOB _ros_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/ros/*.cpp)
add_executable(test_ros ${_ros_tests})
target_include_directories(test_ros SYSTEM PRIVATE ${TAGVIO_ROS_INCLUDE_DIRS})
target_include_directories(test_ros PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(test_ros PRIVATE GTest::gtest_main opencv_imgcodecs opencv_imgproc ${TAGVIO_ROS_LIBRARIES}
  ${TAGVIO_ROSBAG_LIBRARIES})
target_compile_definitions(test_ros PRIVATE ${TAGVIO_TEST_DEFS} TAGVIO_BINARY="$<TARGET_FILE:tagvio>"
  TAGVIO_ROS_BINARY="$<TARGET_FILE:tagvio_ros>")
tagvio_warnings(test_ros)
add_dependencies(test_ros tagvio tagvio_ros)
add_test(NAME RosNodeAndBags COMMAND test_ros)
set_tests_properties(RosNodeAndBags PROPERTIES LABELS ros COST 50 TIMEOUT 240)
