#!/usr/bin/env bash
# The GPU check: everything docs/gpu.md asks of a CUDA device, in one run that prints one table.
#
#   tools/gpu/check.sh prepare      on a machine with the registries (this project's CPU machine): builds
#                                   the `cuda` binary (tools/gpu/setup.sh, then cargo) into .gpu-check/
#   tools/gpu/check.sh run [DEVICE] on the GPU machine (default DEVICE cuda; `cpu` rehearses the script
#                                   anywhere with the plain release build): uses .gpu-check/cfra (or
#                                   its .xz, when the binary is over the device tool's carry limit), or
#                                   builds it where cargo and the CUDA toolkit are there; CFRA_BIN
#                                   names another binary
#
# `run` does, on DEVICE, with generated Cornell-layout data (48 pictures, 36 train / 12 test):
#   1. training: CFRA (paper preset, 224) two epochs, GR-ConvNet (channel size 32) and GG-CNN (300) one
#      epoch each, every one through `cfra train --device DEVICE`;
#   2. parity: each trained network's maps of one random batch (`cfra maps`) on DEVICE, on the CPU (the
#      fast kernels) and from the PyTorch twin on DEVICE (tools/torch/maps.py); the largest
#      differences, target 1e-3;
#   3. speed: `cfra bench --device DEVICE --batch 16 --json` beside `tools/torch/bench.py --device DEVICE
#      --batch 16` for each of the three (same GPU, same run): forward batch 1, forward batch 16 per image,
#      a training step at batch 16; targets: forward batch 1 no slower than PyTorch eager, the step at
#      most 1.5x PyTorch's;
# and prints the table (also written to $OUT/gpu-check.md where OUT is set, with the JSON beside it).
# CHECK_RUNS (default 10) sets the timed runs of each speed figure.
# The machine needs python3 with torch and numpy, and an NVIDIA driver (R580+ for the CUDA 13 build).
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$PWD
case "${1:-}" in
prepare)
  eval "$(tools/gpu/setup.sh)"
  CARGO_TARGET_DIR=target/cuda cargo build --locked --release --features cuda
  rm -rf .gpu-check
  mkdir -p .gpu-check
  cp target/cuda/release/cfra .gpu-check/cfra
  strip .gpu-check/cfra 2> /dev/null || true
  # The device tool carries at most 64 MiB: a larger binary travels compressed.
  if [ "$(stat -c %s .gpu-check/cfra)" -gt $((56 << 20)) ]; then
    xz -T0 -9 .gpu-check/cfra
  fi
  ls -la .gpu-check
  echo "carry .gpu-check to the GPU machine and run: tools/gpu/check.sh run" >&2
  exit 0
  ;;
run) device=${2:-cuda} ;;
*)
  awk 'NR > 1 && /^#/ { print; next } NR > 1 { exit }' "$0" >&2
  exit 2
  ;;
esac

started=$(date +%s)
work=$(mktemp -d)
out=${OUT:-$work/out}
mkdir -p "$out"
bin=${CFRA_BIN:-}
if [ -z "$bin" ]; then
  if [ "$device" = cpu ]; then
    cargo build --release --quiet
    bin=$root/target/release/cfra
  elif [ -x .gpu-check/cfra ]; then
    bin=$root/.gpu-check/cfra
  elif [ -f .gpu-check/cfra.xz ]; then
    xz -dc .gpu-check/cfra.xz > "$work/cfra"
    chmod +x "$work/cfra"
    bin=$work/cfra
  elif command -v cargo > /dev/null; then
    CARGO_TARGET_DIR=target/cuda cargo build --locked --release --features cuda
    bin=$root/target/cuda/release/cfra
  else
    echo "no .gpu-check/cfra and no cargo: run 'tools/gpu/check.sh prepare' where the registries are, and carry .gpu-check" >&2
    exit 1
  fi
