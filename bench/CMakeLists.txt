# benchmarks: speed goals live here and print ratios measured in one run; never part of ctest.
file(GLOB TAGVIO_BENCH_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
foreach(src ${TAGVIO_BENCH_SRC})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE tagvio::eval tagvio::sim tagvio::estimator benchmark::benchmark mujoco::mujoco ${OSMESA_LIBRARY})
  target_include_directories(${name} PRIVATE ${OSMESA_INCLUDE_DIR})
  tagvio_warnings(${name})
endforeach()
