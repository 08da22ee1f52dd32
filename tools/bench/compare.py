#!/usr/bin/env python3
"""Side-by-side table of `cfra bench --json` runs of two builds (before and after a change).

Usage: tools/bench/compare.py BEFORE.json [BEFORE.json ...] -- AFTER.json [AFTER.json ...]
Each side may have several runs (interleaved with the other side's, so both see the same machine); the
table gives each figure's median over a side's runs and the ratio after / before. Prints markdown.
"""
import json
import statistics
import sys


def figures(run):
    out = {f"data: {k}": v for k, v in run["data"].items() if k != "threads"}
    for s in run.get("speed", []):
        label = f"{s['preset']} {s['variant']}"
        for k in ("forward_b1_ms", "forward_b8_ms_per_image", "train_step_b8_s"):
            out[f"{label}: {k}"] = s[k]
    if "gemm_gflops" in run:
        out["gemm_gflops"] = run["gemm_gflops"]
    return out


def main(argv):
    if "--" not in argv:
        sys.exit(__doc__)
    cut = argv.index("--")
    sides = [[figures(json.load(open(p))) for p in paths] for paths in (argv[:cut], argv[cut + 1 :])]
    names = [k for k in sides[0][0] if all(k in r for side in sides for r in side)]
    print(f"| figure | before (median of {len(sides[0])}) | after (median of {len(sides[1])}) | after / before |")
    print("|---|---|---|---|")
    for k in names:
        before = statistics.median(r[k] for r in sides[0])
        after = statistics.median(r[k] for r in sides[1])
        ratio = after / before if before else float("nan")
        print(f"| {k} | {before:.4g} | {after:.4g} | {ratio:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
