#!/usr/bin/env bash
# The main job: sim_node on the NASA 12/36 preset, driven through a speed ramp in real
# time while recording an MCAP bag; then the offline up/down sweep of the same preset.
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
set +u  # colcon's setup.sh reads unset variables
# shellcheck disable=SC1091
. install/setup.sh
set -u
python -m gear_dyn_ros.ros.ramp_demo --bag results/ramp_demo.mcap "$@"
gear-dyn sweep nasa_12_36 --out results/nasa_12_36 --no-progress
echo "plots: results/nasa_12_36/bifurcation.png results/nasa_12_36/amplitude_frequency.png"
