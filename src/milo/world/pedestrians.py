"""Real pedestrian trajectories (ETH/UCY text files) as ``PedestrianTrack`` s."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path as FsPath

import numpy as np

from milo.geometry import body_to_world
from milo.world.model import PedestrianTrack

ETH_FRAME_STEP = 10
"""Frame numbers advance by this much between samples."""
ETH_SAMPLE_PERIOD_S = 0.4
"""Time between two samples (2.5 Hz)."""

DATA_DIR = FsPath(__file__).resolve().parent.parent / "data"
"""The project's own data folder (a copy of the ETH/UCY files with their README)."""


@lru_cache(maxsize=16)
def _load_table(path: str) -> np.ndarray:
    try:
        table = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read a pedestrian table ({e})") from e
    if table.shape[1] != 5:
        raise ValueError(f"{path}: expected 5 columns 'frame id label x_m y_m', got {table.shape[1]}")
    table.setflags(write=False)
    return table


def trajectory_ids(path: str | FsPath) -> np.ndarray:
    """Pedestrian ids present in a trajectory file."""
    return np.unique(_load_table(str(path))[:, 1]).astype(int)


def load_track(
    path: str | FsPath,
    ped_id: int,
    offset_xy_m: tuple[float, float] = (0.0, 0.0),
    rotate_rad: float = 0.0,
    start_s: float = 0.0,
    radius_m: float = 0.25,
) -> PedestrianTrack:
    """One pedestrian of an ETH/UCY file, placed in a scenario.

    The trajectory is moved so that its first sample sits at the origin, rotated by
    ``rotate_rad``, then moved to ``offset_xy_m``; its first sample happens at ``start_s``.
    """
    table = _load_table(str(path))
    rows = table[table[:, 1] == ped_id]
    if len(rows) < 2:
        raise ValueError(f"{path}: pedestrian id {ped_id} has {len(rows)} samples (need at least 2)")
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    times = (rows[:, 0] - rows[0, 0]) / ETH_FRAME_STEP * ETH_SAMPLE_PERIOD_S + start_s
    xy = rows[:, 3:5] - rows[0, 3:5]
    xy = body_to_world(np.array([0.0, 0.0, rotate_rad]), xy) + np.asarray(offset_xy_m, dtype=np.float64)
    keep = np.concatenate([[True], np.diff(times) > 0])
    return PedestrianTrack(times_s=times[keep], xy=xy[keep], radius_m=radius_m)


def route_track(
    route: np.ndarray, speed_mps: float, start_s: float = 0.0, radius_m: float = 0.25
) -> PedestrianTrack:
    """A pedestrian walking the polyline ``route`` at constant speed, leaving its start at ``start_s``."""
    p = np.asarray(route, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    return PedestrianTrack(times_s=start_s + s[keep] / speed_mps, xy=p[keep], radius_m=radius_m)
