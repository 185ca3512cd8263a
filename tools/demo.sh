#!/usr/bin/env bash
# `make demo`: run the simulated robot with every node, record the run, analyse the bag.
# Expects the environment of ros2_ws/activate.sh (the Makefile sources it).
set -euo pipefail
exec robbit-demo --duration "${1:-20}"
