"""Weight-free walkable segmentation on a synthetic frame, scored against the ray-cast ground truth."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from milo.perception.errors import PerceptionInputError
from milo.perception.segmentation import ColourSeedConfig, ColourSeedSegmenter, prompt_points


def test_prompt_points_sit_near_the_lower_centre():
    p = prompt_points(900, 400)
    assert p.shape == (3, 2) and (np.abs(p[:, 0] - 450) < 120).all() and (p[:, 1] > 350).all()


def test_colour_seed_mask_matches_the_walkable_ground(demo_sensors, demo_frame):
    res = ColourSeedSegmenter().segment(demo_frame.image)
    assert res.degraded and res.mask.dtype == bool and res.mask.shape == (400, 900)
    truth = demo_sensors.walkable_truth(np.array([3.0, 0.0, 0.0]), 4.0)
    iou = (res.mask & truth).sum() / (res.mask | truth).sum()
    assert iou > 0.9


def test_bad_frames_are_refused():
    with pytest.raises(PerceptionInputError, match="uint8 RGB"):
        ColourSeedSegmenter().segment(np.zeros((400, 900), dtype=np.uint8))


# the segmenter against its version before the kernels (bench/reference_perception.py)
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import perception as bench  # noqa: E402
import reference_perception as reference  # noqa: E402


@pytest.mark.parametrize("scenario", ["demo_crossing", "zara_sidewalk", "s_bridge"])
def test_masks_are_the_reference_masks_on_synthetic_frames(scenario):
    for frame in bench.record(scenario, 2.5).frames:
        np.testing.assert_array_equal(ColourSeedSegmenter().segment(frame.image).mask,
                                      reference.ColourSeedSegmenter().segment(frame.image).mask)


def blobs(rng: np.random.Generator, h: int = 120, w: int = 160) -> np.ndarray:
    """Ground of one colour under the seeds with blobs of another (holes of every size, some on the
    border), a band cutting off a region of ground colour at the top, and a little noise."""
    ground_rgb, blob_rgb = rng.integers(60, 200, 3), rng.integers(0, 256, 3)
    image = np.empty((h, w, 3), dtype=np.int32)
    image[:] = ground_rgb
    image[h // 4:h // 4 + 3] = blob_rgb
    for _ in range(40):
        r, c, size = rng.integers(0, h), rng.integers(0, w), rng.integers(1, 25)
        cv2.circle(image, (int(c), int(r)), int(size) // 2, [int(v) for v in blob_rgb], -1)
    image[h - 20:, w // 2 - 15:w // 2 + 15] = ground_rgb  # the seeds stand on ground
    return np.clip(image + rng.integers(-2, 3, image.shape), 0, 255).astype(np.uint8)


def test_masks_are_the_reference_masks_on_blobs():
    rng = np.random.default_rng(3)
    configs = [ColourSeedConfig(), ColourSeedConfig(max_hole_fraction=0.05, close_px=3),
               ColourSeedConfig(tolerance=0.05, min_tolerance_lab=0.0, patch_px=5)]
    points = [None, np.array([[0, 0], [-1, -1], [80, 110]]), np.array([[159, 119], [80, 0], [75, 112]])]
    partial = 0
    for k in range(18):
        image, cfg, pts = blobs(rng), configs[k % 3], points[k // 6]
        new = ColourSeedSegmenter(cfg, pts).segment(image).mask
        np.testing.assert_array_equal(new, reference.ColourSeedSegmenter(cfg, pts).segment(image).mask,
                                      err_msg=str(k))
        partial += 0 < new.mean() < 1
    assert partial >= 10
