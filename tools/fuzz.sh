#!/usr/bin/env bash
# Coverage-guided fuzzing of every reader (cargo fuzz, libFuzzer, nightly toolchain): each target runs
# MINUTES minutes (default 10), JOBS at a time (default 1), from seeds made here out of the fixtures and a
# tiny trained run. Prints one markdown row a target (target, executions, minutes, findings) and writes
# the rows to fuzz/summary.md; a finding's input lands in fuzz/artifacts/<target>/ (docs/reliability.md:
# what to do with it). Usage: tools/fuzz.sh [TARGET ...]   (default: all nineteen).
# Needs: rustup's nightly toolchain, `cargo install cargo-fuzz`, and target/debug/cfra (`cargo build`)
# for the seeds; Python with numpy/torch adds npz/PyTorch seeds where installed.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${MINUTES:-10}
jobs=${JOBS:-1}
all=(cornell jacquard clutter pcd predictions npz split checkpoint config images geometry torch ocid
  grasp_anything vmrd graspnet lists index camera)
targets=("$@")
[ "$#" -gt 0 ] || targets=("${all[@]}")
cfra=target/debug/cfra
corpus=fuzz/corpus
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Two parts in one input, as harness::halves reads them: a u16 little-endian length, then both parts.
pair() { python3 -c 'import sys; a=open(sys.argv[1],"rb").read(); b=open(sys.argv[2],"rb").read(); sys.stdout.buffer.write(len(a).to_bytes(2,"little")+a+b)' "$1" "$2"; }

seed() { # seed TARGET NAME < bytes
  mkdir -p "$corpus/$1"
  cat > "$corpus/$1/seed-$2"
}

fx=fixtures
for i in 0 1 2; do pair $fx/cornell/01/pcd010${i}cpos.txt $fx/cornell/01/pcd010${i}cneg.txt | seed cornell $i; done
for f in $fx/jacquard/*/*_grasps.txt; do seed jacquard "$(basename "$f")" < "$f"; done
pair $fx/clutter/annotations/rgb_0000_annotations.txt $fx/clutter/annotations/rgb_0001_annotations.txt | seed clutter 0
{ printf '\0\0'; cat $fx/cornell/01/pcd0101.txt; } | seed pcd 640x480
{ printf '\x07\x05'; cat $fx/cornell/01/pcd0101.txt; } | seed pcd small
for f in $fx/predictions/*.csv; do seed predictions "$(basename "$f")" < "$f"; done
for f in configs/*.toml; do seed config "$(basename "$f")" < "$f"; done
for f in $(find $fx -name '*.png' -o -name '*.tiff'); do seed images "$(basename "$f")" < "$f"; done
python3 -c 'import struct,sys; sys.stdout.buffer.write(struct.pack("<10d",320,240,0.5,40,20,300,250,-0.3,50,15))' | seed geometry 0
for f in $(find $fx/ocid -path '*Annotations/*.txt'); do seed ocid "$(basename "$f")" < "$f"; done
for f in $fx/grasp-anything/grasp_label_positive/*.pt; do seed grasp_anything "$(basename "$f")" < "$f"; done
pair $fx/vmrd/Grasps/00001.txt $fx/vmrd/Annotations/00001.xml | seed vmrd 0
for f in $(find $fx/graspnet -name '*.npy'); do seed graspnet "$(echo "$f" | tr / _)" < "$f"; done
[ -f ../shared/datasets/grasp-anything-splits/unseen.obj ] && seed lists unseen < ../shared/datasets/grasp-anything-splits/unseen.obj
$cfra dataset index $fx/vmrd -o "$work/vmrd.cfra-index" > /dev/null && seed index vmrd < "$work/vmrd.cfra-index"
printf '0 -1 0 0.5\n-1 0 0 0.1\n0 0 -1 0.9\n0 0 0 1\n' > "$work/pose.txt"
for f in $fx/cameras/*; do pair "$f" "$work/pose.txt" | seed camera "$(basename "$f")"; done

# A tiny trained run gives a checkpoint, its log, maps (npz) and a split file.
$cfra synth --layout cornell --images 8 --no-point-clouds --seed 1 -o "$work/data" > /dev/null
$cfra split --dataset "$work/data" --mode image-wise --seed 1 -o "$work/split.json" > /dev/null
seed split json < "$work/split.json"
$cfra train --dataset "$work/data" --split "$work/split.json" --preset tiny --epochs 1 --batch 4 \
  --seed 0 -o "$work/run" > /dev/null 2>&1
pair "$work/run/best.json" "$work/run/best.safetensors" | seed checkpoint best
pair "$work/run/log.csv" /dev/null | seed checkpoint log
rgb=$(find "$work/data" -name '*r.png' | sort | head -1)
$cfra predict --model "$work/run" "$rgb" --maps "$work/maps.npz" > /dev/null
seed npz maps < "$work/maps.npz"
if python3 -c 'import torch' 2> /dev/null; then
  python3 - "$work" <<'PY'
import sys, torch
out = sys.argv[1]
sd = {"conv.weight": torch.arange(6, dtype=torch.float32).reshape(2, 3), "bn.num_batches_tracked": torch.tensor(3)}
torch.save(sd, f"{out}/zip.pt")
torch.save(sd, f"{out}/legacy.pt", _use_new_zipfile_serialization=False)
PY
  seed torch zip < "$work/zip.pt"
  seed torch legacy < "$work/legacy.pt"
fi

run_one() {
  local t=$1 log=fuzz/logs/$1.log
  mkdir -p fuzz/logs "fuzz/artifacts/$t" "$corpus/$t"
  local start=$SECONDS
  # -timeout: an input taking over 10 s is a hang; -rss_limit_mb/-malloc_limit_mb: an input needing over
  # 2 GiB is a blow-up (the limits in src/limits.rs keep every accepted input far below).
  cargo +nightly fuzz run "$t" "$corpus/$t" -- -max_total_time=$((minutes * 60)) -timeout=10 \
    -rss_limit_mb=2048 -malloc_limit_mb=2048 -print_final_stats=1 > "$log" 2>&1 || true
  local runs findings
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  findings=$(find "fuzz/artifacts/$t" -type f | wc -l)
  printf '| %s | %s | %.1f | %s |\n' "$t" "${runs:-?}" "$(awk "BEGIN{print ($SECONDS - $start) / 60}")" "$findings"
}
export -f run_one
export minutes corpus
cargo +nightly fuzz build > /dev/null
printf '| target | executions | minutes | findings |\n|---|---|---|---|\n' | tee fuzz/summary.md
printf '%s\n' "${targets[@]}" | xargs -P "$jobs" -I{} bash -c 'run_one {}' | tee -a fuzz/summary.md
