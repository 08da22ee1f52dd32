"""The PyTorch twins of cfra's networks: CFRA (every variant), GR-ConvNet, GG-CNN and GG-CNN2, with cfra's
parameter names, so a cfra checkpoint's weights load into them and back, giving the same maps (within
1e-4). Pure PyTorch: nothing here imports cfra's native module, so the repository's tools load these files
straight from the source tree.

- `build(network, state=None)`: the twin of the network a settings dict describes (a checkpoint
  sidecar's network part: `Model.network`, `GraspDataset.network`), taking cfra's channel order (R, G,
  B, depth), with the dict kept as `module.cfra_network` (what `cfra.torch.save` writes back) and
  `state` (name -> array or tensor) loaded where given.
- `load(path)`: a cfra checkpoint (its weights and JSON sidecar) as its twin; needs `safetensors`.
- `state_for_file(module)`: the state under cfra's names, as a checkpoint holds it.
- The classes: `Cfra`, `GrConvNet`, `GgCnn`, `GgCnn2` (and `PRESETS`, CFRA's widths).
"""

import json
import os

import torch

from .cfra import PRESETS, Cfra
from .ggcnn import GgCnn, GgCnn2
from .grconvnet import GrConvNet

CHANNELS = {"rgb": 3, "depth": 1, "rgbd": 4}

__all__ = ["CHANNELS", "PRESETS", "Cfra", "GgCnn", "GgCnn2", "GrConvNet", "build", "load", "load_state", "state_for_file"]


def build(network, state=None):
    """The twin of `network` (a dict: arch, config, variant, input, channel_size, dropout), fed in
    cfra's channel order; `state` loaded where given (every parameter and buffer but BatchNorm's
    batch counter must be there, and nothing else)."""
    arch = network.get("arch", "cfra")
    channels = CHANNELS[network["input"]]
    if arch == "grconvnet":
        module = GrConvNet(channels, network["channel_size"], network.get("dropout") or 0.0, cfra_order=True)
    elif arch in ("ggcnn", "ggcnn2"):
        module = (GgCnn if arch == "ggcnn" else GgCnn2)(channels)
    elif arch == "cfra":
        module = Cfra(network["config"], network["variant"], channels)
    else:
        raise ValueError(f"network: unknown arch {arch!r}")
    module.cfra_network = dict(network)
    if state is not None:
        load_state(module, state, "state")
    return module


def load_state(module, state, origin):
    """Loads `state` (name -> numpy array or tensor) into `module`, refusing a missing or extra name."""
    tensors = {k: torch.as_tensor(v) for k, v in state.items()}
    missing, unexpected = module.load_state_dict(tensors, strict=False)
    missing = [k for k in missing if not k.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise ValueError(f"{origin}: missing {missing}, unexpected {unexpected}")


def state_for_file(module):
    """The state dict under cfra's names (BatchNorm's batch counter is not part of a checkpoint)."""
    return {k: v.detach().contiguous() for k, v in module.state_dict().items() if not k.endswith("num_batches_tracked")}


def load(path):
    """The twin of the cfra checkpoint `path` (`STEM.safetensors` with `STEM.json` beside it)."""
    from safetensors.torch import load_file

    with open(os.path.splitext(path)[0] + ".json") as f:
        sidecar = json.load(f)
    keys = ("arch", "config", "variant", "input", "channel_size", "dropout")
    network = {k: sidecar[k] for k in keys if k in sidecar}
    module = build(network)
    load_state(module, load_file(path), path)
    return module
