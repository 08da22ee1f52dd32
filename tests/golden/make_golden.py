"""Golden files for cfra's metric and decoding tests, computed with numpy + scikit-image.

This script re-states the reference pipelines' post-processing and rectangle metric (GG-CNN / GR-ConvNet:
`post_process_output`, `detect_grasps`, `GraspRectangle.iou`), as docs/protocol.md describes them,
and writes what they give, so that `cargo test` checks cfra against them without Python.

Rerun (from the repository root):  pip install numpy scipy scikit-image && python3 tests/golden/make_golden.py
It writes tests/golden/{raster_iou.csv, maps_*.npz, decode_*.csv, cornell_predictions.csv,
cornell_expected.csv, jacquard_compat.csv, shuffle.json}. The Cornell files need
../shared/datasets/cornell-sample, the Jacquard file ../shared/datasets/jacquard-sample.
`python3 tests/golden/make_golden.py jacquard` writes the Jacquard file alone.
Versions used for the committed files are printed into tests/golden/VERSIONS.txt.

With --fixtures it writes only tests/golden/fixtures_expected.csv: the best IoU of every sample of the
project's fixtures (fixtures/{cornell,jacquard,clutter}) under the reference metric, for the predictions in
fixtures/predictions/, read with the reference readers below (written by `tests/fixtures.rs`).
"""

import glob
import os
import sys

import numpy as np
import scipy
import skimage
from skimage.draw import polygon
from skimage.feature import peak_local_max
from skimage.filters import gaussian

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.path.join(HERE, "..", "..", "..", "shared", "datasets")


def grasp_corners(x, y, angle, opening, jaw):
    """Rows/cols of the four corners, laid out as the reference's Grasp.as_gr."""
    xo, yo = np.cos(angle), np.sin(angle)
    y1 = y + opening / 2 * yo
    x1 = x - opening / 2 * xo
    y2 = y - opening / 2 * yo
    x2 = x + opening / 2 * xo
    return np.array(
        [
            [y1 - jaw / 2 * xo, x1 - jaw / 2 * yo],
            [y2 - jaw / 2 * xo, x2 - jaw / 2 * yo],
            [y2 + jaw / 2 * xo, x2 + jaw / 2 * yo],
            [y1 + jaw / 2 * xo, x1 + jaw / 2 * yo],
        ]
    )


def rect_angle(points):
    dx = points[1, 1] - points[0, 1]
    dy = points[1, 0] - points[0, 0]
    return (np.arctan2(-dy, dx) + np.pi / 2) % np.pi - np.pi / 2


def reference_iou(p1, p2, angle_threshold=np.pi / 6):
    """GraspRectangle.iou of the reference, p = 4x2 (row, col)."""
    if abs((rect_angle(p1) - rect_angle(p2) + np.pi / 2) % np.pi - np.pi / 2) > angle_threshold:
        return 0.0
    rr1, cc1 = polygon(p1[:, 0], p1[:, 1])
    rr2, cc2 = polygon(p2[:, 0], p2[:, 1])
    try:
        r_max = max(rr1.max(), rr2.max()) + 1
        c_max = max(cc1.max(), cc2.max()) + 1
    except ValueError:
        return 0.0
    canvas = np.zeros((r_max, c_max))
    canvas[rr1, cc1] += 1
    canvas[rr2, cc2] += 1
    union = np.sum(canvas > 0)
    if union == 0:
        return 0.0
    return float(np.sum(canvas == 2) / union)


