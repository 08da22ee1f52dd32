#!/usr/bin/env python3
"""A sitting beside PyTorch: alternating rounds of `cfra bench --json` (one or more builds) and
`tools/torch/bench.py --json` on one machine, then the table of medians, ratios and the CPU targets.

    python3 tools/bench/sitting.py run OUT --cfra BIN [--cfra BIN ...] [--rounds 3] [--runs 5]
        [--threads 2] [--preset paper] [--variants all] [--grconvnet-channels 32 | --no-grconvnet]
    python3 tools/bench/sitting.py table OUT [--json]

`run` does, round by round: each build's `cfra bench` for the CFRA variants, then for GR-ConvNet at the
channel size given; then the PyTorch twin for each variant and for GR-ConvNet. Every run's JSON goes to its
own file in OUT (written whole, then renamed into place), so a sitting that is killed resumes where it
stopped when the same command runs again: runs whose file is there are not repeated. OUT's
`sitting.json` records the settings; `run` refuses an OUT made with other settings, and never removes or
rewrites a file that is there.

`table` prints, for every network and figure, each side's value in every round, the medians, the ratio
of each build's median to PyTorch's, and the target that figure has (the full network: forward at most
0.6x, the training step 0.8x; the ablations and GR-ConvNet 0.7x and 0.9x); then the medians of the data
figures and the GEMM rate, build by build. `--json` prints the same as one object.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
TORCH_BENCH = os.path.join(HERE, "..", "torch", "bench.py")
FIGURES = ("forward_b1_ms", "forward_b8_ms_per_image", "train_step_b8_s")
VARIANTS = ("full", "no-cf", "no-fr", "no-ra")
# The targets of the fast-CPU work: (forward, training step), at most this times PyTorch's time.
TARGETS = {"full": (0.6, 0.8), "other": (0.7, 0.9)}


def target(network, figure):
    forward, train = TARGETS["full" if network == "full" else "other"]
    return train if figure == "train_step_b8_s" else forward


def plan(s):
    """The runs of one round in order: (file name without the round, command)."""
    runs = []
    variants = list(VARIANTS) if s["variants"] == "all" else s["variants"].split(",")
    common = ["--json", "--runs", str(s["runs"]), "--preset", s["preset"]]
    for i, binary in enumerate(s["cfra"], 1):
        runs.append((f"cfra{i}-cfra", [binary, "bench", *common, "--variants", ",".join(variants)]))
        if s["grconvnet_channels"]:
            gr = ["--arch", "grconvnet", "--channel-size", str(s["grconvnet_channels"])]
            runs.append((f"cfra{i}-grconvnet", [binary, "bench", *common, *gr]))
    torch = [sys.executable, TORCH_BENCH, *common, "--threads", str(s["threads"])]
    for v in variants:
        runs.append((f"torch-{v}", [*torch, "--variant", v]))
    if s["grconvnet_channels"]:
        gr = ["--arch", "grconvnet", "--channel-size", str(s["grconvnet_channels"])]
        runs.append(("torch-grconvnet", [*torch, *gr]))
    return runs


def write_whole(path, text):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def run(args):
    settings = {
        "cfra": [os.path.abspath(b) for b in args.cfra],
        "rounds": args.rounds,
        "runs": args.runs,
        "threads": args.threads,
        "preset": args.preset,
        "variants": args.variants,
        "grconvnet_channels": 0 if args.no_grconvnet else args.grconvnet_channels,
    }
    for b in settings["cfra"]:
        if not os.access(b, os.X_OK):
            sys.exit(f"sitting: --cfra {b}: not an executable file")
    os.makedirs(args.out, exist_ok=True)
    record = os.path.join(args.out, "sitting.json")
    if os.path.exists(record):
        with open(record) as f:
            before = json.load(f)
        if {k: v for k, v in before.items() if k != "rounds"} != {k: v for k, v in settings.items() if k != "rounds"}:
            sys.exit(f"sitting: {record} was made with other settings ({before}); use another folder")
    write_whole(record, json.dumps(settings, indent=1) + "\n")
    env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
    todo = [(r, name, cmd) for r in range(1, args.rounds + 1) for name, cmd in plan(settings)]
    done = 0
    for k, (r, name, cmd) in enumerate(todo, 1):
        path = os.path.join(args.out, f"r{r}-{name}.json")
        if os.path.exists(path):
            continue
        t0 = time.time()
        p = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if p.returncode != 0:
            sys.exit(f"sitting: round {r}, {name} failed ({' '.join(cmd)}):\n{p.stderr[-2000:]}")
        try:
            json.loads(p.stdout)
        except json.JSONDecodeError as e:
            sys.exit(f"sitting: round {r}, {name} printed no JSON ({e}): {p.stdout[-500:]}")
        write_whole(path, p.stdout)
        done += 1
        print(f"[{k}/{len(todo)}] round {r} {name}: {time.time() - t0:.1f} s", file=sys.stderr, flush=True)
    print(f"sitting: {done} runs made, {len(todo) - done} were there; `sitting.py table {args.out}`", file=sys.stderr)


def load(out):
    record = os.path.join(out, "sitting.json")
    if not os.path.exists(record):
        sys.exit(f"sitting: {record} is missing: not a sitting folder (`sitting.py run` makes one)")
    with open(record) as f:
        s = json.load(f)
    rounds = {}
    for r in range(1, s["rounds"] + 1):
        got = {}
        for name, _ in plan(s):
            path = os.path.join(out, f"r{r}-{name}.json")
            if os.path.exists(path):
                with open(path) as f:
                    got[name] = json.load(f)
        # A round counts only when it is whole: every side saw the same stretch of the machine.
        if len(got) == len(plan(s)):
            rounds[r] = got
    return s, rounds


def cfra_figures(run_json, network):
    for speed in run_json["speed"]:
        if network == "grconvnet" or speed["variant"] == network:
            return speed


def table(s, rounds):
    builds = len(s["cfra"])
    variants = list(VARIANTS) if s["variants"] == "all" else s["variants"].split(",")
    networks = variants + (["grconvnet"] if s["grconvnet_channels"] else [])
    rows = []
    for network in networks:
        kind = "grconvnet" if network == "grconvnet" else "cfra"
        for figure in FIGURES:
            torch = [rounds[r][f"torch-{network}"][figure] for r in sorted(rounds)]
            cfra = [
                [cfra_figures(rounds[r][f"cfra{i}-{kind}"], network)[figure] for r in sorted(rounds)]
                for i in range(1, builds + 1)
            ]
            ratios = [statistics.median(c) / statistics.median(torch) for c in cfra]
            rows.append(
                {
                    "network": network,
                    "figure": figure,
                    "cfra": cfra,
                    "pytorch": torch,
                    "ratio": ratios,
                    "target": target(network, figure),
                    "met": [x <= target(network, figure) for x in ratios],
                }
            )
    data = []
    for i in range(1, builds + 1):
        runs = [rounds[r][f"cfra{i}-cfra"] for r in sorted(rounds)]
        figures = {k: statistics.median(run["data"][k] for run in runs) for k in runs[0]["data"] if k != "threads"}
        if all("gemm_gflops" in run for run in runs):
            figures["gemm_gflops"] = statistics.median(run["gemm_gflops"] for run in runs)
        data.append(figures)
    return {"settings": s, "rounds": sorted(rounds), "rows": rows, "data": data, "machine": machine(s, rounds)}


def machine(s, rounds):
    """What each side says of the CPU in the sitting's first whole round (older builds say nothing:
    None): the CPU's model and extensions, each build's kernel path, PyTorch's CPU capability."""
    if not rounds:
        return None
    first = rounds[min(rounds)]
    builds = [first[f"cfra{i}-cfra"].get("machine") for i in range(1, len(s["cfra"]) + 1)]
    known = next((b for b in builds if b), {})
    torch = next(iter(v for k, v in sorted(first.items()) if k.startswith("torch-")), {})
    return {
        "cpu": known.get("cpu"),
        "features": known.get("features"),
        "kernel_paths": [b.get("kernel_path") if b else None for b in builds],
        "pytorch_capability": torch.get("cpu_capability"),
    }


