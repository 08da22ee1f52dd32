#!/usr/bin/env bash
# The CPU check: the fast-CPU targets measured on another machine (an AVX-512 one, say the CPU of a lent
# device machine) in one run that writes one report.
#
#   tools/bench/cpu-check.sh prepare   where cargo and the registries are: the release `cfra` and the
#                                      kernels' two test binaries (crates/cfra-kernels/tests/kernels.rs,
#                                      op by op, and tests/kernels.rs, the whole networks) into
#                                      .cpu-check/, each compressed with xz when they are over the
#                                      device tool's carry limit
#   tools/bench/cpu-check.sh run       on the machine to measure (carry .cpu-check there): uses
#                                      .cpu-check/ (CHECK_BIN, CHECK_KERNELS and CHECK_NETWORKS name
#                                      other binaries)
#
# `run` does, pinned to CHECK_CPUS (a comma-separated list, one thread a CPU; default: the first two
# CPUs the process may use, as the targets are set at 2 threads; not pinned where there is no taskset):
#   1. the machine: the CPU's model and vector extensions and the kernel path `cfra bench` takes;
#   2. the kernels against candle's ops, once on every path the CPU has (CFRA_KERNEL_PATH set to each:
#      avx512, avx2, portable), so each path's maps and gradients are checked on the machine itself;
#   3. a sitting beside PyTorch (tools/bench/sitting.py: CHECK_ROUNDS alternating rounds, default 2, of
#      `cfra bench --json`, on an AVX-512 CPU twice, on the default path (AVX2) and with
#      CFRA_KERNEL_PATH=avx512 as a second build, unless CHECK_AVX512_PATH=0, so that the choice of
#      path is measured on every such CPU, and tools/torch/bench.py for the CFRA variants
#      CHECK_VARIANTS, default all,
#      and GR-ConvNet at channel size CHECK_GRCONVNET, default 32, 0 for none; CHECK_PRESET, default
#      paper; CHECK_RUNS timed runs a figure, default 5), or where python3 has no torch and numpy,
#      `cfra bench --json` alone (the CFRA variants), and says so;
# and writes $OUT/cpu-check/ (OUT defaults to a new temporary folder): report.md (the machine, the
# kernel runs, the sitting's table with its ratios and targets), the sitting's files, and each step's
# output. A killed run started again with the same OUT resumes the sitting where it stopped.
# CHECK_KERNEL_FILTER passes a name filter to the kernel tests (a rehearsal runs a few of them).
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$PWD
case "${1:-}" in
prepare)
  cargo build --locked --release
  # A package's `kernels` test binary: the kernels op by op (crates/cfra-kernels) and the whole
  # networks on them (the root package's tests/kernels.rs).
  test_binary() {
    cargo test --locked --release -p "$1" --test kernels --no-run --message-format=json \
      | python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "kernels" and m.get("executable") \
            and m["manifest_path"].endswith(sys.argv[1]):
        print(m["executable"])' "$2"
  }
  kernels=$(test_binary cfra-kernels crates/cfra-kernels/Cargo.toml)
  networks=$(test_binary cfra "$root/Cargo.toml")
  rm -rf .cpu-check
  mkdir -p .cpu-check
  cp target/release/cfra .cpu-check/cfra
  cp "$kernels" .cpu-check/kernels
  cp "$networks" .cpu-check/networks
  strip .cpu-check/cfra .cpu-check/kernels .cpu-check/networks 2> /dev/null || true
  # The device tool carries at most 64 MiB with the working tree: larger binaries travel compressed.
  if [ "$(cat .cpu-check/cfra .cpu-check/kernels .cpu-check/networks | wc -c)" -gt $((48 << 20)) ]; then
    xz -T0 -9 .cpu-check/cfra .cpu-check/kernels .cpu-check/networks
  fi
  ls -la .cpu-check
  echo "carry .cpu-check to the machine and run: tools/bench/cpu-check.sh run" >&2
  exit 0
  ;;
run) ;;
*)
  awk 'NR > 1 && /^#/ { print; next } NR > 1 { exit }' "$0" >&2
  exit 2
  ;;
esac

work=$(mktemp -d)
out=${OUT:-$work/out}/cpu-check
mkdir -p "$out"
# A binary from .cpu-check, unpacked into the temporary folder when it travelled compressed.
unpacked() {
  if [ -x ".cpu-check/$1" ]; then
    echo "$root/.cpu-check/$1"
  elif [ -f ".cpu-check/$1.xz" ]; then
    xz -dc ".cpu-check/$1.xz" > "$work/$1"
    chmod +x "$work/$1"
    echo "$work/$1"
  else
    echo "cpu-check: no .cpu-check/$1: run 'tools/bench/cpu-check.sh prepare' where cargo is, and carry .cpu-check" >&2
    exit 1
  fi
}
bin=${CHECK_BIN:-$(unpacked cfra)}
kernels=${CHECK_KERNELS:-$(unpacked kernels)}
networks=${CHECK_NETWORKS:-$(unpacked networks)}
cpus=${CHECK_CPUS:-$(python3 -c 'import os; print(",".join(map(str, sorted(os.sched_getaffinity(0))[:2])))')}
pin=(taskset -c "$cpus")
pinning="pinned to CPUs $cpus"
if ! command -v taskset > /dev/null; then
  echo "cpu-check: no taskset here: not pinned, two threads a side all the same" >&2
  pin=()
  pinning="not pinned (no taskset)"
