"""Camera detection behind one interface, linking of boxes to LiDAR geometry, and the floor-projection
position of a pedestrian box.

Every detector maps a rectified RGB frame to ``Detection`` boxes with a class name; ``person``
boxes become pedestrians, others objects. The YOLO detector lives in
``milo.perception.models``; the weight-free default here is OpenCV's HOG people detector
(the LiDAR clusters of ``milo.perception.objects`` provide the objects).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from milo.geometry import body_to_world, world_to_body
from milo.perception.camera import PinholeCamera
from milo.perception.objects import ObjectEstimate, PedestrianEstimate
from milo.perception.segmentation import check_rgb

PERSON = "person"
"""Class name of people, whatever the detector."""


@dataclass(frozen=True, kw_only=True)
class Detection:
    """One box in the rectified image."""

    box_px: tuple[float, float, float, float]
    """(u0, v0, u1, v1) corners, pixels."""
    label: str
    """Class name; ``PERSON`` for people."""
    score: float
    """Detector confidence in [0, 1] (HOG margins are squashed into it)."""


class Detector(Protocol):
    """Anything that finds boxes in a rectified RGB frame."""

    name: str
    """Short name used in reports."""
    degraded: bool
    """True for the weight-free fallback."""

    def detect(self, image: np.ndarray) -> list[Detection]:
        """(H, W, 3) uint8 RGB -> boxes."""
        ...


@dataclass(frozen=True, kw_only=True)
class HogConfig:
    """OpenCV HOG + linear SVM people detector."""

    win_stride_px: int = 8
    """Sliding-window stride."""
    scale: float = 1.1
    """Pyramid scale step."""
    min_margin: float = 0.3
    """SVM margin below which a window is discarded."""
    search_rows_fraction: float = 0.5
    """Only windows within this top share of the frame are searched (4x cheaper at 0.5). With the
    default camera (0.36 m up, pitched 15 degrees down, 48 degrees tall) a window reaching below the
    middle row frames a person standing within 2.7 m, of whom the camera sees the lowest 0.75 m only;
    a whole person is in view only beyond ~8.5 m, about 100 px tall, in the top third."""


class HogPeopleDetector:
    """Weight-free people detector: OpenCV's default HOG descriptor (ships with OpenCV < 5)."""

    name = "hog"
    degraded = True

    def __init__(self, config: HogConfig | None = None) -> None:
        self.config = config or HogConfig()
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())

    def detect(self, image: np.ndarray) -> list[Detection]:
        image = check_rgb(image, "HOG detection")
        rows = max(1, round(image.shape[0] * self.config.search_rows_fraction))
        win_w, win_h = self._hog.winSize
        if rows < win_h or image.shape[1] < win_w:  # no window fits (OpenCV crashes on such an image)
            return []
        s = self.config.win_stride_px
        boxes, weights = self._hog.detectMultiScale(cv2.cvtColor(image[:rows], cv2.COLOR_RGB2GRAY),
                                                    winStride=(s, s), scale=self.config.scale)
        out = []
        for (x, y, w, h), m in zip(boxes, np.asarray(weights).reshape(-1), strict=True):
            if m >= self.config.min_margin:
                out.append(Detection(box_px=(float(x), float(y), float(x + w), float(y + h)), label=PERSON,
                                     score=float(1.0 - math.exp(-m))))
        return out


def floor_point(camera: PinholeCamera, det: Detection) -> np.ndarray | None:
    """Body-frame ground point (2,) under the centre of the box's lower edge (flat ground), or ``None``
    when that pixel looks at or above the horizon."""
    u0, _, u1, v1 = det.box_px
    xy, ok = camera.image_to_ground(np.array([0.5 * (u0 + u1)]), np.array([v1]))
    return xy[0] if ok[0] else None


def floor_projection_pedestrian(camera: PinholeCamera, det: Detection, pose: np.ndarray,
                                radius_m: float) -> PedestrianEstimate | None:
    """The paper's floor-projection method: box bottom through the homography, moved back by one
    radius along the viewing ray (the box bottom is the person's front, not their centre)."""
    p = floor_point(camera, det)
    if p is None:
        return None
    cam = np.asarray(camera.extrinsics.position_m[:2])
    d = p - cam
    p = p + d / max(float(np.linalg.norm(d)), 1e-9) * radius_m
    w = body_to_world(pose, p)
    return PedestrianEstimate(xy_m=(float(w[0]), float(w[1])), radius_m=radius_m, source="floor-projection")


def link_to_box(camera: PinholeCamera, pose: np.ndarray, xy_odom: np.ndarray, height_m: float,
                det: Detection) -> float:
    """Share of ground-plane points ``xy_odom`` (N, 2), lifted to ``height_m`` / 2, that project
    inside the detection's box: how well LiDAR geometry supports a camera box."""
    xy = world_to_body(pose, np.asarray(xy_odom, dtype=np.float64).reshape(-1, 2))
    p = np.column_stack([xy, np.full(len(xy), 0.5 * height_m)])
    uv, front = camera.project_body(p)
    u0, v0, u1, v1 = det.box_px
    inside = front & (uv[:, 0] >= u0) & (uv[:, 0] <= u1) & (uv[:, 1] >= v0) & (uv[:, 1] <= v1)
    return float(inside.mean()) if len(inside) else 0.0


def link_detections(camera: PinholeCamera, pose: np.ndarray, detections: list[Detection],
                    objects: list[ObjectEstimate], pedestrians: list[PedestrianEstimate], radius_m: float,
                    min_share: float = 0.5) -> tuple[list[ObjectEstimate], list[PedestrianEstimate], list[Detection]]:
    """Give LiDAR objects the class of the camera box they project into; a ``person`` box on a LiDAR
    object makes it a pedestrian. Returns (objects, pedestrians, detections linked to nothing)."""
    objects = list(objects)
    pedestrians = list(pedestrians)
    unlinked = []
    for det in detections:
        shares = [link_to_box(camera, pose, o.points_xy_m, max(o.top_m, 0.3), det) for o in objects]
        ped_shares = [link_to_box(camera, pose, np.array([p.xy_m]), 1.0, det) for p in pedestrians]
        if det.label == PERSON and ped_shares and max(ped_shares) > 0.0:
            continue
        if shares and max(shares) >= min_share:
            k = int(np.argmax(shares))
            o = objects[k]
            if det.label == PERSON:
                c = o.points_xy_m.mean(axis=0)
                pedestrians.append(PedestrianEstimate(xy_m=(float(c[0]), float(c[1])), radius_m=radius_m,
                                                      source="lidar"))
                objects.pop(k)
            else:
                objects[k] = ObjectEstimate(shape=o.shape, center_xy_m=o.center_xy_m, yaw_rad=o.yaw_rad,
                                            half_size_m=o.half_size_m, radius_m=o.radius_m, label=det.label,
                                            points_xy_m=o.points_xy_m, top_m=o.top_m)
            continue
        unlinked.append(det)
    return objects, pedestrians, unlinked
