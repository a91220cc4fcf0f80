# regrasp on a full ROS 2 Jazzy image: the real ros2 CLI inspects the graph.
#   docker build -f docker/Dockerfile -t regrasp .
#   docker run --rm -it --network none regrasp            # starts the whole graph
#   docker exec -it <id> bash -lc 'ros2 node list; ros2 topic echo /joint_states --once'
# --network none keeps DDS inside the container (loopback only), besides the variable below.
# Linted by tests/test_dockerfile.py (hadolint); never built on the development machine.
# The ros-base image already holds colcon (python3-colcon-common-extensions) and rosidl.
FROM ros:jazzy-ros-base

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    ROS_DOMAIN_ID=42 \
    PIP_BREAK_SYSTEM_PACKAGES=1

# DL3008 (pin apt versions): the ROS apt repository keeps only each package's latest build,
# so a pinned version stops resolving at its next sync; the base image tag is the pin.
# hadolint ignore=DL3008
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip ros-jazzy-rmw-fastrtps-cpp \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /regrasp/ros2_ws
COPY requirements-ros-install.txt ./
# numpy/scipy from Ubuntu's python3 stack match the ROS install; the rest from PyPI.
RUN pip3 install --no-cache-dir --ignore-installed -r requirements-ros-install.txt
COPY src ./src
RUN . /opt/ros/jazzy/setup.sh && colcon build --event-handlers console_cohesion+

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "regrasp_bringup", "regrasp", "graph"]
