"""The frame transforms: one 2-D rotation for single poses and batches alike."""

from __future__ import annotations

import numpy as np

from milo.geometry import body_to_world, world_to_body


def test_batched_poses_transform_each_point_in_its_own_frame() -> None:
    rng = np.random.default_rng(0)
    poses = rng.uniform([-5, -5, -np.pi], [5, 5, np.pi], (4, 6, 3))
    pts = rng.uniform(-2, 2, (4, 6, 2))
    world = body_to_world(poses, pts)
    one_by_one = np.array([[body_to_world(poses[i, j], pts[i, j]) for j in range(6)] for i in range(4)])
    assert world.shape == (4, 6, 2)
    assert np.allclose(world, one_by_one, atol=1e-12)
    assert np.allclose(world_to_body(poses, world), pts, atol=1e-12)


def test_a_pose_broadcasts_against_points_and_rotates_vectors() -> None:
    quarter = np.array([[0.0, 0.0, np.pi / 2]])
    assert np.allclose(body_to_world(quarter, np.array([[1.0, 0.0], [0.0, 2.0]])), [[0.0, 1.0], [-2.0, 0.0]])
    assert np.allclose(world_to_body(np.array([1.0, 1.0, np.pi]), np.array([[0.0, 1.0]])), [[1.0, 0.0]])
