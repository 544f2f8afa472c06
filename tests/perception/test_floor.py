"""The floor layer's projection kernel against its version before the kernels
(``bench/reference_perception.py``): the same cells written, bit for bit, on the synthetic frames of
shipped scenarios and on random masks, poses and occluders; and the bound on the kernel's bearing."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from milo.perception.camera import PinholeCamera
from milo.perception.floor import ANGLE_TOLERANCE_RAD, IGNORE, FloorGrid, _bearing

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import perception as bench
import reference_perception as reference


def test_the_bearing_is_within_its_tolerance():
    rng = np.random.default_rng(0)
    special = [[1.0, 0.0], [-1.0, 1e-12], [-1.0, -1e-12], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0], [-3.0, 3.0]]
    d = np.concatenate([special, rng.normal(size=(200_000, 2)) * rng.uniform(1e-3, 10.0, (200_000, 1))])
    approx = np.array([_bearing(x, y) for x, y in d[:2000]])  # the kernel's own, called one by one
    exact = np.arctan2(d[:2000, 1], d[:2000, 0])
    assert np.abs(approx - exact).max() < 0.2 * ANGLE_TOLERANCE_RAD
    approx = np.vectorize(_bearing.py_func)(d[:, 0], d[:, 1])  # the same arithmetic in Python, on many more
    assert np.abs(approx - np.arctan2(d[:, 1], d[:, 0])).max() < 0.2 * ANGLE_TOLERANCE_RAD


@pytest.mark.parametrize("scenario", ["demo_crossing", "zara_sidewalk"])
def test_the_floor_is_the_reference_floor_on_synthetic_frames(scenario):
    rec = bench.record(scenario, 4.0)
    new, old = bench.run_floor(FloorGrid(), rec), bench.run_floor(reference.FloorGrid(), rec)
    for k, ((n_new, s_new), (n_old, s_old)) in enumerate(zip(new, old, strict=True)):
        assert n_new == n_old, k
        np.testing.assert_array_equal(s_new, s_old, err_msg=str(k))
    assert new[-1][0] > 0


def test_the_floor_is_the_reference_floor_on_random_views():
    rng = np.random.default_rng(1)
    camera = PinholeCamera()
    h, w = camera.shape
    new, old = FloorGrid(), reference.FloorGrid()
    pose = np.zeros(3)
    for k in range(30):
        # headings all round (the bearing's branch cut at -x in view), a few metres' walks
        pose = np.array([pose[0] + rng.uniform(-1.5, 1.5), pose[1] + rng.uniform(-1.5, 1.5),
                         math.pi * rng.choice([-1.0, 1.0]) * rng.uniform(0.9, 1.0) if k % 3 == 0
                         else rng.uniform(-math.pi, math.pi)])
        mask = rng.integers(0, 2, (h // 10, w // 10)).astype(np.uint8).repeat(10, 0).repeat(10, 1)
        mask[rng.integers(0, h):, rng.integers(0, w):][:40, :60] = IGNORE
        eye = pose[:2] + 0.3 * np.array([math.cos(pose[2]), math.sin(pose[2])])
        bearing = pose[2] + rng.uniform(-1.0, 1.0, rng.integers(0, 300))
        reach = rng.uniform(0.05, 6.0, len(bearing))
        occluders = eye + reach[:, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])
        # some exactly on bin edges as seen from the eye, and one on the eye
        edges = (np.arange(-720, 720, 37) + 0.5 * (k % 2)) * math.radians(0.5)
        occluders = np.concatenate([occluders, eye + 2.0 * np.column_stack([np.cos(edges), np.sin(edges)]), [eye]])
        occ = occluders if k % 5 else None
        assert new.update(mask, camera, pose, 0.25 * k, occ) == old.update(mask, camera, pose, 0.25 * k, occ), k
        np.testing.assert_array_equal(new.state, old.state, err_msg=str(k))
        assert new.origin_xy_m == old.origin_xy_m
