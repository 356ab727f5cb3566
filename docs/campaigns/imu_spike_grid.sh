#!/bin/bash
# The IMU-spike family of docs/results.md: spikes of magnitude x duration x start time, 40 seeds a
# cell, flown in lockstep. Usage: imu_spike_grid.sh [DECKLAND] [OUT]; prints one line a cell.
set -euo pipefail
D=${1:-deckland}
OUT=${2:-out/imu-spike-grid}
mkdir -p "$OUT"
for mag in 0.3 0.7 1.5 3.0; do for dur in 0.02 0.08 0.3; do for at in 5.0 7.0 8.5 9.3; do
  plan="$OUT/spike_${mag}_${dur}_${at}.toml"
  printf '[[faults]]\nat = %s\ntarget = "imu"\nkind = "imu-spike"\nduration = %s\nmagnitude = %s\n' \
    "$at" "$dur" "$mag" > "$plan"
  line=$("$D" campaign --scenario paper-moving --runs 40 --faults "$plan" --runner lockstep \
    --out "$OUT/${mag}_${dur}_${at}" 2>/dev/null | grep "runs of")
  echo "$mag $dur $at | ${line%%; 0 restarts*}"
done; done; done
