"""Run the benchmarks and write docs/performance.md, the whole page: every figure on it is a median this
run computed, on the machine it names; the rest of the page (how to measure, the targets) is text from
this script.

  cargo build --release && python3 tools/bench/report.py [--no-model] [--index-samples N]
  cargo build --release && python3 tools/bench/report.py --index-only [--index-samples N]
  cargo build --release && python3 tools/bench/report.py --onnx-only
  python3 tools/bench/report.py --loader-only      # with the cfra wheel and torch installed

Also times the network side by side with its PyTorch twin when torch is installed: `cfra bench --json
--variants all` (paper preset, 224x224, all threads) and `tools/torch/bench.py --json` for each variant with
the same shapes and thread count, in the same run.

Runs `cfra bench --json` (data-path figures), then scores 2,000 synthetic Cornell-style images with
predictions twice, side by side: `cfra eval` (median of 5 runs, as a whole process, one thread and all
threads) and the scikit-image restatement of the reference metric (tools/bench/score_reference.py, median
of 3 runs, reading + scoring). It checks that both give the same decision for every image and writes the
figures, with the machine's description, into docs/performance.md. Last, it runs tools/bench/index.py at
1,000,000 samples (`--index-samples N` for another size, 0 to leave it out): the dataset index's build, open
and scoring times and peak memory. With the network timings it also runs tools/bench/onnx_speed.py: the
exported networks in onnxruntime beside cfra's kernels, and tools/bench/loader_speed.py where the cfra
package and torch are installed: `cfra.torch.GraspDataset` against the GR-ConvNet authors' Cornell loader.
`--index-only`, `--onnx-only` and `--loader-only` run one of these alone and replace just its section of
the page (the section then names the machine of its own run).
"""

import json
import os
import importlib.util
import platform
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CFRA = os.path.join(ROOT, "target", "release", "cfra")
HERE = os.path.dirname(os.path.abspath(__file__))


def sitting_targets():
    """The network targets, from tools/bench/sitting.py (one statement of them)."""
    spec = importlib.util.spec_from_file_location("sitting", os.path.join(HERE, "sitting.py"))
    sitting = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sitting)
    return sitting.target


# The page's text that is not a figure: how to measure, and where the design is written down.
MEASURING = """## How to measure

- This page: `cargo build --release && python3 tools/bench/report.py` (with PyTorch installed for the
  side-by-side columns, as in the environment `tools/python/venv.sh` makes); `--no-model` leaves out the
  networks.
- A training loop's data alone: `python3 tools/bench/loader_speed.py` (the cfra wheel and torch
  installed: `tools/python/test.sh` installs the wheel into the environment).
- The dataset index alone: `python3 tools/bench/index.py [--samples N]` (its data is kept in
  `target/index-bench/` and made again only for another N).
- One build against another, or cfra against PyTorch, in alternating rounds on one machine:
  `python3 tools/bench/sitting.py run OUT --cfra BIN [--cfra BIN ...] --rounds N`, then
  `sitting.py table OUT [--json]` for each figure's medians, its ratio to PyTorch and its target.
- Another machine's CPU (an AVX-512 one, say): `tools/bench/cpu-check.sh prepare` here, then
  `tools/bench/cpu-check.sh run` there: the kernels' tests on every vector path the CPU has and a
  sitting, in one report (docs/gpu.md).
- `cfra eval --model` end to end against the reference's evaluation in Python:
  `python3 tools/bench/eval_pipeline.py`; the reproduction's stages as one process, `--jobs` and Slurm:
  `tools/bench/scale.sh` (docs/scale.md).
- A kernel, layer by layer: `examples/conv_parts`, `examples/forward_parts`, `examples/step_parts` and
  `examples/gemm_widths`; how the kernels are built and what was tried is in
  `crates/cfra-kernels/DESIGN.md`.
- Quote medians, compare builds only within one run of alternating rounds, and name the CPU: the
  machines these tools have run on moved by tens of percent between rounds of one binary.
"""


def run(args, env=None):
    return subprocess.run(args, check=True, capture_output=True, text=True, env=env).stdout


def timed(args, env=None):
    t = time.perf_counter()
    run(args, env)
    return time.perf_counter() - t


