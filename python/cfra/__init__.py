"""cfra: planar grasp detection from Python.

The readers, splits, decoding and rectangle metric of the `cfra` command-line tool, and its networks on
the CPU kernels, with numpy in and out. Every function runs the same code as the command line, so an
image scored here is decided as `cfra eval` decides it.

- `decode(q, cos, sin, width, top_k=1, protocol="grconvnet")`: network maps -> `Grasps`.
- `score(predictions, truths, protocol=...)` and `Evaluator` (`update` per batch, `compute`): the
  rectangle metric -> `Report` (accuracy, the IoU sweep, per-image decisions).
- `cfra.datasets.Cornell(path)`, `Jacquard(path)`, `Clutter(path)`: samples with their truths,
  pictures as arrays, and what the reader could not read; `split(...)`: the folds of `cfra split`.
- `load_model(path)` -> `Model` with `predict(rgb, depth, camera=..., camera_pose=...)`, `maps(x)` and
  `evaluate(dataset)`; `to_metres(grasps, depth, camera, pose=None)`: grasps in metres (docs/deploy.md);
  `read_torch(path)`: a PyTorch file's tensors as numpy arrays, read without running its pickle.
- `cfra.torch` (imported on request; needs torch): `GraspDataset`, the training pipeline as a PyTorch
  dataset; `GraspSuccess`, the metric as a torchmetrics metric; `models`, the networks' PyTorch twins
  (`Model.to_torch()`), `build` and `save`.

Protocols (`protocols()`): "grconvnet" (alias "compat"), "grconvnet-0.2", "ggcnn", "exact", "rgd",
"strict"; docs/python.md says which paper's numbers each matches. Library errors raise `CfraError`
with the command line's message (file and line where there is one).
"""

from ._native import (
    CfraError,
    Dataset,
    Evaluator,
    Fold,
    Grasp,
    Grasps,
    Model,
    Problem,
    Report,
    Sample,
    Split,
    __version__,
    build,
    decode,
    load_model,
    protocol_choices,
    protocols,
    read_torch,
    score,
    split,
    to_metres,
)
from . import datasets

__all__ = [
    "CfraError",
    "Dataset",
    "Evaluator",
    "Fold",
    "Grasp",
    "Grasps",
    "Model",
    "Problem",
    "Report",
    "Sample",
    "Split",
    "__version__",
    "build",
    "datasets",
    "decode",
    "load_model",
    "protocol_choices",
    "protocols",
    "read_torch",
    "score",
    "split",
    "to_metres",
]
