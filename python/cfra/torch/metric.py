"""`GraspSuccess`: the rectangle metric as a `torchmetrics.Metric` (needs torchmetrics). `update` takes
grasps (as `cfra.score` does) or the network's four maps (as `Evaluator.update_maps` does) with the
truths; `compute()` returns the accuracy as a tensor from sum states, so under DistributedDataParallel
the accuracy over all processes is one process's over the whole set. `per_image=True` also keeps each
image's decision and best IoU as cat states (`per_image()` returns them).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import torch
from torchmetrics import Metric

from .. import _native

__all__ = ["GraspSuccess"]


class GraspSuccess(Metric):
    """The share of images with a grasp that matches a truth, under `protocol` (cfra's six; thresholds
    and `top_k` override the protocol's, as for `cfra.score`). Corner arrays in `order` ("xy" or
    "rc")."""

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(
        self,
        protocol: str = "grconvnet",
        iou_threshold: Optional[float] = None,
        angle_threshold: Optional[float] = None,
        top_k: Optional[int] = None,
        per_image: bool = False,
        order: str = "xy",
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        # Checked now, so that a bad protocol or threshold fails here and not at the first update.
        _native.Evaluator(protocol, iou_threshold, angle_threshold, top_k)
        self.settings = (protocol, iou_threshold, angle_threshold, top_k)
        self.order = order
        self.keep_per_image = per_image
        self.add_state("correct", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("images", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        if per_image:
            self.add_state("success", default=[], dist_reduce_fx="cat")
            self.add_state("best_iou", default=[], dist_reduce_fx="cat")

    def update(self, predictions: Any = None, truths: Sequence[Any] = (), maps: Any = None) -> None:
        """One batch: `predictions` (one entry of grasps or rectangles an image, best first) or `maps`
        (q, cos, sin, width: (B, H, W) or (B, 1, H, W) each, as the network gives them), and `truths`,
        one entry an image."""
        evaluator = _native.Evaluator(*self.settings)
        if maps is not None:
            if predictions is not None:
                raise ValueError("update: give predictions or maps, not both")
            q, cos, sin, width = maps
            evaluator.update_maps(q, cos, sin, width, truths, order=self.order)
        elif predictions is not None:
            evaluator.update(predictions, truths, order=self.order)
        else:
            raise ValueError("update: give predictions or maps")
        report = evaluator.compute()
        device = self.correct.device
        self.correct += torch.tensor(report.correct, dtype=torch.long, device=device)
        self.images += torch.tensor(report.images, dtype=torch.long, device=device)
        if self.keep_per_image:
            self.success.append(torch.tensor(report.success, dtype=torch.bool, device=device))
            self.best_iou.append(torch.tensor(report.best_iou, dtype=torch.float64, device=device))

    def compute(self) -> torch.Tensor:
        """The accuracy (a float64 tensor); 0 before any image."""
        return self.correct.to(torch.float64) / self.images.clamp(min=1).to(torch.float64)

    def per_image(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Every image's decision and best IoU, in update order (under DDP all processes', gathered
        as cat states); needs `per_image=True`."""
        if not self.keep_per_image:
            raise ValueError("per_image: the metric was made without per_image=True")
        with self.sync_context():
            return _cat(self.success, torch.bool), _cat(self.best_iou, torch.float64)


def _cat(state: Any, dtype: torch.dtype) -> torch.Tensor:
    """A cat state as one tensor: a list of batches (before a sync), or the gathered tensor."""
    if isinstance(state, torch.Tensor):
        return state
    return torch.cat(state) if state else torch.zeros(0, dtype=dtype)
