"""Decoding through Python against `cfra grasps`: the same maps give the same grasps, bit for bit, under
every protocol; batches, float32 and float64, strided arrays decode as single images do."""

import json

import numpy as np
import pytest

import cfra
from conftest import shared_path


def synthetic_maps(seed, size=224):
    """Q with a few Gaussian bumps over noise, an angle field crossing the +-pi/2 wrap, widths."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    q = 0.05 * rng.random((size, size))
    for _ in range(6):
        cy, cx = rng.uniform(20, size - 20, 2)
        q += rng.uniform(0.3, 1.0) * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * rng.uniform(3, 9) ** 2))
    angle = np.pi / 2 * np.sin(xx / 17.0 + yy / 29.0 + seed)
    return {
        "q": q.astype(np.float32),
        "cos": np.cos(2 * angle).astype(np.float32),
        "sin": np.sin(2 * angle).astype(np.float32),
        "width": rng.uniform(0.05, 0.4, (size, size)).astype(np.float32),
    }


def cli_grasps(cli, path, protocol, top_k):
    return cli("grasps", "--maps", path, "--json", "--top-k", top_k, "--protocol", protocol, json_out=True)


def as_dicts(grasps):
    return [
        {"x": g.x, "y": g.y, "angle": g.angle, "width": g.width, "height": g.height, "quality": g.quality}
        for g in grasps
    ]


def map_sets(tmp_path):
    sets = []
    for seed in range(3):
        maps = synthetic_maps(seed)
        path = tmp_path / f"synthetic-{seed}.npz"
        np.savez(path, **maps)
        sets.append((path, maps))
    return sets


@pytest.mark.parametrize("protocol", cfra.protocols())
def test_decode_gives_the_grasps_of_cfra_grasps(cli, tmp_path, protocol):
    for path, maps in map_sets(tmp_path):
        expected = cli_grasps(cli, path, protocol, 5)
        got = cfra.decode(maps["q"], maps["cos"], maps["sin"], maps["width"], top_k=5, protocol=protocol)
        assert as_dicts(got) == expected, path.name
        assert len(expected) > 1, "the maps have several peaks"
        assert got.array.shape == (len(expected), 6)
        assert got.corners().shape == (len(expected), 4, 2)


def test_decode_of_the_published_networks_maps(cli):
    # The published GR-ConvNet's raw maps of six cornell-80 samples (../shared/models).
    folder = shared_path("models/grconvnet3-cornell-rgbd-ch16/reference-maps")
    files = sorted(folder.glob("*.npz"))
    assert files
    for path in files:
        maps = np.load(path)
        for protocol in ("grconvnet", "strict"):
            expected = cli_grasps(cli, path, protocol, 3)
            got = cfra.decode(maps["q"], maps["cos"], maps["sin"], maps["width"], top_k=3, protocol=protocol)
            assert as_dicts(got) == expected, (path.name, protocol)


def test_batches_dtypes_and_strides_decode_alike():
    sets = [synthetic_maps(seed) for seed in range(4)]
    names = ("q", "cos", "sin", "width")
    batch = {k: np.stack([m[k] for m in sets]) for k in names}
    one_each = [as_dicts(cfra.decode(*(m[k] for k in names), top_k=4)) for m in sets]
    as_batch = [as_dicts(g) for g in cfra.decode(*(batch[k] for k in names), top_k=4)]
    assert as_batch == one_each
    channel = [as_dicts(g) for g in cfra.decode(*(batch[k][:, None] for k in names), top_k=4)]
    assert channel == one_each
    wide = as_dicts(cfra.decode(*(sets[0][k].astype(np.float64) for k in names), top_k=4))
    assert wide == one_each[0]
    # A transposed (strided) view decodes as its contiguous copy.
    strided = [sets[1][k].T for k in names]
    assert not strided[0].flags["C_CONTIGUOUS"]
    copied = [np.ascontiguousarray(a) for a in strided]
    assert as_dicts(cfra.decode(*strided, top_k=4)) == as_dicts(cfra.decode(*copied, top_k=4))


def test_grasps_are_a_sequence():
    m = synthetic_maps(7)
    grasps = cfra.decode(m["q"], m["cos"], m["sin"], m["width"], top_k=3)
    assert len(grasps) == len(list(grasps)) == 3
    assert grasps[-1].quality == grasps[2].quality <= grasps[0].quality
    with pytest.raises(IndexError):
        grasps[3]
    assert json.loads(json.dumps(grasps.array.tolist()))


def test_bad_maps():
    q = np.zeros((8, 8), np.float32)
    with pytest.raises(ValueError, match="shape"):
        cfra.decode(q, q, q, np.zeros((8, 9), np.float32))
    with pytest.raises(ValueError, match="expected"):
        cfra.decode(*(np.zeros((2, 2, 8, 8), np.float32),) * 4)
    with pytest.raises(cfra.CfraError, match="top_k"):
        cfra.decode(q, q, q, q, top_k=0)


def test_the_gil_is_released_while_decoding():
    import threading
    import time

    m = synthetic_maps(11)
    stack = {k: np.repeat(v[None], 96, axis=0) for k, v in m.items()}
    calls = []

    def work():
        for _ in range(3):
            start = time.perf_counter()
            cfra.decode(stack["q"], stack["cos"], stack["sin"], stack["width"], top_k=2)
            calls.append((start, time.perf_counter()))

    stamps = []
    worker = threading.Thread(target=work)
    worker.start()
    while worker.is_alive():
        stamps.append(time.perf_counter())  # runs only while the decoding thread has let go of the GIL
    worker.join()
    stamps = np.array(stamps)
    inside = sum(int(np.count_nonzero((stamps > a) & (stamps < b))) for a, b in calls)
    # Held during the work, the GIL would leave no stamp strictly inside a call.
    assert inside > 100, (inside, calls)
