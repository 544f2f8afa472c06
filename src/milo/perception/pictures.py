"""One picture per perception stage, for the docs and for eyeballing a run."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from milo.geometry import world_to_body
from milo.perception.pipeline import FusedBev, PerceptionPipeline
from milo.perception.types import CameraFrame
from milo.spec import colorize


def _save(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"cannot write {path}")


def titled(rgb: np.ndarray, title: str) -> np.ndarray:
    """``rgb`` under a white strip that says what it shows."""
    strip = np.full((22, rgb.shape[1], 3), 255, dtype=np.uint8)
    cv2.putText(strip, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([strip, rgb], axis=0)


def mask_overlay(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The frame with the walkable mask tinted green."""
    out = image.astype(np.float32)
    out[mask] = 0.5 * out[mask] + 0.5 * np.array([0.0, 255.0, 0.0])
    return out.astype(np.uint8)


def detections_overlay(frame: CameraFrame, pipe: PerceptionPipeline, pose: np.ndarray) -> np.ndarray:
    """Camera boxes (yellow) and the LiDAR objects / pedestrians projected into the frame (blue / magenta)."""
    img = frame.image.copy()
    cam = frame.camera
    lid = pipe.lidar_objects
    if lid is not None:
        for o in lid.objects:
            xy = world_to_body(pose, o.points_xy_m)
            for z in (0.05, max(o.top_m, 0.1)):
                uv, ok = cam.project_body(np.column_stack([xy, np.full(len(xy), z)]))
                for (u, v) in uv[ok]:
                    cv2.circle(img, (int(u), int(v)), 3, (0, 0, 255), -1)
        for p in lid.pedestrians:
            xy = world_to_body(pose, np.array([p.xy_m]))
            uv, ok = cam.project_body(np.array([[xy[0, 0], xy[0, 1], z] for z in (0.0, 1.7)]))
            if ok.all():
                cv2.line(img, tuple(int(c) for c in uv[0]), tuple(int(c) for c in uv[1]), (255, 0, 255), 4)
    for d in pipe.detections:
        u0, v0, u1, v1 = (int(c) for c in d.box_px)
        cv2.rectangle(img, (u0, v0), (u1, v1), (255, 255, 0), 2)
        cv2.putText(img, d.label, (u0, max(v0 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 0), 1)
    return img


def voxel_picture(pipe: PerceptionPipeline, pose: np.ndarray, half_m: float = 6.0, px_per_m: int = 40) -> np.ndarray:
    """Top-down view of the occupancy around the robot (north up), brighter = taller, robot in green."""
    occ = pipe.voxels.occupancy()
    n = int(2 * half_m * px_per_m)
    img = np.full((n, n, 3), 30, dtype=np.uint8)
    i, j = np.nonzero(occ.occupied)
    xy = occ.centroid_xy_m[i, j]
    col = ((xy[:, 0] - pose[0] + half_m) * px_per_m).astype(int)
    row = ((half_m - (xy[:, 1] - pose[1])) * px_per_m).astype(int)
    level = np.clip(80 + 90 * occ.top_m[i, j], 0, 255).astype(np.uint8)
    s = max(1, int(occ.res_m * px_per_m / 2))
    for r, c, lv in zip(row, col, level, strict=True):
        cv2.rectangle(img, (c - s, r - s), (c + s, r + s), (int(lv), int(lv) // 3, 0), -1)
    cv2.circle(img, (n // 2, n // 2), 6, (0, 255, 0), -1)
    tip = (int(n / 2 + 20 * np.cos(pose[2])), int(n / 2 - 20 * np.sin(pose[2])))
    cv2.line(img, (n // 2, n // 2), tip, (0, 255, 0), 2)
    return img


def bev_pair(fused: FusedBev, truth: np.ndarray, scale: int = 2) -> np.ndarray:
    """Fused BEV (left) beside the simulator's BEV of the same instant (right), enlarged."""
    a, b = (cv2.resize(colorize(x), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            for x in (fused.labels, truth))
    gap = np.full((a.shape[0] + 22, 6, 3), 255, dtype=np.uint8)
    return np.concatenate([titled(a, "fused from the sensors"), gap, titled(b, "simulator (truth)")], axis=1)


def write_stage_pictures(folder: Path, frame: CameraFrame, pipe: PerceptionPipeline, pose: np.ndarray,
                         fused: FusedBev, truth: np.ndarray) -> list[Path]:
    """Write camera, mask, detections, voxel map and fused-vs-sim BEV pictures into ``folder``."""
    folder = Path(folder)
    seg = pipe.segmentation
    pictures = {
        "camera.png": titled(frame.image, "camera, rectified"),
        "mask.png": titled(mask_overlay(frame.image, seg.mask), "walkable mask (green)") if seg is not None
        else titled(frame.image, "no walkable mask (no segmenter ran)"),
        "detections.png": titled(detections_overlay(frame, pipe, pose),
                                 "camera boxes (yellow), LiDAR objects (blue), pedestrians (magenta)"),
        "voxel_map.png": titled(voxel_picture(pipe, pose), "LiDAR occupancy, north up, brighter = taller"),
        "bev_fused_vs_sim.png": bev_pair(fused, truth),
    }
    paths = []
    for name, rgb in pictures.items():
        _save(folder / name, rgb)
        paths.append(folder / name)
    return paths
