# the one command-line program: tagvio <subcommand>
file(GLOB TAGVIO_CLI_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(tagvio ${TAGVIO_CLI_SRC})
target_link_libraries(tagvio PRIVATE tagvio::eval tagvio::sim tagvio::estimator tagvio::batch CLI11::CLI11 opencv_imgcodecs yaml-cpp Threads::Threads)
tagvio_warnings(tagvio)
install(TARGETS tagvio RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
