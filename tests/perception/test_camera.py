"""Camera model: rays, projection and the ground homography agree; fisheye rectification inverts a
known distortion; frames of the wrong size or dtype are refused."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from milo.perception.camera import FisheyeModel, FisheyeRectifier, PinholeCamera
from milo.perception.errors import PerceptionInputError

CAM = PinholeCamera()


def test_ground_homography_matches_ray_casting():
    rng = np.random.default_rng(0)
    ground = np.column_stack([rng.uniform(0.8, 6.0, 50), rng.uniform(-2.0, 2.0, 50), np.zeros(50)])
    uv, front = CAM.project_body(ground)
    assert front.all()
    h = CAM.ground_homography()
    q = np.column_stack([ground[:, :2], np.ones(50)]) @ h.T
    np.testing.assert_allclose(q[:, :2] / q[:, 2:], uv, atol=1e-6)
    back, ok = CAM.image_to_ground(uv[:, 0], uv[:, 1])
    assert ok.all()
    np.testing.assert_allclose(back, ground[:, :2], atol=1e-6)


def test_pixels_above_the_horizon_do_not_reach_the_floor():
    _, ok = CAM.image_to_ground(np.array([450.0, 450.0]), np.array([5.0, 395.0]))
    assert not ok[0] and ok[1]


def test_depth_is_along_the_optical_axis():
    rot = CAM.extrinsics.rotation_body_from_camera()
    p = np.asarray(CAM.extrinsics.position_m) + 3.0 * rot[:, 2] + 0.7 * rot[:, 0]
    assert CAM.depth_body(p[None])[0] == pytest.approx(3.0)


def test_fisheye_rectification_inverts_the_distortion():
    k_raw = np.array([[420.0, 0.0, 640.0], [0.0, 420.0, 360.0], [0.0, 0.0, 1.0]])
    dist = np.array([0.05, -0.01, 0.002, 0.0])
    fish = FisheyeModel(matrix=k_raw, distortion=dist)
    rect = FisheyeRectifier(fish, CAM)
    # a checkerboard in the rectified view, distorted into a raw frame through OpenCV's model
    h, w = CAM.shape
    board = ((np.indices((h, w)) // 25).sum(axis=0) % 2 * 255).astype(np.uint8)
    board = np.repeat(board[..., None], 3, axis=2)
    v, u = np.mgrid[0:720, 0:1280].astype(np.float64)
    undist = cv2.fisheye.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), k_raw, dist.reshape(4, 1),
                                         P=CAM.intrinsics.matrix).reshape(720, 1280, 2).astype(np.float32)
    raw = cv2.remap(board, undist[..., 0], undist[..., 1], cv2.INTER_NEAREST)
    out = rect.rectify(raw)
    assert out.shape == (h, w, 3)
    flat = cv2.erode(board[..., 0], np.ones((7, 7), np.uint8)) == cv2.dilate(board[..., 0], np.ones((7, 7), np.uint8))
    flat[:40], flat[-40:], flat[:, :60], flat[:, -60:] = False, False, False, False
    assert (out[..., 0][flat] == board[..., 0][flat]).mean() > 0.99
    with pytest.raises(PerceptionInputError, match="raw fisheye frame"):
        rect.rectify(raw[:100])


def test_bad_frames_are_refused():
    with pytest.raises(PerceptionInputError, match=r"\(400, 900, 3\) uint8"):
        CAM.check_image(np.zeros((400, 900, 3), dtype=np.float32))
    with pytest.raises(PerceptionInputError):
        CAM.check_image(np.zeros((720, 1280, 3), dtype=np.uint8))
