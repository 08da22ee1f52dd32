"""Type stubs of `cfra._native`, the compiled half of the `cfra` package (python/src/*.rs)."""

from __future__ import annotations

import os
from typing import Any, Iterator, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str
build: str

PathLike = Union[str, os.PathLike[str]]
FloatArray = npt.ArrayLike
#: One image's rectangles: corners (N, 4, 2) as (x, y); grasps (N, 5) x, y, angle, width, height, or
#: (N, 6) with a quality after them (put best first, stable); a `Grasps`; or a list of `Grasp`.
# Corners (N, 4, 2) in `order` ("xy" = (column, row), the default, or "rc"), grasps (N, 5) / (N, 6),
# `Grasps`, a list of `Grasp`, or GR-ConvNet's `GraspRectangles` (its (row, col) points).
Rects = Union[npt.ArrayLike, "Grasps", Sequence["Grasp"], Any]

class CfraError(Exception):
    """A library error: a file that cannot be read (path, and line where there is one) or data that do
    not fit together; the message is the one the cfra command line prints."""

class Grasp:
    """One grasp in pixels: centre (x = column, y = row), angle in radians (anticlockwise as displayed,
    in (-pi/2, pi/2]), width = the gripper's opening, height = its jaw size, and its quality."""

    x: float
    y: float
    angle: float
    width: float
    height: float
    quality: float
    def __init__(
        self, x: float, y: float, angle: float, width: float, height: float, quality: float = 0.0
    ) -> None: ...
    def corners(self) -> npt.NDArray[np.float64]:
        """(4, 2): the rectangle's corners; corner 0 -> 1 runs along the opening."""

class Grasps:
    """The grasps of one image, best first: a sequence of `Grasp`."""

    @property
    def array(self) -> npt.NDArray[np.float64]:
        """(N, 6): x, y, angle, width, height, quality."""
    def corners(self) -> npt.NDArray[np.float64]:
        """(N, 4, 2): each grasp's rectangle."""
    @property
    def metres(self) -> list[dict[str, Any] | None] | None:
        """Each grasp in metres where `Model.predict` was given a camera (as `to_metres`), else None."""
    def __len__(self) -> int: ...
    def __getitem__(self, index: int) -> Grasp: ...
    def __iter__(self) -> Iterator[Grasp]: ...

def to_metres(
    grasps: Grasps | Sequence[Grasp] | npt.ArrayLike, depth: PathLike | npt.ArrayLike,
    camera: PathLike | Mapping[str, Any], pose: PathLike | npt.ArrayLike | None = None,
    depth_window: int = 5, depth_unit: float | None = None, order: str = "xy",
) -> list[dict[str, Any] | None]:
    """Grasps in metres in the camera's frame (and the robot's with `pose`), docs/deploy.md: one dict a
    grasp (centre, rotation, opening, jaw, jaws, corners, depth_samples, robot), None where the depth
    window has no valid value. A float depth array is metres (`depth_unit` scales it); an integer
    one raw values of `depth_unit`, else of the camera's unit, else millimetres; a path is read as
    `cfra predict --depth` reads it."""

def decode(
    q: FloatArray, cos: FloatArray, sin: FloatArray, width: FloatArray, top_k: int = 1,
    protocol: str = "grconvnet",
) -> Grasps | list[Grasps]:
    """Network maps -> grasps, best first, as `protocol` decodes them (`cfra grasps`).

    Maps of shape (H, W) are one image and give one `Grasps`; (B, H, W) or (B, 1, H, W) a batch and
    give a list. float32 or float64 numpy arrays, or torch tensors (through DLPack: a CPU tensor read
    without a copy, one that requires grad without its graph, a CUDA tensor copied to the host once),
    or anything numpy converts; `width` is the map as the network gives it (the protocol multiplies it
    by 150). Grasps are in the maps' pixels."""

