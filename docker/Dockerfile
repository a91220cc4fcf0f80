# regrasp on a full ROS 2 Jazzy image: the real ros2 CLI inspects the graph.
#   docker build -f docker/Dockerfile -t regrasp .
#   docker run --rm -it --network none regrasp            # starts the whole graph
#   docker exec -it <id> bash -lc 'ros2 node list; ros2 topic echo /joint_states --once'
# --network none keeps DDS inside the container (loopback only), besides the variable below.
FROM ros:jazzy-ros-base

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    ROS_DOMAIN_ID=42 \
    PIP_BREAK_SYSTEM_PACKAGES=1

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-colcon-common-extensions ros-jazzy-rmw-fastrtps-cpp \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /regrasp
COPY requirements-ros-install.txt ./
# numpy/scipy from Ubuntu's python3 stack match the ROS install; the rest from PyPI.
RUN pip3 install --no-cache-dir --ignore-installed -r requirements-ros-install.txt
COPY src ./ros2_ws/src
RUN . /opt/ros/jazzy/setup.sh && cd ros2_ws && colcon build --event-handlers console_cohesion+

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "regrasp_bringup", "regrasp", "graph"]
