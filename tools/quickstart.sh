#!/usr/bin/env bash
# The whole pipeline on generated data, small enough for a laptop: synthetic Cornell-layout dataset ->
# check -> image-wise split -> train the tiny CFRA for a few epochs -> evaluate it under compat and strict.
# Usage: tools/quickstart.sh [OUT_DIR]   (default: out/quickstart). Needs `cargo build --release` first.
# A second run retrains from scratch (`--overwrite` of its own run); RESUME=1 continues it instead.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/quickstart}
cfra=target/release/cfra
mkdir -p "$out"
$cfra synth --layout cornell --images 32 --no-point-clouds --seed 1 -o "$out/cornell"
$cfra dataset check "$out/cornell"
$cfra split --dataset "$out/cornell" --mode image-wise --seed 123 --val-fraction 0.15 -o "$out/split.json"
$cfra train --dataset "$out/cornell" --split "$out/split.json" --preset tiny --epochs "${EPOCHS:-5}" \
  --batch 4 --lr 2e-3 --seed 0 -o "$out/run" "$( [ -n "${RESUME:-}" ] && echo --resume || echo --overwrite )"
for protocol in compat strict; do
  $cfra eval --model "$out/run" --dataset "$out/cornell" --split "$out/split.json" --protocol "$protocol"
done
