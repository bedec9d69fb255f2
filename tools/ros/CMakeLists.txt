# tagvio_ros: the estimator as a ROS 1 node (roscpp from Debian, no catkin), and only it links roscpp.
add_executable(tagvio_ros tagvio_ros.cpp ros_source.cpp)
target_include_directories(tagvio_ros SYSTEM PRIVATE ${TAGVIO_ROS_INCLUDE_DIRS})
target_link_libraries(tagvio_ros PRIVATE tagvio::estimator CLI11::CLI11 opencv_imgproc ${TAGVIO_ROS_LIBRARIES})
tagvio_warnings(tagvio_ros)
install(TARGETS tagvio_ros RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