class Report:
    """An accuracy, its IoU sweep and every image's decision."""

    protocol: str
    images: int
    correct: int
    accuracy: float
    iou_threshold: float
    angle_threshold: float  #: degrees
    top_k: int
    iou_mode: str
    @property
    def sweep(self) -> list[tuple[float, float]]:
        """(IoU threshold, accuracy) at 0.25, 0.30, 0.35, 0.40."""
    @property
    def ids(self) -> list[str]: ...
    @property
    def success(self) -> npt.NDArray[np.bool_]: ...
    @property
    def best_iou(self) -> npt.NDArray[np.float64]: ...
    def to_dict(self) -> dict[str, Any]: ...

def score(
    predictions: Sequence[Rects], truths: Sequence[Rects], protocol: str = "grconvnet",
    iou_threshold: float | None = None, angle_threshold: float | None = None, top_k: int | None = None,
    ids: Sequence[str] | None = None, order: str = "xy",
) -> Report:
    """Scores a batch: one entry of predictions (best first) and one of truths an image, in one frame.

    Thresholds default to the protocol's (`angle_threshold` in degrees); ids default to "0", "1", ...
    Corner arrays are (x, y) = (column, row), or (row, col) with `order="rc"`; GR-ConvNet's
    `GraspRectangles` are read as they hold their points, (row, col), whatever `order` says."""

class Evaluator:
    """Scores batch after batch and reports on all of them, as torchmetrics' metrics do."""

    protocol: str
    def __init__(
        self, protocol: str = "grconvnet", iou_threshold: float | None = None,
        angle_threshold: float | None = None, top_k: int | None = None,
    ) -> None: ...
    def update(
        self, predictions: Sequence[Rects], truths: Sequence[Rects], ids: Sequence[str] | None = None,
        order: str = "xy",
    ) -> None:
        """Adds a batch (ids default to the running count); corner arrays in `order`, as `score`."""
    def update_maps(
        self, q: FloatArray, cos: FloatArray, sin: FloatArray, width: FloatArray,
        truths: Sequence[Rects], ids: Sequence[str] | None = None, order: str = "xy",
    ) -> list[Grasps]:
        """Decodes a batch of maps under the evaluator's protocol and adds it; returns the grasps."""
    def compute(self) -> Report: ...
    def reset(self) -> None: ...
    def __len__(self) -> int: ...

class Problem:
    """Something the reader could not read; it skipped it and went on."""

    file: str
    line: int | None
    message: str

class Sample:
    """One annotated picture."""

    id: str
    object: str | None
    annotation: str
    rgb_path: str | None
    depth_path: str | None
    @property
    def truths(self) -> npt.NDArray[np.float64]:
        """(M, 4, 2): the positives as the dataset's protocol scores them, in the file's pixels."""
    @property
    def positives(self) -> npt.NDArray[np.float64]:
        """(M, 4, 2): the positives exactly as annotated."""
    @property
    def negatives(self) -> npt.NDArray[np.float64]:
        """(M, 4, 2): Cornell's negatives (empty elsewhere)."""
    def rgb(self) -> npt.NDArray[np.uint8]:
        """(H, W, 3)."""
    def depth(self) -> npt.NDArray[np.float32]:
        """(H, W), as the file holds it."""

class Dataset:
    """A dataset as read: samples in the reference's order, and what could not be read."""

    ids: list[str]
    format: str
    protocol: str
    root: str
    skipped: int
    problems: list[Problem]
    notes: list[str]
    rect_counts: tuple[int, int]
    def __len__(self) -> int: ...
    def __getitem__(self, key: int | str) -> Sample: ...
    def __contains__(self, id: str) -> bool: ...
    def evaluate(
        self, predictions: Mapping[str, Rects], protocol: str | None = None,
        iou_threshold: float | None = None, angle_threshold: float | None = None, top_k: int | None = None,
    ) -> Report:
        """Scores grasps in the file's pixels, by sample id, as `cfra eval --predictions` does."""

def open_dataset(
    path: PathLike, format: str = "auto", protocol: str = "grconvnet", min_score: Optional[float] = None
) -> Dataset: ...

class Fold:
    train: list[str]
    val: list[str]
    test: list[str]

class Split:
    """A split as `cfra split` writes it."""

    folds: list[Fold]
    mode: str
    dataset: str
    @staticmethod
    def read(path: PathLike) -> Split:
        """Reads a split file (`cfra split -o`)."""
    def write(self, path: PathLike) -> None: ...
    def to_json(self) -> str: ...

