#!/usr/bin/env bash
# Rebuilds deploy/models/default.json (and its figures) from generated data, from the
# repository root:  bash deploy/models/train-default.sh
#
# Training set: 800 windows, seed 1, standard ranges (--ranges standard: the dataset default
# is now broad). Held-out set: 200 windows, seed 2, the wider ranges (--wide); it only scores
# the model, it is never trained on. Same seeds, same files, same model (only the training
# date in the file changes).
set -euo pipefail
cd "$(dirname "$0")/../.."
work="${LAYERGUARD_TRAIN_DIR:-/tmp/layerguard-train}"
cargo build --release -q -p layerguard
bin=target/release/layerguard
rm -rf "$work/train" "$work/held"
"$bin" dataset --out "$work/train" --n 800 --seed 1 --ranges standard
"$bin" dataset --out "$work/held" --n 200 --seed 2 --wide
"$bin" train --data "$work/train" --holdout "$work/held" --seed 1 --out deploy/models/default.json