def write_raster_iou(rng):
    rows = []
    for case in range(400):
        x, y = rng.uniform(10, 200, size=2)
        a = rng.uniform(-np.pi / 2, np.pi / 2)
        op, jaw = rng.uniform(3, 70), rng.uniform(3, 40)
        p1 = grasp_corners(x, y, a, op, jaw)
        # A nearby second rectangle, so that most pairs overlap.
        x2, y2 = x + rng.normal(0, 8), y + rng.normal(0, 8)
        a2 = a + rng.normal(0, 0.4)
        p2 = grasp_corners(x2, y2, a2, op * rng.uniform(0.6, 1.4), jaw * rng.uniform(0.6, 1.4))
        if case % 4 == 0:  # integer corners, as the Cornell reader makes them
            p1 = np.round(p1)
        if case % 8 == 1:  # corners on exact half-pixel and integer values
            p2 = np.round(p2 * 2) / 2
        rr, _ = polygon(p1[:, 0], p1[:, 1])
        rows.append(
            ",".join(repr(float(v)) for v in list(p1.ravel()) + list(p2.ravel()))
            + f",{len(rr)},{reference_iou(p1, p2)!r}"
        )
    header = "r0a,c0a,r1a,c1a,r2a,c2a,r3a,c3a,r0b,c0b,r1b,c1b,r2b,c2b,r3b,c3b,pixels_a,iou"
    with open(os.path.join(HERE, "raster_iou.csv"), "w") as f:
        f.write(header + "\n" + "\n".join(rows) + "\n")


def make_maps(rng, h, w, blobs):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    q = rng.uniform(0, 0.05, size=(h, w))
    ang = np.zeros((h, w))
    width = np.full((h, w), 0.1)
    for _ in range(blobs):
        cy, cx = rng.uniform(5, h - 5), rng.uniform(5, w - 5)
        s = rng.uniform(3, 9)
        g = rng.uniform(0.3, 1.0) * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * s * s))
        near = g > 0.05
        # Angles close to the +-pi/2 wrap for some blobs, where compat and strict differ.
        base = rng.choice([rng.uniform(-1.2, 1.2), np.pi / 2 - 0.05])
        ang[near] = base + rng.normal(0, 0.08, size=near.sum())
        width[near] = rng.uniform(0.05, 0.4)
        q = np.maximum(q, g)
    cos = np.cos(2 * ang)
    sin = np.sin(2 * ang)
    return [m.astype(np.float32) for m in (q, cos, sin, width)]


def reference_decode(q, cos, sin, width, strict, k):
    q = gaussian(q.astype(np.float64), 2.0, preserve_range=True)
    if strict:
        c = gaussian(cos.astype(np.float64), 2.0, preserve_range=True)
        s = gaussian(sin.astype(np.float64), 2.0, preserve_range=True)
        ang = np.arctan2(s, c) / 2.0
    else:
        ang = np.arctan2(sin.astype(np.float64), cos.astype(np.float64)) / 2.0
        ang = gaussian(ang, 2.0, preserve_range=True)
    wid = gaussian(width.astype(np.float64) * 150.0, 1.0, preserve_range=True)
    peaks = peak_local_max(q, min_distance=20, threshold_abs=0.2, num_peaks=k)
    return [(int(r), int(c), float(ang[r, c]), float(wid[r, c]), float(q[r, c])) for r, c in peaks]


def write_decoding(rng):
    cases = [("a", (100, 90), (100, 90), 9), ("b", (112, 128), (1, 112, 128), 7), ("c", (224, 224), (1, 1, 224, 224), 12)]
    for name, (h, w), stored_shape, blobs in cases:
        q, cos, sin, width = make_maps(rng, h, w, blobs)
        np.savez(
            os.path.join(HERE, f"maps_{name}.npz"),
            q=q.reshape(stored_shape),
            cos=cos.reshape(stored_shape),
            sin=sin.reshape(stored_shape),
            width=width.reshape(stored_shape),
        )
        for proto in ("compat", "strict"):
            found = reference_decode(q, cos, sin, width, proto == "strict", 10)
            with open(os.path.join(HERE, f"decode_{name}_{proto}.csv"), "w") as f:
                f.write("row,col,angle,width,quality\n")
                for r, c, a, wd, qq in found:
                    f.write(f"{r},{c},{a!r},{wd!r},{qq!r}\n")


