"""The dataset index at scale: a generated Grasp-Anything-layout dataset of N samples (annotations only,
`cfra synth --annotations-only`), then, each as its own `cfra` process with its wall time and peak memory
(the process's maximum resident set, from wait4):

  1. build the index (`cfra dataset index`: the folder walked, every label file read, the index written);
  2. open from the index (`cfra dataset index` again: the folder walked, the index read), median of 3;
  3. score one prediction a sample under grconvnet (`cfra eval --predictions`, reading the dataset from
     its index), median of 3; the predictions are each sample's first truth moved by 2 pixels (read from
     the `.pt` files here with zipfile, not with cfra), so every image must succeed, which is checked.

  python3 tools/bench/index.py [--samples N] [--work DIR] [--cfra BIN] [--json]

Defaults: 1,000,000 samples, target/index-bench, target/release/cfra. The figures are printed (a table,
or one JSON object with --json); tools/bench/report.py puts them into docs/performance.md. CI runs it at
10,000 samples as a check that every step works (not as a timing).
"""

import argparse
import json
import math
import multiprocessing
import os
import platform
import shutil
import statistics
import struct
import subprocess
import sys
import time
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

TARGETS = {"open_s": 5.0, "score_s": 60.0, "peak_mb": 2048.0}


def measured_rss(args, env):
    """(wall seconds, peak resident MB, stdout) of one process, through os.wait4."""
    start = time.perf_counter()
    out_path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"cfra-index-bench-{os.getpid()}.out")
    with open(out_path, "wb") as out:
        p = subprocess.Popen(args, stdout=out, stderr=subprocess.PIPE, env=env)
        err = p.stderr.read()
        _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - start
    with open(out_path) as f:
        text = f.read()
    os.remove(out_path)
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"{' '.join(args)} failed:\n{err.decode()}")
    return wall, usage.ru_maxrss / 1024.0, text


def first_truth(path):
    """The first row of a Grasp-Anything label file (a torch zip archive), without torch."""
    with zipfile.ZipFile(path) as z:
        name = next(n for n in z.namelist() if n.endswith("/data/0"))
        data = z.read(name)
    if len(data) < 24:
        return None
    return struct.unpack("<6f", data[:24])


def write_predictions(data, out):
    labels = os.path.join(data, "grasp_label_positive")
    names = sorted(os.listdir(labels))
    with multiprocessing.Pool() as pool:
        rows = pool.map(first_truth, [os.path.join(labels, n) for n in names], chunksize=2000)
    with open(out, "w") as f:
        f.write("image,x,y,angle,width,height,quality\n")
        for name, row in zip(names, rows):
            if row is None:
                continue
            _, x, y, w, h, theta = row
            f.write(f"{name[:-3]},{x + 2.0},{y},{-math.radians(theta)},{w},{h},1\n")
    return sum(r is not None for r in rows)


def du_mb(path):
    out = subprocess.run(["du", "-sk", path], capture_output=True, text=True, check=True).stdout
    return int(out.split()[0]) / 1024.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--work", default=os.path.join(ROOT, "target", "index-bench"))
    ap.add_argument("--cfra", default=os.path.join(ROOT, "target", "release", "cfra"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    work = os.path.abspath(args.work)
    data, cache = os.path.join(work, "data"), os.path.join(work, "index")
    os.makedirs(work, exist_ok=True)
    shutil.rmtree(cache, ignore_errors=True)
    env = dict(os.environ, CFRA_INDEX_DIR=cache)
    env.pop("CFRA_INDEX", None)
    stamp = os.path.join(work, "samples")
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
               platform.processor() or platform.machine())
    figures = {"samples": args.samples, "cores": os.cpu_count(), "cpu": cpu}
    if not (os.path.exists(stamp) and open(stamp).read() == str(args.samples)):
        wall, rss, _ = measured_rss(
            [args.cfra, "synth", "--layout", "grasp-anything", "--images", str(args.samples),
             "--annotations-only", "--overwrite", "-o", data], env)
        with open(stamp, "w") as f:
            f.write(str(args.samples))
        figures["generate_s"] = wall
    figures["disk_mb"] = du_mb(data)
    wall, rss, out = measured_rss([args.cfra, "dataset", "index", data, "--json"], env)
    built = json.loads(out)
    assert built["state"] == "built" and built["samples"] == args.samples, built
    figures.update(build_s=wall, build_peak_mb=rss, index_mb=os.path.getsize(built["index"]) / 2**20,
                   truths=built["positive"])
    opens = [measured_rss([args.cfra, "dataset", "index", data, "--json"], env) for _ in range(3)]
    assert all(json.loads(o[2])["state"] == "current" for o in opens)
    figures.update(open_s=statistics.median(o[0] for o in opens), open_peak_mb=max(o[1] for o in opens))
    predictions = os.path.join(work, "predictions.csv")
    with_truth = write_predictions(data, predictions)
    scores = [measured_rss([args.cfra, "eval", "--dataset", data, "--predictions", predictions,
                            "--protocol", "grconvnet", "--json"], env) for _ in range(3)]
    report = json.loads(scores[0][2])
    assert report["images"] == args.samples and report["correct"] == with_truth, report
    figures.update(score_s=statistics.median(s[0] for s in scores), score_peak_mb=max(s[1] for s in scores),
                   correct=report["correct"])
    figures["peak_mb"] = max(figures["build_peak_mb"], figures["open_peak_mb"], figures["score_peak_mb"])
    figures["targets"] = TARGETS
    if args.json:
        print(json.dumps(figures, indent=2))
        return
    print(f"{args.samples} Grasp-Anything samples ({figures['truths']} truths), {figures['disk_mb']:.0f} MB "
          f"on disk, index {figures['index_mb']:.0f} MB, {figures['cores']} cores")
    if "generate_s" in figures:
        print(f"generate      {figures['generate_s']:8.1f} s")
    for key, what in [("build", "build index"), ("open", "open (index)"), ("score", "score (grconvnet)")]:
        print(f"{what:18} {figures[key + '_s']:8.2f} s   peak {figures[key + '_peak_mb']:7.0f} MB")
    print(f"every image succeeded: {figures['correct']} of {with_truth}")


if __name__ == "__main__":
    main()
