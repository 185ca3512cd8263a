# Robbit stack on native ROS 2 Jazzy (Ubuntu 24.04), for machines with a Docker engine.
#   docker build -t robbit .
#   docker run --rm -v "$PWD/runs:/ws/runs" -v "$PWD/reports:/ws/reports" robbit   # the demo
#   docker run --rm -it robbit ros2 launch robbit_bringup robbit_sim.launch.py
# It cannot be built on the development machine (no Docker engine there); `make test` lints it
# with hadolint and checks that every path it copies exists (tests/test_dockerfile.py).
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# rosdep installs the pip keys (mcap-ros2-support) with pip; Ubuntu 24.04 needs this for it.
ENV PIP_BREAK_SYSTEM_PACKAGES=1 \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    PYTHONUNBUFFERED=1
WORKDIR /ws

# Dependencies first, from the manifests only, so this layer stays cached while code changes.
COPY robbit_msgs/package.xml src/robbit_msgs/package.xml
COPY robbit_protocols/package.xml src/robbit_protocols/package.xml
COPY robbit_common/package.xml src/robbit_common/package.xml
COPY robbit_bag/package.xml src/robbit_bag/package.xml
COPY robbit_sim/package.xml src/robbit_sim/package.xml
COPY robbit_control/package.xml src/robbit_control/package.xml
COPY robbit_bringup/package.xml src/robbit_bringup/package.xml
COPY robbit_analysis/package.xml src/robbit_analysis/package.xml
COPY docker/requirements-native.txt /tmp/requirements-native.txt
RUN apt-get update \
 && rosdep update --rosdistro "$ROS_DISTRO" \
 && rosdep install --from-paths src --ignore-src -y --rosdistro "$ROS_DISTRO" \
      --skip-keys "python3-rosbags-pip" \
 && pip3 install --no-cache-dir -r /tmp/requirements-native.txt \
 && rm -rf /var/lib/apt/lists/*

COPY robbit_msgs src/robbit_msgs
COPY robbit_protocols src/robbit_protocols
COPY robbit_common src/robbit_common
COPY robbit_bag src/robbit_bag
COPY robbit_sim src/robbit_sim
COPY robbit_control src/robbit_control
COPY robbit_bringup src/robbit_bringup
COPY robbit_analysis src/robbit_analysis
RUN . "/opt/ros/$ROS_DISTRO/setup.bash" \
 && colcon build --event-handlers console_direct- --cmake-args -DBUILD_TESTING=OFF

COPY docker/entrypoint.sh /ws_entrypoint.sh
ENTRYPOINT ["/ws_entrypoint.sh"]
CMD ["ros2", "run", "robbit_bringup", "demo"]
