#!/usr/bin/env bash
set -e
source /opt/ros/jazzy/setup.bash
source /regrasp/ros2_ws/install/setup.bash
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec "$@"
