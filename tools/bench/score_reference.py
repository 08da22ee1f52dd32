"""Score a predictions CSV against a Cornell-layout dataset the way the reference pipelines do, and time it.

The reference metric restated with numpy + scikit-image (the same functions as tests/golden/make_golden.py):
Cornell rectangles read four lines at a time with int(round(float)), each prediction turned into corners as
Grasp.as_gr does, and GraspRectangle.iou (angle gate pi/6, scikit-image polygon fill, pixel canvas).

  python3 tools/bench/score_reference.py DATASET PREDICTIONS.csv [--per-image OUT.csv] [--make-predictions]

--make-predictions writes PREDICTIONS.csv first: for every sample its first truth rectangle moved by a
few pixels and turned by a few degrees, varying with the index, so some images succeed and some fail.
Prints one JSON object: images, correct, seconds (reading + scoring; Python start-up excluded).
"""

import glob
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "golden"))
from make_golden import grasp_corners, load_cornell, rect_angle, reference_iou  # noqa: E402


def annotation_files(root):
    return sorted(glob.glob(os.path.join(root, "*", "pcd*cpos.txt")))


def make_predictions(root, out):
    lines = ["image,x,y,angle,width,height,quality"]
    for i, path in enumerate(annotation_files(root)):
        sid = os.path.basename(path)[: -len("cpos.txt")]
        truths = load_cornell(path)
        if not truths:
            continue
        t = truths[0]
        c = t.mean(axis=0)
        opening = float(np.hypot(*(t[1] - t[0])))
        jaw = float(np.hypot(*(t[2] - t[1])))
        dx = (i % 9) * 3.0
        da = np.deg2rad((i % 7) * 5.5)  # steps that never land exactly on the 30 degree threshold
        lines.append(f"{sid},{float(c[1] + dx)!r},{float(c[0])!r},{float(rect_angle(t) + da)!r},{opening!r},{jaw!r},0.9")
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    args = sys.argv[1:]
    root, preds = args[0], args[1]
    if "--make-predictions" in args:
        make_predictions(root, preds)
    per_image = args[args.index("--per-image") + 1] if "--per-image" in args else None
    start = time.perf_counter()
    predictions = {}
    with open(preds) as f:
        next(f)
        for line in f:
            image, x, y, a, w, h, q = line.strip().split(",")
            predictions.setdefault(image, []).append((float(q), float(x), float(y), float(a), float(w), float(h)))
    results = []
    for path in annotation_files(root):
        sid = os.path.basename(path)[: -len("cpos.txt")]
        truths = load_cornell(path)
        best = 0.0
        ranked = sorted(predictions.get(sid, []), key=lambda p: -p[0])[:1]
        for _, x, y, a, w, h in ranked:
            p = grasp_corners(x, y, a, w, h)
            for t in truths:
                best = max(best, reference_iou(p, t))
        results.append((sid, best > 0.25, best))
    seconds = time.perf_counter() - start
    if per_image:
        with open(per_image, "w") as f:
            f.write("image,success,best_iou\n")
            for sid, ok, best in results:
                f.write(f"{sid},{'true' if ok else 'false'},{best:.6f}\n")
    print(json.dumps({"images": len(results), "correct": sum(r[1] for r in results), "seconds": seconds}))


if __name__ == "__main__":
    main()
