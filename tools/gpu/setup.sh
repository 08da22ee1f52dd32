#!/usr/bin/env bash
# Installs what `cargo build --release --features cuda` needs, on a machine with or without a GPU, from
# the package registries only, into one folder (default .cuda/ here; nothing system-wide):
# - NVIDIA's CUDA 13.0 compiler, headers and link libraries as Python wheels (nvcc, cicc, the runtime,
#   CCCL, NVRTC, cuBLAS, cuRAND), pinned; 13.0 because it is the oldest CUDA 13, so it asks the least
#   of a GPU machine's driver (R580 or newer), and a version the `cudarc` crate knows;
# - libcuda (the driver's library, which the binary links against; at run time the machine's own driver
#   is used) from Debian's non-free `libcuda1` package, unpacked, not installed.
# Then prints the environment the build reads; `eval "$(tools/gpu/setup.sh)"` sets it. CUDA_COMPUTE_CAP
# (default 90, an H100/H200) tells candle's kernel build which GPU to compile for without asking one.
# Usage: tools/gpu/setup.sh [PREFIX]
set -euo pipefail
prefix=$(realpath -m "${1:-$(dirname "$0")/../../.cuda}")
cuda=$prefix/wheels/nvidia/cu13
if [ ! -x "$cuda/bin/nvcc" ] || [ ! -x "$cuda/nvvm/bin/cicc" ]; then
  rm -rf "$prefix/wheels"
  # One pip call: `--target` skips a package whose top folder (nvidia/) already exists.
  python3 -m pip install --quiet --no-deps --target "$prefix/wheels" \
    nvidia-cuda-nvcc==13.0.88 nvidia-nvvm==13.0.88 nvidia-cuda-crt==13.0.88 \
    nvidia-cuda-runtime==13.0.96 nvidia-cuda-cccl==13.0.85 nvidia-cuda-nvrtc==13.0.88 \
    nvidia-cublas==13.0.2.14 nvidia-curand==10.4.0.35 >&2
fi
lib=$prefix/lib
mkdir -p "$lib"
if ! ls "$lib"/libcuda.so.* > /dev/null 2>&1; then
  # A private apt configuration: reads Debian's non-free index without touching the system's sources.
  apt=$prefix/apt
  mkdir -p "$apt/lists/partial" "$apt/cache/archives/partial"
  codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
  echo "deb http://deb.debian.org/debian $codename non-free" > "$apt/sources.list"
  opts=(-o "Dir::Etc::SourceList=$apt/sources.list" -o "Dir::Etc::SourceParts=/dev/null"
    -o "Dir::State::Lists=$apt/lists" -o "Dir::Cache=$apt/cache" -o "APT::Sandbox::User=root")
  apt-get "${opts[@]}" update -qq >&2
  (cd "$apt" && apt-get "${opts[@]}" download libcuda1 >&2)
  dpkg -x "$apt"/libcuda1_*.deb "$apt/root"
  cp -P "$(dirname "$(find "$apt/root" -name "libcuda.so.1" | head -1)")"/libcuda.so* "$lib/"
fi
# The link names (`-lcublas` looks for libcublas.so), pointing at the versioned files.
for f in "$cuda"/lib/lib*.so.* "$lib"/libcuda.so.1; do
  [ -e "$f" ] || continue
  base=$(basename "$f")
  ln -sfn "$f" "$lib/${base%%.so*}.so"
done
cat << ENV
export CUDA_HOME=$cuda
export PATH=$cuda/bin:\$PATH
export LIBRARY_PATH=$lib:$cuda/lib\${LIBRARY_PATH:+:\$LIBRARY_PATH}
export LD_LIBRARY_PATH=$cuda/lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}
export CUDA_COMPUTE_CAP=\${CUDA_COMPUTE_CAP:-90}
ENV
