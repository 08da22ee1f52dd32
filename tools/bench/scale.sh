#!/usr/bin/env bash
# The quick reproduction's wall time four ways on this machine, in one sitting: all stages in one process
# (the plain command), one stage at a time as its own process (--jobs 1), two at a time (--jobs 2), and as
# Slurm jobs through the local one-node cluster (tools/slurm/local-cluster.sh start, as root). Checks that
# the four give the same numbers (results.json without its timing fields), prints a markdown table and
# writes it to docs/scale-benchmark.md.
#
# Usage: tools/bench/scale.sh [CONFIG]   (default: the embedded --quick configuration; SCALE_KEEP=DIR keeps
# the --jobs 1 output folder there, for its report)
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release --locked -q
bin=$PWD/target/release/cfra
work=$(mktemp -d)
source_args=(--quick)
label="the quick reproduction (configs/quick.toml)"
if [ $# -ge 1 ]; then
    source_args=(--config "$(realpath "$1")")
    label="$1"
fi
stages=$("$bin" reproduce "${source_args[@]}" -o "$work/plan" --plan --json \
    | python3 -c 'import json,sys; print(len(json.load(sys.stdin)["stages"]))')

now() { date +%s.%N; }
declare -A wall
start=$(now)
"$bin" reproduce "${source_args[@]}" -o "$work/serial" >"$work/serial.out" 2>"$work/serial.err"
wall[serial]=$(python3 -c "print(f'{$(now) - $start:.0f}')")
echo "one process: ${wall[serial]} s" >&2
for jobs in 1 2; do
    start=$(now)
    "$bin" reproduce "${source_args[@]}" -o "$work/jobs$jobs" --jobs "$jobs" >"$work/jobs$jobs.out" 2>"$work/jobs$jobs.err"
    wall[jobs$jobs]=$(python3 -c "print(f'{$(now) - $start:.0f}')")
    echo "--jobs $jobs: ${wall[jobs$jobs]} s" >&2
done
slurm_row="| Slurm (local one-node cluster, 2 CPUs) | not run: no cluster (tools/slurm/local-cluster.sh start) | |"
if sinfo -h -o '%T' 2>/dev/null | grep -Eq 'idle|mixed|alloc'; then
    start=$(now)
    "$bin" reproduce "${source_args[@]}" -o "$work/slurm" --slurm --submit >"$work/slurm.out"
    until "$bin" reproduce "${source_args[@]}" -o "$work/slurm" --status --json \
        | python3 -c 'import json,sys; s=json.load(sys.stdin)["stages"]; sys.exit(0 if s[-1]["state"]=="done" else 1)'; do
        if squeue -h -t all -o '%T' | grep -Eq 'FAILED|CANCELLED|TIMEOUT'; then
            echo "a Slurm job failed; logs in $work/slurm/slurm/" >&2
            exit 1
        fi
        sleep 2
    done
    wall[slurm]=$(python3 -c "print(f'{$(now) - $start:.0f}')")
    echo "Slurm: ${wall[slurm]} s" >&2
fi
same=$(python3 - "$work" <<'PY'
import json, os, sys
work = sys.argv[1]
def numbers(name):
    path = os.path.join(work, name, "results.json")
    if not os.path.exists(path):
        return None
    rows = json.load(open(path))["rows"]
    for r in rows:
        r.pop("ms_per_image", None)
        r.pop("computed", None)
    return rows
base = numbers("jobs1")
others = [n for n in ("serial", "jobs2", "slurm") if numbers(n) is not None]
print("yes" if all(numbers(n) == base for n in others) else "NO: " + ", ".join(n for n in others if numbers(n) != base))
PY
)
if [ -n "${wall[slurm]:-}" ]; then
    slurm_row="| Slurm (local one-node cluster, 2 CPUs, one CPU a job) | ${wall[slurm]} s | $(python3 -c "print(f'{${wall[jobs1]}/${wall[slurm]}:.2f}x')") |"
fi
cpu=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')
table=$(cat <<MD
# Benchmark: one reproduction four ways

Written by \`tools/bench/scale.sh\` on $(nproc) cores ($cpu), build
$("$bin" --version | cut -d' ' -f2-). The same $stages stages of $label, each run from nothing into a new
output folder; wall time from the command's start to its report. The same numbers in all four
(results.json without \`ms_per_image\` and \`computed\`): $same.

| how | wall time | speed-up over --jobs 1 |
|---|---|---|
| one process (no \`--jobs\`: every stage in order, all cores) | ${wall[serial]} s | $(python3 -c "print(f'{${wall[jobs1]}/${wall[serial]}:.2f}x')") |
| \`--jobs 1\` (one stage process at a time, all cores) | ${wall[jobs1]} s | 1.00x |
| \`--jobs 2\` (two at a time, one thread each) | ${wall[jobs2]} s | $(python3 -c "print(f'{${wall[jobs1]}/${wall[jobs2]}:.2f}x')") |
$slurm_row
MD
)
echo "$table"
echo "$table" >docs/scale-benchmark.md
if [ -n "${SCALE_KEEP:-}" ]; then
    mv "$work/jobs1" "$SCALE_KEEP"
fi
rm -rf "$work"
