"""onnxruntime's CPU forward time of each network cfra exports, beside cfra's own kernels, in the same
run with the same threads: `cfra bench --json --onnx DIR` times CFRA's four variants (paper preset,
224 x 224), GR-ConvNet (224) and GG-CNN and GG-CNN2 (300), RGB input, and writes each as an ONNX file of
the same weights; then tools/onnx/run.py runs each file in onnxruntime (CPU provider, intra-op threads =
cfra's) on random input at batch 1 and 8, medians of N runs after a warm-up. Prints a table (or one JSON
object with --json) with each file's size; tools/bench/report.py puts it into docs/performance.md.

  python3 tools/bench/onnx_speed.py [--cfra BIN] [--runs N] [--json]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def cfra_bench(cfra, runs, onnx_dir, extra):
    out = subprocess.run(
        [cfra, "bench", "--json", "--runs", str(runs), "--onnx", onnx_dir] + extra,
        check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out)["speed"]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--cfra", default=os.path.join(ROOT, "target/release/cfra"))
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        speeds = cfra_bench(args.cfra, args.runs, tmp, ["--variants", "all"])
        for arch in ["grconvnet", "ggcnn", "ggcnn2"]:
            speeds += cfra_bench(args.cfra, args.runs, tmp, ["--arch", arch])
        jobs = []
        rng = np.random.default_rng(7)
        for s in speeds:
            for batch in (1, 8):
                x = os.path.join(tmp, f"x-{s['input_size']}-{batch}.npz")
                if not os.path.exists(x):
                    values = rng.uniform(-1, 1, (batch, 3, s["input_size"], s["input_size"]))
                    np.savez(x, x=values.astype(np.float32))
                out = os.path.join(tmp, f"{os.path.basename(s['onnx_file'])}-{batch}.npz")
                jobs.append({"model": s["onnx_file"], "x": x, "out": out, "threads": s["threads"],
                             "repeat": args.runs})
        job_file = os.path.join(tmp, "jobs.json")
        json.dump(jobs, open(job_file, "w"))
        subprocess.run([sys.executable, os.path.join(ROOT, "tools/onnx/run.py"), job_file], check=True)
        for k, s in enumerate(speeds):
            ort_ms = []
            for batch, job in zip((1, 8), jobs[2 * k : 2 * k + 2]):
                seconds = np.load(job["out"])["seconds"]
                ort_ms.append(statistics.median(seconds.tolist()) * 1000.0 / batch)
            rows.append({
                "arch": s["arch"], "variant": s["variant"], "input_size": s["input_size"],
                "threads": s["threads"], "onnx_mb": s["onnx_bytes"] / 1e6,
                "cfra_b1_ms": s["forward_b1_ms"], "onnxruntime_b1_ms": ort_ms[0],
                "cfra_b8_ms_per_image": s["forward_b8_ms_per_image"], "onnxruntime_b8_ms_per_image": ort_ms[1],
            })
    if args.json:
        print(json.dumps({"rows": rows}))
        return
    for line in table(rows):
        print(line)


def table(rows):
    lines = [
        "| network | input | file | batch 1: cfra | onnxruntime | batch 8, per image: cfra | onnxruntime |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = r["arch"] if r["arch"] != "cfra" else f"cfra {r['variant']}"
        lines.append(
            f"| {name} | {r['input_size']} | {r['onnx_mb']:.2f} MB | {r['cfra_b1_ms']:.1f} ms | "
            f"{r['onnxruntime_b1_ms']:.1f} ms | {r['cfra_b8_ms_per_image']:.1f} ms | {r['onnxruntime_b8_ms_per_image']:.1f} ms |"
        )
    return lines


if __name__ == "__main__":
    main()
