"""`GraspDataset`: cfra's training pipeline as a `torch.utils.data.Dataset`. Each item is made in Rust with
the GIL released, exactly as `cfra train` makes it (the same bytes as `cfra dataset examples`): the
picture read, viewed (the protocol's crop, or the whole image resized), augmented from (seed, epoch,
sample) where `augment` is on, normalised, and given the four target maps. `collate` batches items
whose truths differ in number; `sampler()` visits the samples in `cfra train`'s order for the epoch.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import torch
import torch.utils.data

from .. import _native

__all__ = ["GraspDataset", "collate"]

PARTS = ("train", "val", "test")


class GraspDataset(torch.utils.data.Dataset):
    """The examples of one part (`"train"`, `"val"` or `"test"`) of fold `fold` of `split` (a
    `cfra.Split`, or the path of a split file) of `dataset` (a `cfra.Dataset`), or of the samples
    `ids`, for the network `arch`, `preset`, `input` (rgb, depth, rgbd) and `input_size` describe, under
    `protocol` (default: the dataset's). `augment` (zoom and quarter turns, drawn from `seed`, the
    epoch set by `set_epoch` and the sample's place) as `cfra train` draws it.

    An item is a dict: `x` (C, S, S) float32 (channels R, G, B, depth), `target` (4, S, S) float32 (q,
    cos 2θ, sin 2θ, width / `target_width`), `truths` (N, 4, 2) float64 corners (x, y) in the view, and
    `id`. DataLoader workers (fork or spawn) each get a copy: call `set_epoch` before each epoch's
    iteration (persistent workers keep the epoch they were started with)."""

    def __init__(
        self,
        dataset: Any,
        split: Any = None,
        fold: int = 0,
        part: str = "train",
        protocol: Optional[str] = None,
        arch: str = "cfra",
        preset: str = "paper",
        input: str = "rgb",  # noqa: A002
        input_size: Optional[int] = None,
        augment: bool = True,
        seed: int = 0,
        ids: Optional[Sequence[str]] = None,
    ) -> None:
        if (split is None) == (ids is None):
            raise ValueError("GraspDataset: give a split (with fold and part) or ids")
        if ids is None:
            if part not in PARTS:
                raise ValueError(f"part {part!r}: expected one of {PARTS}")
            if not isinstance(split, _native.Split):
                split = _native.Split.read(split)
            folds = split.folds
            if not 0 <= fold < len(folds):
                raise ValueError(f"fold {fold}: the split has {len(folds)} fold(s)")
            ids = getattr(folds[fold], part)
        self.examples = _native.TrainingSet(
            dataset, list(ids), arch, preset, input, input_size, augment, seed, protocol
        )
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """The epoch (0 is the first) the augmentation and `order` are drawn for."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.examples)

    def __getitem__(self, index: int) -> dict:
        if index < 0:
            index += len(self)
        x, target, truths, sample_id = self.examples.example(index, self.epoch)
        return {
            "x": torch.from_numpy(x),
            "target": torch.from_numpy(target),
            "truths": torch.from_numpy(truths),
            "id": sample_id,
        }

    def order(self, epoch: Optional[int] = None) -> list:
        """The order `cfra train` visits the samples in during `epoch` (default: the current one)."""
        return self.examples.order(self.epoch if epoch is None else int(epoch))

    def sampler(self) -> torch.utils.data.Sampler:
        """A sampler giving `order()` of the epoch current when each iteration starts: with
        `batch_size=B` and `drop_last=False` the DataLoader's batches are `cfra train --batch B`'s."""
        return _TrainOrder(self)

    @property
    def network(self) -> dict:
        """The network the examples are for, as a checkpoint sidecar holds it (`cfra.torch.build`)."""
        return self.examples.network

    @property
    def target_width(self) -> float:
        """The opening (view pixels) that a width target of 1 stands for."""
        return self.examples.target_width

    @property
    def ids(self) -> list:
        return self.examples.ids


class _TrainOrder(torch.utils.data.Sampler):
    def __init__(self, data: GraspDataset) -> None:
        self.data = data

    def __iter__(self):
        return iter(self.data.order())

    def __len__(self) -> int:
        return len(self.data)


def collate(items: Sequence[dict]) -> dict:
    """A batch of `GraspDataset` items: `x` (B, C, S, S), `target` (B, 4, S, S), and `truths` and `id`
    as lists (each image's truths (N, 4, 2) as they are)."""
    return {
        "x": torch.stack([i["x"] for i in items]),
        "target": torch.stack([i["target"] for i in items]),
        "truths": [i["truths"] for i in items],
        "id": [i["id"] for i in items],
    }