def split(
    dataset: Dataset, mode: str = "image-wise", folds: int = 1, seed: int = 123,
    test_fraction: float = 0.1, val_fraction: float | None = None, objects: PathLike | None = None,
    lists: PathLike | None = None,
) -> Split:
    """The folds `cfra split` makes with the same arguments (mode: image-wise, sequential, object-wise,
    or official: the dataset's own lists; `lists` names the folder of Grasp-Anything's seen.obj and
    unseen.obj)."""

class Model:
    """A network on the CPU."""

    info: dict[str, Any]
    network: dict[str, Any]
    input: str
    input_size: int
    def weights(self) -> dict[str, npt.NDArray[np.float32]]:
        """Its weights by name (a copy)."""
    def to_torch(self) -> Any:
        """Its PyTorch twin (`cfra.torch.models`) with these weights, in eval mode; needs torch."""
    def predict(
        self, rgb: npt.ArrayLike | None = None, depth: npt.ArrayLike | None = None, top_k: int = 1,
        protocol: str = "strict", framing: str = "auto", camera: PathLike | Mapping[str, Any] | None = None,
        camera_pose: PathLike | npt.ArrayLike | None = None, depth_window: int = 5,
        depth_unit: float | None = None,
    ) -> tuple[Grasps, dict[str, npt.NDArray[np.float32]]]:
        """A lone picture's grasps in its own pixels and its view's maps, as `cfra predict` gives them;
        with `camera` (and `depth`), `Grasps.metres` holds them in metres."""
    def export_onnx(self, path: PathLike, overwrite: bool = False) -> None:
        """Writes the network as an ONNX file (opset 17), as `cfra export` does: input `x` (batch, C, S,
        S) in the pipeline's channel order, outputs q, cos, sin, width; docs/deploy.md."""
    def maps(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """(B, C, S, S) prepared input -> (B, 4, S, S): q, cos 2θ, sin 2θ, width / 150."""
    def evaluate(
        self, dataset: Dataset, ids: Sequence[str] | None = None, protocol: str | None = None,
        batch: int = 8,
    ) -> Report:
        """Scores the dataset's samples as `cfra eval --model` does."""

class TrainingSet:
    """The examples of the samples `ids` of a dataset as `cfra train` builds them (`cfra.torch.GraspDataset`)."""

    network: dict[str, Any]
    target_width: float
    ids: list[str]
    def __init__(
        self, dataset: Dataset, ids: Sequence[str], arch: str = "cfra", preset: str = "paper", input: str = "rgb",
        input_size: int | None = None, augment: bool = True, seed: int = 0, protocol: str | None = None,
    ) -> None: ...
    def __len__(self) -> int: ...
    def example(
        self, index: int, epoch: int = 0, pass_: int = 0
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float64], str]:
        """(x (C, S, S), target (4, S, S), truths (N, 4, 2) in the view, id) of sample `index` in `epoch`."""
    def order(self, epoch: int, pass_: int = 0) -> list[int]:
        """The order `cfra train` visits the samples in during `epoch`."""

def initial_weights(network: str, seed: int) -> dict[str, npt.NDArray[np.float32]]:
    """The weights of the network `network` (JSON) describes as `cfra train --seed` initialises them."""

def save_weights(
    path: PathLike, weights: Mapping[str, npt.NDArray[np.float32]], network: str, protocol: str = "grconvnet",
    overwrite: bool = False,
) -> None:
    """Writes weights as a cfra checkpoint (`STEM.safetensors` and `STEM.json`)."""

def load_model(
    path: PathLike, arch: str | None = None, input: str | None = None, input_size: int | None = None
) -> Model:
    """A cfra run folder or checkpoint, or published GR-ConvNet / GG-CNN weights (read without
    running their pickles)."""

def read_torch(path: PathLike) -> dict[str, npt.NDArray[Any]]:
    """A PyTorch file's tensors by name (`module.` dropped), read as `cfra import` reads it: by a
    restricted pickle reader that runs nothing. float32 (float64 where the file has it), int64, bool."""

def protocols() -> list[str]: ...
def protocol_choices(name: str) -> dict[str, Any]: ...
