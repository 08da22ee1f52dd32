"""The grasp datasets, read as `cfra dataset check` reads them: Cornell, Jacquard (V1 and V2), the
multi-object set, OCID-grasp, Grasp-Anything, VMRD and GraspNet-1Billion's rectangles.

Each constructor reads the annotations below `path` once (pictures are opened by `Sample.rgb()` and
`Sample.depth()` when asked); unreadable rectangles and files are skipped, counted in `skipped` and
listed in `problems` with file and line, and every good sample is kept. `protocol` decides how the
truths are held (Cornell corners rounded to integers under the reference protocols, as their readers
do) and is the default of `Dataset.evaluate`.
"""

from __future__ import annotations

import os
from typing import Optional, Union

from ._native import Dataset, open_dataset

Path = Union[str, "os.PathLike[str]"]


def Cornell(path: Path, protocol: str = "grconvnet") -> Dataset:
    """The Cornell grasp dataset (`NN/pcdXXXXcpos.txt`, `r.png`, `d.tiff`) below `path`."""
    return open_dataset(path, format="cornell", protocol=protocol)


def Jacquard(path: Path, protocol: str = "grconvnet") -> Dataset:
    """The Jacquard dataset (`<object>/<n>_<object>_grasps.txt`, `_RGB.png`, `_perfect_depth.tiff`)."""
    return open_dataset(path, format="jacquard", protocol=protocol)


def Clutter(path: Path, protocol: str = "grconvnet") -> Dataset:
    """The multi-object set of Chu, Xu and Vela (`annotations/rgb_XXXX_annotations.txt`)."""
    return open_dataset(path, format="clutter", protocol=protocol)


def OCID(path: Path, protocol: str = "grconvnet") -> Dataset:
    """OCID-grasp (`<seq path>/Annotations/<img>.txt`, `rgb/`, `depth/`); ids `<seq path>/<img>`."""
    return open_dataset(path, format="ocid", protocol=protocol)


def GraspAnything(path: Path, protocol: str = "grconvnet") -> Dataset:
    """Grasp-Anything and Grasp-Anything++ (`grasp_label_positive/*.pt` or `grasp_label/*.pt`,
    `image/<scene>.jpg`): the `.pt` labels read without running them."""
    return open_dataset(path, format="grasp-anything", protocol=protocol)


def VMRD(path: Path, protocol: str = "grconvnet") -> Dataset:
    """VMRD (`Grasps/<id>.txt`, `JPEGImages/<id>.jpg`, objects from `Annotations/<id>.xml`)."""
    return open_dataset(path, format="vmrd", protocol=protocol)


def GraspNet(
    path: Path, camera: str = "realsense", protocol: str = "grconvnet", min_score: Optional[float] = None
) -> Dataset:
    """GraspNet-1Billion's rectangles of one camera (`scenes/scene_XXXX/<camera>/rect/NNNN.npy`);
    ids `scene_XXXX/NNNN`. Every row is a truth, as today's graspnetAPI returns the file, unless
    `min_score` is given: rows scored below it are left out (the API's old `fric_coef_thresh = t` is
    `min_score = 1.1 - t`)."""
    if camera not in ("realsense", "kinect"):
        raise ValueError(f"camera {camera!r}: expected 'realsense' or 'kinect'")
    return open_dataset(path, format=f"graspnet-{camera}", protocol=protocol, min_score=min_score)


def open(  # noqa: A001
    path: Path, format: str = "auto", protocol: str = "grconvnet", min_score: Optional[float] = None
) -> Dataset:
    """Any layout cfra reads (Jacquard V2 as Jacquard), detected from the files (or named by `format`);
    `min_score` as for `GraspNet`."""
    return open_dataset(path, format=format, protocol=protocol, min_score=min_score)


__all__ = ["Cornell", "Jacquard", "Clutter", "OCID", "GraspAnything", "VMRD", "GraspNet", "Dataset", "open"]
