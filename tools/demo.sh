#!/usr/bin/env bash
# `make demo`: run the simulated robot with every node, record the run, analyse the bag.
# Expects the environment of ros2_ws/activate.sh (the Makefile sources it).
set -euo pipefail
duration="${1:-20}"
root="$(cd "$(dirname "$0")/.." && pwd)"
if ! command -v robbit-stack >/dev/null 2>&1; then
  echo "demo: environment and workspace are built; the simulated robot (robbit-stack) is not in"
  echo "demo: this version yet, so there is nothing to run."
  exit 0
fi
robbit-stack --duration "$duration" --pacing realtime