def load_cornell(path):
    """The reference Cornell reader: four lines a rectangle, int(round(float)), NaN rectangles skipped."""
    rects = []
    with open(path) as f:
        while True:
            lines = [f.readline() for _ in range(4)]
            if not lines[0]:
                break
            try:
                pts = []
                for l in lines:
                    x, y = l.split()
                    pts.append([int(round(float(y))), int(round(float(x)))])
                rects.append(np.array(pts, dtype=np.float64))
            except ValueError:
                continue
    return rects


def write_cornell():
    files = sorted(glob.glob(os.path.join(SHARED, "cornell-sample", "*", "pcd*cpos.txt")))
    if not files:
        print("skipping the Cornell golden files: no ../shared/datasets/cornell-sample", file=sys.stderr)
        return
    preds = ["image,x,y,angle,width,height,quality"]
    expected = ["image,best_iou"]
    for i, path in enumerate(files):
        sid = os.path.basename(path)[: -len("cpos.txt")]
        truths = load_cornell(path)
        if not truths:
            expected.append(f"{sid},0.0")
            continue
        t = truths[i % len(truths)]
        centre = t.mean(axis=0)
        ang = rect_angle(t)
        opening = float(np.hypot(*(t[1] - t[0])))
        jaw = float(np.hypot(*(t[2] - t[1])))
        # A perturbation that grows with the index: small ones should still match, large ones not.
        dx = (i % 7) * 2.5
        dang = np.deg2rad((i % 5) * 9.0)
        x, y, a = float(centre[1] + dx), float(centre[0] - dx / 2), float(ang + dang)
        preds.append(f"{sid},{x!r},{y!r},{a!r},{opening!r},{jaw!r},0.9")
        p = grasp_corners(x, y, a, opening, jaw)
        best = max(reference_iou(p, tr) for tr in truths)
        expected.append(f"{sid},{best!r}")
    with open(os.path.join(HERE, "cornell_predictions.csv"), "w") as f:
        f.write("\n".join(preds) + "\n")
    with open(os.path.join(HERE, "cornell_expected.csv"), "w") as f:
        f.write("\n".join(expected) + "\n")


def load_jacquard(path, size):
    """GraspRectangles.load_from_jacquard_file(path, scale=size / 1024) followed by the test-time
    get_gtbb steps rotate(0, c) and zoom(1.0, c), whose `.astype(np.int)` truncates every coordinate."""
    rects = []
    with open(path) as f:
        for line in f:
            x, y, theta, w, h = [float(v) for v in line[:-1].split(";")]
            rects.append(grasp_corners(x, y, -theta / 180.0 * np.pi, w, h))
    return [np.trunc(r * (size / 1024.0)) for r in rects]


def write_jacquard(size=300, rounds=30):
    """Near-miss predictions (in the file's 1024 pixels) over the real Jacquard samples, and the best IoU
    the reference gives each once it is scaled to the network's frame (size / 1024) as the reference's
    predictions live there."""
    files = sorted(glob.glob(os.path.join(SHARED, "jacquard-sample", "*", "*", "*_grasps.txt")))
    if not files:
        print("skipping the Jacquard golden file: no ../shared/datasets/jacquard-sample", file=sys.stderr)
        return
    rng = np.random.default_rng(20261216)
    rows = ["round,image,x,y,angle,width,height,quality,best_iou"]
    for path in files:
        sid = os.path.basename(path)[: -len("_grasps.txt")]
        truths = load_jacquard(path, size)
        with open(path) as f:
            lines = [[float(v) for v in line[:-1].split(";")] for line in f]
        for k in range(rounds):
            x, y, theta, w, _ = lines[rng.integers(len(lines))]
            # Near misses: a shift of up to 12 px (1024 frame), up to 35 degrees, 0.6-1.4 times the
            # opening, the jaw at half the opening (as the reference predicts it).
            x += rng.uniform(-12, 12)
            y += rng.uniform(-12, 12)
            angle = -theta / 180.0 * np.pi + np.deg2rad(rng.uniform(-35, 35))
            opening = w * rng.uniform(0.6, 1.4)
            jaw = opening / 2
            p = grasp_corners(x, y, angle, opening, jaw) * (size / 1024.0)
            best = float(max(reference_iou(p, t) for t in truths))
            x, y, angle, opening, jaw = (float(v) for v in (x, y, angle, opening, jaw))
            rows.append(f"{k},{sid},{x!r},{y!r},{angle!r},{opening!r},{jaw!r},0.9,{best!r}")
    with open(os.path.join(HERE, "jacquard_compat.csv"), "w") as f:
        f.write("\n".join(rows) + "\n")


