#!/usr/bin/env bash
# The main job: a full up/down sweep of the NASA 12/36 preset (plots and tables).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-results/nasa_12_36}"
gear-dyn sweep nasa_12_36 --out "$out"
echo "plots: $out/bifurcation.png $out/amplitude_frequency.png"
