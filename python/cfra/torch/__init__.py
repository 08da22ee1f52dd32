"""cfra inside PyTorch training loops. Imported only on request (`import cfra.torch`): it needs torch;
`import cfra` alone never imports it. Each part loads when first named, so the networks and the dataset
work without torchmetrics.

- `GraspDataset`, `collate` (`cfra.torch.data`): cfra's training pipeline as a PyTorch dataset.
- `GraspSuccess` (`cfra.torch.metric`, needs torchmetrics): the rectangle metric as a metric whose
  state reduces across processes.
- `models`: the PyTorch twins of CFRA, GR-ConvNet, GG-CNN and GG-CNN2 (pure PyTorch).
- `build(network, seed=0)`: the twin of a network settings dict, initialised as `cfra train --seed`
  initialises it; `cfra.load_model(path).to_torch()` gives a trained one.
- `save(module, path)`: the twin's weights as a cfra checkpoint (safetensors and sidecar).
"""

from __future__ import annotations

import json
from typing import Any

from . import models

__all__ = ["GraspDataset", "GraspSuccess", "build", "collate", "models", "save"]

_LAZY = {"GraspDataset": "data", "collate": "data", "GraspSuccess": "metric"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def build(network: dict, seed: int = 0) -> Any:
    """The twin of `network` (`GraspDataset.network`, `Model.network`) with the weights `cfra train
    --seed seed` starts from, in training mode."""
    from .. import _native

    return models.build(network, _native.initial_weights(json.dumps(network), seed))


def save(module: Any, path: str, protocol: str = "grconvnet", overwrite: bool = False) -> None:
    """Writes `module` (a twin made by `build`, `models.build` or `Model.to_torch`) as the checkpoint
    `path` (`DIR/STEM.safetensors`, with `STEM.json` beside it), which `cfra eval --model`,
    `cfra predict` and `cfra.load_model` read; `protocol` is the sidecar's. An existing checkpoint is
    kept unless `overwrite`."""
    from .. import _native

    network = getattr(module, "cfra_network", None)
    if network is None:
        raise ValueError("save: the module has no cfra_network; make it with cfra.torch.build or models.build")
    state = {k: v.detach().cpu().float().numpy() for k, v in models.state_for_file(module).items()}
    _native.save_weights(str(path), state, json.dumps(network), protocol, overwrite)