def read_predictions(path):
    """image -> [(x, y, angle, opening, jaw)], best quality first (ties in file order, as cfra ranks them)."""
    import csv

    rows = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            g = tuple(float(r[k]) for k in ("x", "y", "angle", "width", "height"))
            rows.setdefault(r["image"], []).append((float(r["quality"]), g))
    return {k: [g for _, g in sorted(v, key=lambda t: -t[0])] for k, v in rows.items()}


def write_fixtures_expected():
    fixtures = os.path.join(HERE, "..", "..", "fixtures")
    layouts = [
        ("cornell", os.path.join("cornell", "*", "pcd*cpos.txt"), "cpos.txt", load_cornell),
        # Jacquard under compat is scored in the network's frame (300 / 1024), truths truncated there.
        ("jacquard", os.path.join("jacquard", "*", "*_grasps.txt"), "_grasps.txt", lambda p: load_jacquard(p, 300)),
        ("clutter", os.path.join("clutter", "annotations", "*_annotations.txt"), "_annotations.txt", load_cornell),
    ]
    out = ["dataset,image,best_iou"]
    for name, pattern, suffix, load in layouts:
        preds = read_predictions(os.path.join(fixtures, "predictions", name + ".csv"))
        root = os.path.join(fixtures, name)
        files = sorted(glob.glob(os.path.join(fixtures, pattern)), key=lambda p: os.path.relpath(p, root))
        for path in files:
            sid = os.path.basename(path)[: -len(suffix)]
            truths = load(path)
            best = 0.0
            for x, y, a, opening, jaw in preds.get(sid, [])[:1]:
                p = grasp_corners(x, y, a, opening, jaw) * (300 / 1024.0 if name == "jacquard" else 1.0)
                best = max([reference_iou(p, t) for t in truths], default=0.0)
            out.append(f"{name},{sid},{best!r}")
    with open(os.path.join(HERE, "fixtures_expected.csv"), "w") as f:
        f.write("\n".join(out) + "\n")


def write_shuffles():
    """The reference image-wise split order: np.random.seed(S); np.random.shuffle(list(range(n)))."""
    import json

    cases = []
    for n, seed in [(885, 123), (10, 0), (54, 42), (1000, 4294967295), (5000, 7)]:
        indices = list(range(n))
        np.random.seed(seed)
        np.random.shuffle(indices)
        cases.append({"n": n, "seed": seed, "indices": indices})
    with open(os.path.join(HERE, "shuffle.json"), "w") as f:
        json.dump(cases, f)


def main():
    if sys.argv[1:] == ["jacquard"]:
        write_jacquard()
        return
    if "--fixtures" in sys.argv[1:]:
        write_fixtures_expected()
        return
    rng = np.random.default_rng(20241213)
    write_raster_iou(rng)
    write_decoding(rng)
    write_cornell()
    write_jacquard()
    write_shuffles()
    with open(os.path.join(HERE, "VERSIONS.txt"), "w") as f:
        f.write(f"python {sys.version.split()[0]}\nnumpy {np.__version__}\nscipy {scipy.__version__}\n"
                f"scikit-image {skimage.__version__}\n")


if __name__ == "__main__":
    main()
