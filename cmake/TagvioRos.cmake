# ROS 1 through Debian 12's packages, without catkin: their CMake packages need a catkin workspace (and the system
# python), so the headers and libraries are found directly. Bags (librosbag-storage-dev): TAGVIO_ROSBAG_INCLUDE_DIRS
# and TAGVIO_ROSBAG_LIBRARIES; the node (libroscpp-dev): TAGVIO_ROS_INCLUDE_DIRS and TAGVIO_ROS_LIBRARIES.
find_path(TAGVIO_ROSBAG_INCLUDE_DIR rosbag/bag.h REQUIRED)
find_path(TAGVIO_SENSOR_MSGS_INCLUDE_DIR sensor_msgs/Image.h REQUIRED)
set(TAGVIO_ROSBAG_INCLUDE_DIRS ${TAGVIO_ROSBAG_INCLUDE_DIR} ${TAGVIO_SENSOR_MSGS_INCLUDE_DIR})
# rosbag/bag.h includes pluginlib (for encryption plugins), which includes these
foreach(_d pluginlib class_loader rcutils rcpputils ament_index_cpp)
  find_path(_tagvio_${_d}_dir ${_d} PATHS /usr/include NO_DEFAULT_PATH REQUIRED)
  list(APPEND TAGVIO_ROSBAG_INCLUDE_DIRS ${_tagvio_${_d}_dir}/${_d})
endforeach()
set(TAGVIO_ROSBAG_LIBRARIES "")
foreach(_l rosbag_storage roscpp_serialization rostime cpp_common console_bridge)
  find_library(TAGVIO_LIB_${_l} ${_l} REQUIRED)
  list(APPEND TAGVIO_ROSBAG_LIBRARIES ${TAGVIO_LIB_${_l}})
endforeach()

# roscpp for the node (tools/ros): TAGVIO_ROS_INCLUDE_DIRS, TAGVIO_ROS_LIBRARIES
find_path(TAGVIO_ROSCPP_INCLUDE_DIR ros/ros.h REQUIRED)
find_path(TAGVIO_NAV_MSGS_INCLUDE_DIR nav_msgs/Odometry.h REQUIRED)
find_path(TAGVIO_TF2_MSGS_INCLUDE_DIR tf2_msgs/TFMessage.h REQUIRED)
set(TAGVIO_ROS_INCLUDE_DIRS ${TAGVIO_ROSBAG_INCLUDE_DIRS} ${TAGVIO_ROSCPP_INCLUDE_DIR} ${TAGVIO_NAV_MSGS_INCLUDE_DIR}
  ${TAGVIO_TF2_MSGS_INCLUDE_DIR})
set(TAGVIO_ROS_LIBRARIES "")
foreach(_l roscpp rosconsole xmlrpcpp roscpp_serialization rostime cpp_common)
  find_library(TAGVIO_LIB_${_l} ${_l} REQUIRED)
  list(APPEND TAGVIO_ROS_LIBRARIES ${TAGVIO_LIB_${_l}})
endforeach()
