"""Pedestrian depth: LiDAR calibration of a depth map, closest-10 % box depth, centre from depth."""

from __future__ import annotations

import numpy as np
import pytest

from milo.perception.camera import PinholeCamera
from milo.perception.depth import box_depth, calibrate_depth, depth_pedestrian
from milo.perception.detection import PERSON, Detection
from milo.perception.errors import PerceptionInputError

CAM = PinholeCamera()


def ground_depth() -> tuple[np.ndarray, np.ndarray]:
    """True optical-axis depth of the floor under every pixel (sky: 30 m) and some floor points."""
    h, w = CAM.shape
    v, u = np.mgrid[0:h, 0:w]
    xy, ok = CAM.image_to_ground(u.ravel() + 0.5, v.ravel() + 0.5)
    depth = np.full(h * w, 30.0)
    depth[ok] = CAM.depth_body(np.column_stack([xy[ok], np.zeros(ok.sum())]))
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(1, 6, 300), rng.uniform(-2, 2, 300), np.zeros(300)])
    return depth.reshape(h, w), pts


def test_calibration_recovers_scale_and_offset():
    depth, pts = ground_depth()
    cal = calibrate_depth((depth - 0.4) / 1.3, CAM, pts)
    assert cal.scale == pytest.approx(1.3, rel=0.02) and cal.offset_m == pytest.approx(0.4, abs=0.05)
    with pytest.raises(PerceptionInputError, match="LiDAR points in view"):
        calibrate_depth(depth, CAM, pts[:5])


def test_box_depth_reads_the_closest_tenth():
    d = np.full((400, 900), 9.0)
    d[100:200, 100:110] = 3.0  # 10 % of the 100 x 100 box
    assert box_depth(d, (100, 100, 200, 200)) == pytest.approx(3.0)


def test_depth_pedestrian_is_one_radius_behind_its_front():
    d = np.full((400, 900), 30.0)
    front = np.array([4.0 - 0.25, 0.0, 0.3])
    z = CAM.depth_body(front[None])[0]
    uv, _ = CAM.project_body(front[None])
    u, v = uv[0].astype(int)
    d[v - 30:v + 30, u - 20:u + 20] = z
    det = Detection(box_px=(u - 20, v - 30, u + 20, v + 30), label=PERSON, score=0.9)
    est = depth_pedestrian(CAM, d, det, np.zeros(3), 0.25)
    np.testing.assert_allclose(est.xy_m, [4.0, 0.0], atol=0.05)
