#!/usr/bin/env python3
"""Runs a network exported by `cfra export` (or `Model.export_onnx`) in onnxruntime, decodes its maps
with `cfra.decode` and prints the grasps in metres with `cfra.to_metres`: what a robot's computer runs
with no cfra network on it.

    python3 examples/python/onnx_grasps.py MODEL.onnx RGB DEPTH CAMERA [--pose POSE] [--top-k 3] [--json]

The input is made as the file's metadata says: the centred window of its `window` side, resampled to
`input_size` where they differ (bilinear here: `cfra predict` resamples alike, not bit for bit), RGB /
255 minus one mean over the three planes, depth in metres minus its mean clipped to [-1, 1], channels in
`channel_order`. DEPTH is a 16-bit PNG of millimetres or a float TIFF of metres (CAMERA's
`depth_unit` where it gives one). Grasps are decoded under the `strict` protocol as `cfra predict`
decodes them, taken back to the picture's pixels, then to metres.
"""

import argparse
import json

import numpy as np
import onnx
import onnxruntime as ort
from PIL import Image

import cfra


def metadata(path):
    return {p.key: p.value for p in onnx.load(path, load_external_data=False).metadata_props}


def depth_metres(path, camera):
    image = Image.open(path)
    values = np.asarray(image, dtype=np.float64)
    unit = json.load(open(camera)).get("depth_unit") if str(camera).endswith(".json") else None
    if unit is None:
        unit = 0.001 if image.mode.startswith("I;16") or image.mode == "I" else 1.0
    return (values * unit).astype(np.float32)


def prepare(rgb, depth, meta):
    """The network's input (1, C, S, S) and the window's (left, top, side) in the picture."""
    size = int(meta["input_size"])
    window = int(meta["window"].split(":")[0])
    height, width = depth.shape
    side = min(window, width, height)
    left, top = (width - side) // 2, (height - side) // 2

    def view(plane):
        crop = plane[top : top + side, left : left + side]
        if side != size:
            crop = np.asarray(Image.fromarray(crop.astype(np.float32)).resize((size, size), Image.BILINEAR))
        return crop.astype(np.float32)

    planes = {}
    rgb = np.stack([view(rgb[..., k].astype(np.float32) / 255.0) for k in range(3)])
    rgb -= rgb.mean()
    planes.update(R=rgb[0], G=rgb[1], B=rgb[2])
    d = view(depth)
    planes["depth"] = np.clip(d - d.mean(), -1.0, 1.0)
    x = np.stack([planes[c] for c in meta["channel_order"].split(",")])[None]
    return x.astype(np.float32), (left, top, side / size)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("rgb")
    parser.add_argument("depth")
    parser.add_argument("camera")
    parser.add_argument("--pose")
    parser.add_argument("--top-k", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    meta = metadata(args.model)
    rgb = np.asarray(Image.open(args.rgb).convert("RGB"))
    x, (left, top, scale) = prepare(rgb, depth_metres(args.depth, args.camera), meta)
    session = ort.InferenceSession(args.model, providers=["CPUExecutionProvider"])
    q, cos, sin, width = (m[0, 0] for m in session.run(["q", "cos", "sin", "width"], {"x": x}))
    grasps = cfra.decode(q, cos, sin, width, top_k=args.top_k, protocol="strict")
    # Back to the picture's pixels: the window's offset and its scale.
    in_picture = [
        cfra.Grasp(left + g.x * scale, top + g.y * scale, g.angle, g.width * scale, g.height * scale, g.quality)
        for g in grasps
    ]
    located = cfra.to_metres(in_picture, args.depth, args.camera, pose=args.pose)
    rows = [
        {"x": g.x, "y": g.y, "angle": g.angle, "width": g.width, "height": g.height, "quality": g.quality, "metres": m}
        for g, m in zip(in_picture, located)
    ]
    if args.json:
        print(json.dumps(rows))
        return
    for r in rows:
        m = r["metres"]
        if m is None:
            print(f"({r['x']:.1f}, {r['y']:.1f}): no valid depth near the centre")
            continue
        where = m["robot"]["position"] if m.get("robot") else m["centre"]
        print(
            f"({r['x']:.1f}, {r['y']:.1f}) q {r['quality']:.3f}: at ({where[0]:.4f}, {where[1]:.4f}, "
            f"{where[2]:.4f}) m, turned {np.degrees(m['rotation']):.1f} deg, opening {m['opening'] * 1000:.1f} mm"
        )


if __name__ == "__main__":
    main()