def model_section(bench, models):
    """The side-by-side network timings (ours from `cfra bench`, PyTorch's from tools/torch/bench.py)."""
    threads = bench["data"]["threads"]
    torch_rows = {}
    try:
        import torch  # noqa: F401

        for s in bench["speed"]:
            out = run([sys.executable, os.path.join(ROOT, "tools", "torch", "bench.py"), "--json", "--variant", s["variant"], "--threads", str(threads)])
            torch_rows[s["variant"]] = json.loads(out)
    except ImportError:
        pass
    flops = {m["variant"]: 2 * m["forward_macs"] for m in models if m["preset"] == "paper"}
    target = sitting_targets()
    machine = bench["machine"]
    lines = [
        "## Network speed (paper preset, 224x224, RGB; `cfra bench` and `tools/torch/bench.py`, same run)",
        "",
        f"{threads} threads each; medians of 5 runs after a warm-up. GFLOP/s = forward FLOPs / time (a training step",
        "counted as three forward passes), beside what this machine's cores do at best: a 1024 x 1024 x 1024",
        f"single-precision GEMM through the `gemm` crate ran at {bench['gemm_gflops']:.0f} GFLOP/s in this run (`cfra bench`,",
        f"{threads} threads; the CPU has {' '.join(machine['features']) or 'no vector extensions listed'}; cfra's kernels took their",
        f"{machine['kernel_path']} path). A training step is forward + backward + Adam on a batch of 8. The targets are at most",
        "this times PyTorch's time (tools/bench/sitting.py states them).",
        "",
        "| variant | figure | cfra (Candle + our kernels) | PyTorch twin | cfra / PyTorch | target | cfra GFLOP/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in bench["speed"]:
        v = s["variant"]
        t = torch_rows.get(v)
        gf = flops[v] / 1e9
        for key, label, unit in [
            ("forward_b1_ms", "forward, batch 1", "ms"),
            ("forward_b8_ms_per_image", "forward, batch 8, per image", "ms"),
            ("train_step_b8_s", "training step, batch 8", "s"),
        ]:
            goal = f"<= {target(v, key)}x"
            ours = s[key]
            theirs = t[key] if t else None
            ratio = f"{ours / theirs:.2f}x" if theirs else "–"
            if key == "train_step_b8_s":
                rate = 3 * gf * 8 / ours  # backward taken as twice the forward
            else:
                rate = gf / (ours / 1e3)
            theirs_s = f"{theirs:.{3 if unit == 's' else 1}f} {unit}" if theirs else "not measured (no torch)"
            lines.append(f"| {v} | {label} | {ours:.{3 if unit == 's' else 1}f} {unit} | {theirs_s} | {ratio} | {goal} | {rate:.0f} |")
    if torch_rows:
        first = next(iter(torch_rows.values()))
        lines += ["", f"PyTorch: {first['implementation']}, {first['threads']} threads. Reference decode + score (scipy/scikit-image) of one image: {first['decode_score_ms']:.2f} ms against cfra's {bench['data']['decode_score_ms']:.3f} ms."]
    lines.append("")
    return lines


def onnx_section(alone=False):
    """onnxruntime beside cfra on the exported networks (tools/bench/onnx_speed.py), where onnxruntime is
    installed; `alone`: measured in a run of its own (`--onnx-only`), whose machine it names."""
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return ["## Exported networks in onnxruntime", "", "Not measured: onnxruntime is not installed.", ""]
    sys.path.insert(0, HERE)
    import onnx_speed  # tools/bench/onnx_speed.py

    rows = json.loads(run([sys.executable, os.path.join(HERE, "onnx_speed.py"), "--cfra", CFRA, "--json"]))["rows"]
    threads = rows[0]["threads"] if rows else 0
    return [
        f"## Exported networks in onnxruntime (`cfra export`; `tools/bench/onnx_speed.py`, same run, {threads} threads)",
        "",
        "Each network as `cfra bench` builds it (RGB input, CFRA's paper preset), timed by `cfra bench` and,",
        "exported to ONNX with the same weights, by onnxruntime's CPU provider with as many intra-op threads;",
        "medians of 5 runs after a warm-up.",
        "",
    ] + ([f"Measured in a run of its own (`report.py --onnx-only`) on {machine()}.", ""] if alone else []) + onnx_speed.table(rows) + [""]


def index_section(samples, alone=False):
    """The dataset index at `samples` samples, from tools/bench/index.py (docs/datasets.md, "The index");
    `alone`: the section is measured in a run of its own (`--index-only`), whose machine it names."""
    f = json.loads(run([sys.executable, os.path.join(HERE, "index.py"), "--samples", str(samples), "--cfra", CFRA, "--json"]))
    t = f["targets"]
    mark = lambda v, limit: "yes" if v <= limit else "NO"
    own_run = [f"Measured in a run of its own (`report.py --index-only`) on {machine()}.", ""] if alone else []
    return [
        f"## A dataset of {f['samples']:,} samples (`tools/bench/index.py`)",
        "",
    ] + own_run + [
        f"A generated Grasp-Anything-layout dataset, annotations only (`cfra synth --annotations-only`: {f['truths']:,}",
        f"truths, {f['disk_mb'] / 1024:.1f} GB on disk; its index {f['index_mb']:.0f} MB). Each step is its own `cfra` process;",
        "peak memory is its maximum resident set. Scoring reads the dataset from its index and one prediction",
        "a sample (its first truth moved by 2 pixels: every image succeeded, checked).",
        "",
        "| step | median seconds | peak memory | target |",
        "|---|---|---|---|",
        f"| build the index (`cfra dataset index`: walk, read every label file, write) | {f['build_s']:.1f} | {f['build_peak_mb']:.0f} MB | |",
        f"| open from the index (walk, read the index), median of 3 | {f['open_s']:.2f} | {f['open_peak_mb']:.0f} MB | <= {t['open_s']:.0f} s: {mark(f['open_s'], t['open_s'])} |",
        f"| score under grconvnet (`cfra eval --predictions`), median of 3 | {f['score_s']:.1f} | {f['score_peak_mb']:.0f} MB | <= {t['score_s']:.0f} s: {mark(f['score_s'], t['score_s'])} |",
        f"| peak memory of any step | | {f['peak_mb']:.0f} MB | <= {t['peak_mb']:.0f} MB: {mark(f['peak_mb'], t['peak_mb'])} |",
        "",
    ]


def loader_section(alone=False):
    """cfra's dataset against the reference's Cornell loader in a DataLoader (tools/bench/loader_speed.py),
    where the cfra package and torch are installed; `alone`: measured in a run of its own (`--loader-only`)."""
    heading = "## A training loop's data (`cfra.torch.GraspDataset`; `tools/bench/loader_speed.py`, same run)"
    try:
        import cfra.torch  # noqa: F401
    except ImportError:
        return [heading, "", "Not measured: the cfra package or torch is not installed.", ""]
    sys.path.insert(0, HERE)
    import loader_speed  # tools/bench/loader_speed.py

    r = json.loads(run([sys.executable, os.path.join(HERE, "loader_speed.py"), "--json"]))
    own_run = [f"Measured in a run of its own (`report.py --loader-only`) on {machine()}.", ""] if alone else []
    return [
        heading,
        "",
        f"The {r['samples']} pictures of cornell-80 (RGB-D, 224 x 224, zoom and quarter turns) through a",
        "`torch.utils.data.DataLoader` (batch 8, shuffled, persistent workers, torch on one thread), samples a",
        "second with no network: cfra's `GraspDataset(arch=\"grconvnet\", input=\"rgbd\")` against the GR-ConvNet",
        "authors' `CornellDataset` restated with the libraries it uses (imageio, scikit-image); medians of 3 passes",
        "after a warm-up pass.",
        "",
    ] + own_run + loader_speed.table(r) + [""]


def machine():
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def write_page(lines):
    path = os.path.join(ROOT, "docs", "performance.md")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, path)


