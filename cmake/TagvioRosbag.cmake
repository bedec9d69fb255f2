# ROS 1 bags through Debian 12's librosbag-storage-dev, without catkin: its CMake package needs a catkin workspace
# (and the system python), so the headers and the five libraries a reader and writer need are found directly.
# Sets TAGVIO_ROSBAG_INCLUDE_DIRS and TAGVIO_ROSBAG_LIBRARIES.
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