fi
threads=$(awk -F, '{ print NF }' <<< "$cpus")

# 1. The machine.
"${pin[@]}" env RAYON_NUM_THREADS="$threads" "$bin" bench --no-model --json > "$out/machine.json"
IFS=$'\t' read -r cpu features path available < <(python3 -c 'import json, sys
m = json.load(open(sys.argv[1]))["machine"]
print(m["cpu"] or "unknown", " ".join(m["features"]) or "none", m["kernel_path"], " ".join(m["kernel_paths"]), sep="\t")' "$out/machine.json")
echo "cpu-check: CPU $cpu, extensions $features, kernel path $path, CPUs $cpus" >&2

# 2. The kernels on every path the CPU has, widest first, as cfra lists them (the default path is AVX2
# on AVX-512 CPUs too).
read -r -a paths <<< "$available"
kernel_rows=()
kernel_failed=0
for p in "${paths[@]}"; do
  for suite in kernels networks; do
    log="$out/$suite-$p.log"
    t0=$(date +%s)
    if "${pin[@]}" env RAYON_NUM_THREADS="$threads" CFRA_KERNEL_PATH="$p" "${!suite}" ${CHECK_KERNEL_FILTER:-} > "$log" 2>&1; then
      verdict=passed
    else
      verdict=FAILED
      kernel_failed=1
    fi
    summary=$(grep -E '^test result:' "$log" | tail -1 || true)
    kernel_rows+=("| $p | $suite | $verdict | ${summary#test result: } | $(($(date +%s) - t0)) s |")
    echo "cpu-check: $suite on $p: $verdict (${summary:-no summary; see $log})" >&2
  done
done

# 3. Beside PyTorch.
builds=(--cfra "$bin")
if [ "${paths[0]}" = avx512 ] && [ "${CHECK_AVX512_PATH:-1}" != 0 ]; then
  # The same binary on the AVX-512 path, as a build of its own (kept in $out, so a resumed sitting
  # finds the same build).
  printf '#!/bin/sh\nCFRA_KERNEL_PATH=avx512 exec %q "$@"\n' "$bin" > "$out/cfra-avx512"
  chmod +x "$out/cfra-avx512"
  builds+=(--cfra "$out/cfra-avx512")
fi
if python3 -c 'import torch, numpy' 2> /dev/null; then
  gr=(--grconvnet-channels "${CHECK_GRCONVNET:-32}")
  [ "${CHECK_GRCONVNET:-32}" = 0 ] && gr=(--no-grconvnet)
  "${pin[@]}" python3 tools/bench/sitting.py run "$out/sitting" "${builds[@]}" --rounds "${CHECK_ROUNDS:-2}" \
    --runs "${CHECK_RUNS:-5}" --threads "$threads" --preset "${CHECK_PRESET:-paper}" \
    --variants "${CHECK_VARIANTS:-all}" "${gr[@]}"
  python3 tools/bench/sitting.py table "$out/sitting" > "$out/sitting.md"
  python3 tools/bench/sitting.py table "$out/sitting" --json > "$out/sitting.json"
  beside="$(cat "$out/sitting.md")"
else
  echo "cpu-check: python3 has no torch and numpy here: cfra's figures alone, no ratios" >&2
  "${pin[@]}" env RAYON_NUM_THREADS="$threads" "$bin" bench --json --runs "${CHECK_RUNS:-5}" \
    --preset "${CHECK_PRESET:-paper}" --variants "${CHECK_VARIANTS:-all}" > "$out/bench.json"
  beside="No PyTorch on this machine (python3 has no torch and numpy): cfra's own figures for the CFRA variants (bench.json), no ratios.

$(python3 -c 'import json, sys
print("| variant | forward_b1_ms | forward_b8_ms_per_image | train_step_b8_s |")
print("|---|---|---|---|")
for v in json.load(open(sys.argv[1]))["speed"]:
    print("| %s | %.1f | %.1f | %.3f |" % (v["variant"], v["forward_b1_ms"], v["forward_b8_ms_per_image"], v["train_step_b8_s"]))' "$out/bench.json")"
fi

{
  echo "# CPU check"
  echo
  echo "$(date -u +%Y-%m-%dT%H:%M:%SZ), $(uname -n); CPU $cpu; extensions: $features; cfra's kernel path: $path;"
  echo "$pinning, $threads threads a side; binary $bin ($("$bin" --version))."
  echo
  echo "## The kernels against candle's ops, path by path"
  echo
  echo "| path | tests of | verdict | tests | time |"
  echo "|---|---|---|---|---|"
  printf '%s\n' "${kernel_rows[@]}"
  echo
  echo "## Beside PyTorch"
  echo
  echo "$beside"
} > "$out/report.md.tmp"
mv "$out/report.md.tmp" "$out/report.md"
cat "$out/report.md"
echo "cpu-check: report in $out/report.md" >&2
exit "$kernel_failed"