fi
# The CUDA libraries the binary links (cuBLAS, cuRAND, NVRTC) from the machine's Python NVIDIA packages.
nvlibs=$(python3 - << 'EOF'
import glob, os
try:
    import nvidia
    print(":".join(sorted({os.path.dirname(p) for d in nvidia.__path__ for p in glob.glob(os.path.join(d, "**", "lib*.so*"), recursive=True)})))
except ImportError:
    print("")
EOF
)
export LD_LIBRARY_PATH=${nvlibs}${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
# The driver's libcuda, where containers mount it.
for d in /usr/local/nvidia/lib64 /usr/local/nvidia/lib /usr/lib/x86_64-linux-gnu; do
  if [ -e "$d/libcuda.so.1" ]; then export LD_LIBRARY_PATH=$LD_LIBRARY_PATH:$d; fi
done
if ldd "$bin" | grep "not found" >&2; then
  echo "$bin lacks the libraries above" >&2
  exit 1
fi
gpu=cpu
if [ "$device" != cpu ]; then
  gpu=$(nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | head -1)
fi
echo "device: $device ($gpu); binary: $bin" >&2
"$bin" --version >&2

ds=$work/ds
"$bin" synth --layout cornell --images 48 --no-point-clouds --seed 1 -o "$ds" > /dev/null
"$bin" split --dataset "$ds" --mode image-wise --test-fraction 0.25 -o "$work/split.json" > /dev/null

declare -A size=([cfra]=224 [grconvnet]=224 [ggcnn]=300)
declare -A epochs=([cfra]=2 [grconvnet]=1 [ggcnn]=1)
for arch in cfra grconvnet ggcnn; do
  echo "== train $arch on $device" >&2
  "$bin" train --dataset "$ds" --split "$work/split.json" --arch "$arch" --input-size "${size[$arch]}" \
    --epochs "${epochs[$arch]}" --device "$device" -o "$work/run-$arch" --json > "$out/train-$arch.json"
  python3 - "$work/x-$arch.npz" "${size[$arch]}" << 'EOF'
import sys
import numpy as np
s = int(sys.argv[2])
np.savez(sys.argv[1], x=np.random.default_rng(5).standard_normal((2, 3, s, s)).astype(np.float32))
EOF
  for on in "$device" cpu; do
    "$bin" maps --model "$work/run-$arch" "$work/x-$arch.npz" -o "$work/maps-$arch-$on.npz" \
      --device "$on" --overwrite > /dev/null
  done
  python3 tools/torch/maps.py "$work/run-$arch/best.safetensors" "$work/x-$arch.npz" \
    "$work/maps-$arch-torch.npz" --device "$device"
  echo "== bench $arch on $device" >&2
  "$bin" bench --device "$device" --arch "$arch" --batch 16 --runs "${CHECK_RUNS:-10}" --json --scratch "$work/bench" \
    > "$out/bench-cfra-$arch.json"
  python3 tools/torch/bench.py --device "$device" --arch "$arch" --batch 16 --runs "${CHECK_RUNS:-10}" \
    --threads "$(nproc)" --json > "$out/bench-torch-$arch.json"
done

python3 - "$work" "$out" "$device" "$gpu" "$(( $(date +%s) - started ))" << 'EOF'
import json, sys
import numpy as np
work, out, device, gpu, seconds = sys.argv[1:]
archs = ["cfra", "grconvnet", "ggcnn"]
lines = [f"# GPU check: {device} ({gpu})", "", "| network | figure | cfra | PyTorch | cfra / PyTorch | target |", "|---|---|---|---|---|---|"]
ok = True
for a in archs:
    maps = {k: np.load(f"{work}/maps-{a}-{k}.npz")["y"] for k in (device, "cpu", "torch")}
    vs_torch = float(np.abs(maps[device] - maps["torch"]).max())
    vs_cpu = float(np.abs(maps[device] - maps["cpu"]).max())
    lines.append(f"| {a} | maps on {device} vs the twin on {device}, largest difference | {vs_torch:.2e} | | | <= 1e-3 |")
    lines.append(f"| {a} | maps on {device} vs the CPU kernels, largest difference | {vs_cpu:.2e} | | | <= 1e-3 |")
    ok &= vs_torch <= 1e-3 and vs_cpu <= 1e-3
    train = json.load(open(f"{out}/train-{a}.json"))
    lines.append(f"| {a} | training, {train['epochs']} epoch(s), {train['steps']} steps | {train['seconds']:.1f} s | | | finishes |")
    c = json.load(open(f"{out}/bench-cfra-{a}.json"))["speed"][0]
    t = json.load(open(f"{out}/bench-torch-{a}.json"))
    for key, label, unit, target in [
        ("forward_b1_ms", "forward, batch 1", "ms", 1.0),
        ("forward_batch_ms_per_image", "forward, batch 16, per image", "ms", None),
        ("train_step_batch_s", "training step, batch 16", "s", 1.5),
    ]:
        ratio = c[key] / t[key]
        met = "" if target is None else (f"<= {target}x: " + ("met" if ratio <= target else "NOT met"))
        ok &= target is None or ratio <= target
        lines.append(f"| {a} | {label} | {c[key]:.4g} {unit} | {t[key]:.4g} {unit} | {ratio:.2f}x | {met} |")
lines += ["", f"All targets met: {'yes' if ok else 'no'}. The check took {seconds} s."]
text = "\n".join(lines)
print(text)
open(f"{out}/gpu-check.md", "w").write(text + "\n")
EOF