def replace_section(prefix, section, before):
    """Puts `section` in docs/performance.md in place of the section whose heading starts with `prefix`,
    or, where there is none, before the heading starting with `before`."""
    page = open(os.path.join(ROOT, "docs", "performance.md")).read().splitlines()
    start = next((i for i, line in enumerate(page) if line.startswith(prefix)), None)
    if start is None:
        start = end = next(i for i, line in enumerate(page) if line.startswith(before))
    else:
        end = next((i for i in range(start + 1, len(page)) if page[i].startswith("## ")), len(page))
    write_page(page[:start] + section + page[end:])
    print("\n".join(section))


def main():
    no_model = "--no-model" in sys.argv
    index_samples = int(sys.argv[sys.argv.index("--index-samples") + 1]) if "--index-samples" in sys.argv else 1_000_000
    if "--index-only" in sys.argv:
        return replace_section("## A dataset of ", index_section(index_samples, alone=True), "## How to measure")
    if "--onnx-only" in sys.argv:
        return replace_section("## Exported networks in onnxruntime", onnx_section(alone=True), "## A dataset of ")
    if "--loader-only" in sys.argv:
        return replace_section("## A training loop's data", loader_section(alone=True), "## A dataset of ")
    bench = json.loads(run([CFRA, "bench", "--json"] + (["--no-model"] if no_model else ["--variants", "all"])))
    data, models = bench["data"], bench["models"]
    with tempfile.TemporaryDirectory() as tmp:
        ds = os.path.join(tmp, "cornell2000")
        run([CFRA, "synth", "--layout", "cornell", "--images", "2000", "--annotations-only", "--seed", "5", "-o", ds])
        preds = os.path.join(tmp, "preds.csv")
        ref_csv, ours_csv = os.path.join(tmp, "ref.csv"), os.path.join(tmp, "ours.csv")
        ref_runs = []
        for k in range(3):
            extra = ["--make-predictions"] if k == 0 else []
            out = json.loads(run([sys.executable, os.path.join(HERE, "score_reference.py"), ds, preds, "--per-image", ref_csv] + extra))
            ref_runs.append(out["seconds"])
        one = dict(os.environ, RAYON_NUM_THREADS="1")
        args = [CFRA, "eval", "--dataset", ds, "--predictions", preds, "--per-image", ours_csv]
        ours_1 = statistics.median(timed(args, one) for _ in range(5))
        ours_all = statistics.median(timed(args) for _ in range(5))
        ref = [l.split(",")[:2] for l in open(ref_csv).read().splitlines()[1:]]
        ours = [l.split(",")[:2] for l in open(ours_csv).read().splitlines()[1:]]
        disagree = sum(a != b for a, b in zip(ref, ours))
    ref_s = statistics.median(ref_runs)
    lines = [
        "# Performance",
        "",
        "Written whole by `tools/bench/report.py` (after `cargo build --release`); every figure below is a median",
        "that its run computed, on this machine: " + f"{machine()}.",
        "",
        "## Data path (`cfra bench`)",
        "",
        "| figure | median | target |",
        "|---|---|---|",
        f"| decode (compat, 224x224, top-1) + score, one image, one thread | {data['decode_score_ms']:.3f} ms | <= 1 ms |",
        f"| 253,674-point Cornell cloud -> inpainted 480x640 depth, one thread | {data['pcd_depth_ms']:.1f} ms | <= 100 ms |",
        f"| the same, parsing only | {data['pcd_parse_ms']:.1f} ms | |",
        f"| read the annotations of 1,000 Cornell samples ({data['threads']} threads) | {data['annotation_scan_1000_ms']:.1f} ms | <= 200 ms |",
        f"| render a 4 x 8 grid of 224-pixel panels (`cfra visualize`), one thread | {data['visualize_grid_ms']:.1f} ms | <= 1000 ms |",
        f"| RGB-D examples at 300 from generated 1024x1024 Jacquard pictures (PNG + TIFF), {data['threads']} threads | {data['input_from_files_per_s']:.1f} images/s | |",
        f"| the same from an input cache (`cfra dataset cache`) | {data['input_from_cache_per_s']:.1f} images/s | |",
        "",
        "## Scoring 2,000 Cornell-style images, side by side",
        "",
        "Synthetic Cornell annotations (`cfra synth --annotations-only --images 2000 --seed 5`), one prediction an",
        "image; both sides read the annotations and the predictions and score them (compat protocol, top-1).",
        "",
        "| scorer | median seconds | speed-up |",
        "|---|---|---|",
        f"| scikit-image restatement of the reference metric (`tools/bench/score_reference.py`) | {ref_s:.3f} | 1x |",
        f"| `cfra eval`, whole process, 1 thread | {ours_1:.3f} | {ref_s / ours_1:.0f}x |",
        f"| `cfra eval`, whole process, {os.cpu_count()} threads | {ours_all:.3f} | {ref_s / ours_all:.0f}x |",
        "",
        f"Per-image decisions that differ between the two: {disagree} of {len(ref)}.",
        "",
        "## Network size (RGB input; counted by `cfra bench`)",
        "",
        "| preset | variant | input | parameters | forward GMAC | forward GFLOP |",
        "|---|---|---|---|---|---|",
    ] + [
        f"| {m['preset']} | {m['variant']} | {m['input_size']} | {m['parameters']:,} | {m['forward_macs'] / 1e9:.3f} | {2 * m['forward_macs'] / 1e9:.3f} |"
        for m in models
    ] + [""] + ([] if no_model else model_section(bench, models) + onnx_section()) + loader_section()
    lines += index_section(index_samples) if index_samples > 0 else []
    lines += MEASURING.splitlines()
    write_page(lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
