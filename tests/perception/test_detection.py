"""Detections: floor projection of a box bottom, LiDAR linking, and the HOG detector's interface."""

from __future__ import annotations

import numpy as np

from milo.perception.camera import PinholeCamera
from milo.perception.detection import (
    PERSON,
    Detection,
    HogConfig,
    HogPeopleDetector,
    floor_projection_pedestrian,
    link_detections,
)
from milo.perception.objects import ObjectEstimate, PedestrianEstimate

CAM = PinholeCamera()


def person_box(x: float, y: float, radius: float = 0.25) -> Detection:
    """The image box of a 1.7 m person (an upright cylinder) standing at body (x, y)."""
    a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 72), np.linspace(0.0, 1.7, 18))
    pts = np.column_stack([x + radius * np.cos(a.ravel()), y + radius * np.sin(a.ravel()), z.ravel()])
    uv, _ = CAM.project_body(pts)
    return Detection(box_px=(uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()), label=PERSON,
                     score=0.9)


def test_floor_projection_finds_the_person_centre():
    pose = np.array([10.0, 2.0, 0.5])
    for x, y in [(2.0, 0.3), (4.0, -0.8), (6.0, 1.0)]:
        est = floor_projection_pedestrian(CAM, person_box(x, y), pose, 0.25)
        c, s = np.cos(0.5), np.sin(0.5)
        truth = pose[:2] + np.array([c * x - s * y, s * x + c * y])
        assert np.linalg.norm(np.array(est.xy_m) - truth) < 0.15  # perspective bias of a box bottom


def test_box_above_the_horizon_gives_no_floor_point():
    det = Detection(box_px=(400.0, 0.0, 500.0, 30.0), label=PERSON, score=0.5)
    assert floor_projection_pedestrian(CAM, det, np.zeros(3), 0.25) is None


def test_person_box_on_a_lidar_object_turns_it_into_a_pedestrian():
    pts = np.column_stack([np.full(5, 3.0), np.linspace(-0.2, 0.2, 5)])
    obj = ObjectEstimate(shape="box", center_xy_m=(3.05, 0.0), half_size_m=(0.05, 0.2), points_xy_m=pts, top_m=1.2)
    chair = Detection(box_px=(0.0, 0.0, 10.0, 10.0), label="chair", score=0.8)
    objects, peds, unlinked = link_detections(CAM, np.zeros(3), [person_box(3.0, 0.0), chair], [obj], [], 0.25)
    assert objects == [] and len(peds) == 1 and peds[0].source == "lidar" and unlinked == [chair]
    lidar_ped = PedestrianEstimate(xy_m=(3.0, 0.0), radius_m=0.25, source="lidar")
    objects, peds, unlinked = link_detections(CAM, np.zeros(3), [person_box(3.0, 0.0)], [], [lidar_ped], 0.25)
    assert peds == [lidar_ped] and unlinked == []


def test_hog_returns_person_boxes(demo_frame):
    dets = HogPeopleDetector().detect(demo_frame.image)
    assert all(d.label == PERSON and 0.0 <= d.score <= 1.0 for d in dets)


def test_hog_searches_only_the_top_of_the_frame(demo_frame):
    image = demo_frame.image.copy()
    det = HogPeopleDetector(HogConfig(search_rows_fraction=0.5))
    before = det.detect(image)
    image[200:] = np.random.default_rng(0).integers(0, 256, image[200:].shape, dtype=np.uint8)
    assert det.detect(image) == before
    assert all(d.box_px[3] <= 200 for d in before)


def test_hog_on_a_frame_too_small_for_its_window_finds_nothing_instead_of_crashing():
    assert HogPeopleDetector().detect(np.zeros((134, 300, 3), np.uint8)) == []
