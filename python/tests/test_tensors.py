"""Tensors in through DLPack: torch tensors (CPU, float32 and float64, requiring grad or not) decode and
score as the numpy arrays they hold; an array that reports a CUDA device is copied to the host once, by
its own `cpu()`; `import cfra` never imports torch."""

import subprocess
import sys

import numpy as np
import pytest

import cfra
from conftest import need_module


def maps(size=64):
    """Maps with one clear grasp: Q peaks in a 4 x 4 patch, angle 0, width 0.2 (30 pixels)."""
    q = np.zeros((size, size), np.float32)
    q[30:34, 20:24] = 0.9
    cos = np.ones_like(q)
    sin = np.zeros_like(q)
    width = np.full_like(q, 0.2)
    return q, cos, sin, width


class OnDevice:
    """An array whose memory DLPack reports on a CUDA device, as a CUDA tensor's is; `cpu()` copies it to
    the host (the copies counted)."""

    def __init__(self, array):
        self.array = array
        self.copies = 0

    def __dlpack_device__(self):
        return (2, 0)

    def __dlpack__(self, **kwargs):
        raise BufferError("the memory is on the device")

    def cpu(self):
        self.copies += 1
        return self.array


def test_import_cfra_never_imports_torch():
    done = subprocess.run(
        [sys.executable, "-c", "import sys, cfra; print('torch' in sys.modules)"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def test_an_array_on_a_device_is_copied_to_the_host_once():
    planes = maps()
    expected = cfra.decode(*planes, top_k=1).array
    on_device = [OnDevice(p) for p in planes]
    assert np.array_equal(cfra.decode(*on_device, top_k=1).array, expected)
    assert [d.copies for d in on_device] == [1, 1, 1, 1]


def test_torch_tensors_decode_and_score_as_the_arrays_they_hold():
    torch = need_module("torch")
    planes = maps()
    expected = cfra.decode(*planes, top_k=1)
    assert len(expected) == 1
    for dtype in (torch.float32, torch.float64):
        tensors = [torch.from_numpy(p).to(dtype) for p in planes]
        tensors[0].requires_grad_()
        got = cfra.decode(*tensors, top_k=1)
        assert np.array_equal(got.array, expected.array), dtype
    # Rectangles as tensors: the decoded grasp scores against itself, as with numpy.
    grasp = torch.tensor(expected.array[:, :5])
    truth = torch.tensor(expected.corners())
    report = cfra.score([grasp], [truth])
    assert report.accuracy == 1.0 == cfra.score([expected.array[:, :5]], [expected.corners()]).accuracy
    # A batch of maps as one (B, 4, S, S) tensor's channels.
    stacked = torch.from_numpy(np.stack(planes))[None].repeat(2, 1, 1, 1)
    both = cfra.decode(stacked[:, 0], stacked[:, 1], stacked[:, 2], stacked[:, 3], top_k=1)
    assert [g.array.tolist() for g in both] == [expected.array.tolist()] * 2
