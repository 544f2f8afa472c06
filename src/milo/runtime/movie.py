"""A movie of a run (``milo guide``'s GIF): what the robot saw and what it did, one frame per BEV.

Each frame: the camera image with the walkable mask (blue tint) and detections (boxes), the fused BEV
the controller received, a north-up map of what the LiDAR has seen around the robot (obstacle points
at body height, 10 cm cells) with the path walked so far, and a status line (time, mode, walking
speed, turn request, the command sent). Everything comes from the runtime's own streams, nothing
from the simulator. A runtime sink: it keeps small copies, so it never slows the loops.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from milo.rates import RATES
from milo.spec import colorize

MAP_SIDE_M = 16.0
"""Side of the map panel around the robot."""
MAP_CELL_M = 0.1
MAP_PX = 200
MAP_HEIGHTS_M = (0.1, 1.5)
"""LiDAR points between these heights are drawn as obstacles on the map."""
CAMERA_WIDTH_PX = 360
"""Width of the camera panel (the 900 x 400 frame scaled down)."""
STATUS_H_PX = 36
WALKABLE_TINT = (60, 140, 255)
"""Blue tint over the camera pixels segmented walkable (the simulated grass is green)."""


class MovieSink:
    """Collects frames; ``save(path)`` writes the GIF (and a PNG of a frame in the middle)."""

    def __init__(self, every: int = 2, max_frames: int = 400) -> None:
        self.every = every
        """Keep one BEV in this many (2: 2 frames per second of a 4 Hz run)."""
        self.max_frames = max_frames
        self.frames: list[np.ndarray] = []
        self._camera: np.ndarray | None = None
        self._state: dict[str, Any] = {}
        self._sent = np.zeros(3)
        self._count = 0
        self._cells: set[tuple[int, int]] = set()
        self._trail: list[tuple[float, float]] = []
        self._pose = np.zeros(3)

    def lidar(self, scan: Any) -> None:
        pts = np.asarray(scan.points_odom_m)
        z = pts[:, 2]
        keep = pts[(z > MAP_HEIGHTS_M[0]) & (z < MAP_HEIGHTS_M[1]), :2]
        if len(keep):
            self._cells.update(map(tuple, np.unique(np.floor(keep / MAP_CELL_M).astype(np.int64), axis=0).tolist()))

    def odometry(self, odo: Any) -> None:
        self._pose = np.asarray(odo.pose, dtype=np.float64)
        if not self._trail or np.hypot(*(self._pose[:2] - self._trail[-1])) > 0.05:
            self._trail.append((float(self._pose[0]), float(self._pose[1])))

    def _map(self) -> np.ndarray:
        """North-up (x right, y up) map panel centred on the robot."""
        img = np.full((MAP_PX, MAP_PX, 3), 245, np.uint8)
        scale = MAP_PX / MAP_SIDE_M
        cx, cy = self._pose[:2]

        def px(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return (MAP_PX / 2 + (x - cx) * scale), (MAP_PX / 2 - (y - cy) * scale)

        if self._cells:
            cells = (np.array(list(self._cells), dtype=np.float64) + 0.5) * MAP_CELL_M
            u, v = px(cells[:, 0], cells[:, 1])
            ok = (u >= 0) & (u < MAP_PX) & (v >= 0) & (v < MAP_PX)
            img[v[ok].astype(int), u[ok].astype(int)] = (200, 40, 40)
        if len(self._trail) > 1:
            t = np.array(self._trail)
            u, v = px(t[:, 0], t[:, 1])
            cv2.polylines(img, [np.stack([u, v], axis=1).round().astype(np.int32)], False, (0, 160, 0), 2)
        yaw = self._pose[2]
        tip = (MAP_PX / 2 + 8 * np.cos(yaw), MAP_PX / 2 - 8 * np.sin(yaw))
        cv2.arrowedLine(img, (MAP_PX // 2, MAP_PX // 2), (round(tip[0]), round(tip[1])), (0, 0, 0), 2, tipLength=0.5)
        cv2.putText(img, f"LiDAR map {MAP_SIDE_M:.0f} m, north up", (4, MAP_PX - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (80, 80, 80), 1, cv2.LINE_AA)
        return img

    def camera_analysis(self, frame: Any, analysis: Any) -> None:
        img = frame.image
        h, w = img.shape[:2]
        small = cv2.resize(img, (CAMERA_WIDTH_PX, round(h * CAMERA_WIDTH_PX / w)), interpolation=cv2.INTER_AREA)
        mask = cv2.resize(analysis.segmentation.mask.astype(np.uint8), small.shape[1::-1],
                          interpolation=cv2.INTER_NEAREST).astype(bool)
        out = small.copy()
        out[mask] = (0.55 * out[mask] + 0.45 * np.array(WALKABLE_TINT)).astype(np.uint8)
        k = CAMERA_WIDTH_PX / w
        for d in analysis.detections:
            u0, v0, u1, v1 = (int(round(c * k)) for c in d.box_px)
            cv2.rectangle(out, (u0, v0), (u1, v1), (255, 220, 0), 1)
        self._camera = out

    def state(self, t_s: float, data: dict[str, Any]) -> None:
        self._state = data

    def command(self, t_s: float, requested: Any, sent: Any, interventions: list[str]) -> None:
        self._sent = np.asarray(sent, dtype=np.float64)

    def bev(self, t_s: float, labels: np.ndarray, degraded: tuple[str, ...] = ()) -> None:
        self._count += 1
        if (self._count - 1) % self.every or len(self.frames) >= self.max_frames:
            return
        panels = [self._camera if self._camera is not None else np.zeros((160, CAMERA_WIDTH_PX, 3), np.uint8),
                  colorize(labels), self._map()]
        h = max(p.shape[0] for p in panels)
        body = np.full((h, sum(p.shape[1] for p in panels) + 4 * (len(panels) - 1), 3), 255, np.uint8)
        x = 0
        for p in panels:
            body[: p.shape[0], x: x + p.shape[1]] = p
            x += p.shape[1] + 4
        frame = np.full((h + STATUS_H_PX, body.shape[1], 3), 255, np.uint8)
        frame[STATUS_H_PX:] = body
        s = self._state
        mode = s.get("mode", "?")
        line1 = f"t={t_s:5.1f}s  {mode}  speed {s.get('speed_mps', 0):.1f} m/s  turn {s.get('turn', 'none')}"
        line2 = f"cmd fwd {self._sent[0]:+.2f} m/s  lat {self._sent[1]:+.2f} m/s  yaw {self._sent[2]:+.2f} rad/s"
        colour = (0, 0, 0) if mode == "walking" else (200, 0, 0)
        cv2.putText(frame, line1, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, 1, cv2.LINE_AA)
        cv2.putText(frame, line2, (4, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (60, 60, 60), 1, cv2.LINE_AA)
        self.frames.append(frame)

    def save(self, path: str | Path) -> list[Path]:
        """Write ``path`` (GIF) and the same name with ``.png`` (a frame from the middle)."""
        import imageio.v2 as imageio

        if not self.frames:
            return []
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimsave(path, self.frames, duration=RATES.policy_period_s * self.every, loop=0)
        still = path.with_suffix(".png")
        imageio.imwrite(still, self.frames[len(self.frames) // 2])
        return [path, still]
