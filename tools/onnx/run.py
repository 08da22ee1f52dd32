"""Checks and runs ONNX files the way a user would: `onnx.checker.check_model` (full check, with shape
inference) on each file, then onnxruntime's CPU provider on an input, writing the four outputs stacked
as `y` (batch, 4, S, S). Used by tests/onnx.rs and tools/bench/onnx_speed.py.

  python3 tools/onnx/run.py JOBS.json

JOBS.json: a list of {"model": PATH, "x": NPZ holding `x`, "out": NPZ to write `y`}; optional
"threads" (intra-op threads, default onnxruntime's) and "repeat" (timed runs after one warm-up: their
seconds go to the output as `seconds`).
"""

import json
import sys
import time

import numpy as np
import onnx
import onnxruntime as ort


def main():
    jobs = json.load(open(sys.argv[1]))
    for job in jobs:
        model = onnx.load(job["model"])
        onnx.checker.check_model(model, full_check=True)
        options = ort.SessionOptions()
        if "threads" in job:
            options.intra_op_num_threads = job["threads"]
        session = ort.InferenceSession(job["model"], options, providers=["CPUExecutionProvider"])
        x = np.load(job["x"])["x"].astype(np.float32)
        outputs = session.run(["q", "cos", "sin", "width"], {"x": x})
        seconds = []
        for _ in range(job.get("repeat", 0)):
            start = time.perf_counter()
            session.run(["q", "cos", "sin", "width"], {"x": x})
            seconds.append(time.perf_counter() - start)
        np.savez(job["out"], y=np.concatenate(outputs, axis=1), seconds=np.array(seconds))


if __name__ == "__main__":
    main()