def markdown(t):
    builds = len(t["settings"]["cfra"])
    fmt = lambda f, v: f"{v:.3f}" if f == "train_step_b8_s" else f"{v:.1f}"
    out = [f"Rounds {', '.join(map(str, t['rounds']))}; builds: " + "; ".join(f"{i}: {b}" for i, b in enumerate(t["settings"]["cfra"], 1))]
    m = t["machine"]
    if m:
        unknown = lambda v: "not recorded" if v is None else v
        features = " ".join(m["features"]) if m["features"] is not None else "not recorded"
        paths = ", ".join(f"{i}: {unknown(p)}" for i, p in enumerate(m["kernel_paths"], 1))
        out.append(f"CPU {unknown(m['cpu'])} ({features}); cfra's kernel path {paths}; PyTorch's CPU capability {unknown(m['pytorch_capability'])}")
    out.append("")
    head = "| network | figure | " + " | ".join(f"build {i}" for i in range(1, builds + 1)) + " | PyTorch | "
    head += " | ".join(f"{i} / PyTorch" for i in range(1, builds + 1)) + " | target |"
    out += [head, "|" + "---|" * (4 + 2 * builds)]
    for row in t["rows"]:
        f = row["figure"]
        cells = [", ".join(fmt(f, v) for v in c) for c in row["cfra"]]
        ratios = [f"{x:.2f}x" + ("" if m else " (not met)") for x, m in zip(row["ratio"], row["met"])]
        torch = ", ".join(fmt(f, v) for v in row["pytorch"])
        out.append(f"| {row['network']} | {f} | " + " | ".join(cells) + f" | {torch} | " + " | ".join(ratios) + f" | {row['target']}x |")
    out += ["", "| data figure (median) | " + " | ".join(f"build {i}" for i in range(1, builds + 1)) + " |", "|---|" + "---|" * builds]
    for k in t["data"][0]:
        out.append(f"| {k} | " + " | ".join(f"{d[k]:.4g}" for d in t["data"]) + " |")
    return "\n".join(out)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run (or resume) a sitting")
    r.add_argument("out")
    r.add_argument("--cfra", action="append", required=True, help="a cfra binary (repeat for several builds)")
    r.add_argument("--rounds", type=int, default=3)
    r.add_argument("--runs", type=int, default=5)
    r.add_argument("--threads", type=int, default=2)
    r.add_argument("--preset", default="paper")
    r.add_argument("--variants", default="all")
    r.add_argument("--grconvnet-channels", type=int, default=32)
    r.add_argument("--no-grconvnet", action="store_true")
    t = sub.add_parser("table", help="the table of a sitting's whole rounds")
    t.add_argument("out")
    t.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.command == "run":
        if args.rounds < 1 or args.runs < 1 or args.threads < 1:
            ap.error("--rounds, --runs and --threads take 1 or more")
        run(args)
        return
    s, rounds = load(args.out)
    if not rounds:
        sys.exit(f"sitting: {args.out} has no whole round yet")
    result = table(s, rounds)
    print(json.dumps(result, indent=1) if args.json else markdown(result))


if __name__ == "__main__":
    main(sys.argv[1:])
