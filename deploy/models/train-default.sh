#!/usr/bin/env bash
# Rebuilds deploy/models/default.json (and its figures) from generated data, from the
# repository root:  bash deploy/models/train-default.sh
#
# Training set: 800 windows, seed 1, the broad ranges (every part, scan geometry, sensor effect
# and defect shape the generator has). Held-out set: 200 windows, seed 2, from
# holdout-ranges.json: a generator configuration training never sees (shifted and wider
# noise, outliers, spacing, sizes, tilt, fan, peaks); it only scores the model. Same seeds,
# same files, same model (only the training date in the file changes).
set -euo pipefail
cd "$(dirname "$0")/../.."
work="${LAYERGUARD_TRAIN_DIR:-/tmp/layerguard-train}"
cargo build --release -q -p layerguard
bin=target/release/layerguard
rm -rf "$work/train" "$work/held"
"$bin" dataset --out "$work/train" --n 800 --seed 1 --ranges broad
"$bin" dataset --out "$work/held" --n 200 --seed 2 --ranges deploy/models/holdout-ranges.json
"$bin" train --data "$work/train" --holdout "$work/held" --seed 1 --out deploy/models/default.json
