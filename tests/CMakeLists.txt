find_package(GTest REQUIRED)
include(GoogleTest)

# paths the tests read from: the project's own scenes/config and the shared real data (never copied in)
set(TAGVIO_TEST_DEFS
  TAGVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  TAGVIO_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")

file(GLOB TEST_ESTIMATOR_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/estimator/*.cpp)
add_executable(test_estimator ${TEST_ESTIMATOR_SRC})
target_link_libraries(test_estimator PRIVATE tagvio::estimator GTest::gtest_main GTest::gmock opencv_imgcodecs opencv_calib3d yaml-cpp)
target_compile_definitions(test_estimator PRIVATE ${TAGVIO_TEST_DEFS})
tagvio_warnings(test_estimator)
gtest_discover_tests(test_estimator DISCOVERY_TIMEOUT 60 PROPERTIES LABELS estimator)

file(GLOB TEST_SIM_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/sim/*.cpp)
if(NOT TEST_SIM_SRC)
  return()
endif()
add_executable(test_sim ${TEST_SIM_SRC})
target_link_libraries(test_sim PRIVATE tagvio::sim tagvio::estimator GTest::gtest_main GTest::gmock
  mujoco::mujoco opencv_imgcodecs opencv_calib3d yaml-cpp)
target_compile_definitions(test_sim PRIVATE ${TAGVIO_TEST_DEFS} TAGVIO_BINARY="$<TARGET_FILE:tagvio>")
tagvio_warnings(test_sim)
gtest_discover_tests(test_sim DISCOVERY_TIMEOUT 60 PROPERTIES LABELS sim)
