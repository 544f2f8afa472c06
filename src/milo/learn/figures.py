"""The live training figure: one PNG redrawn during training from the per-iteration history."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from milo.sim.rewards import COLLISION_TERMS, TERMS


def _series(history: Sequence[dict[str, Any]], key: str) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for row in history:
        if row.get(key) is not None:
            xs.append(row["wall_s"] / 60.0)
            ys.append(row[key])
    return xs, ys


def plot_training(history: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Draw reward, episode length, collision-free share, speed, every reward term and collision
    against wall minutes (the time-to-quality view); written atomically so a reader never sees
    half a file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(2, 3, figsize=(16, 8.5))
    ax = axes.ravel()
    ax[0].plot(*_series(history, "episode/return"))
    ax[0].set_title("episode return (stochastic policy)")
    ax[1].plot(*_series(history, "episode/length"))
    ax[1].set_title("episode length [steps]")
    ax[2].plot(*_series(history, "episode/collision_free"), label="collision-free episodes (train)")
    ax[2].plot(*_series(history, "speed/forward_mps"), label="forward speed [m/s]")
    ax[2].axhline(0.9, color="grey", lw=0.5, ls="--")
    ax[2].set_ylim(0.0, 1.5)
    ax[2].legend(fontsize=8)
    ax[2].set_title("quality")
    for name in TERMS:
        ax[3].plot(*_series(history, f"reward/{name}"), label=name, lw=1)
    ax[3].set_title("weighted reward terms per step")
    ax[3].legend(fontsize=6, ncol=2)
    for name in COLLISION_TERMS:
        ax[4].plot(*_series(history, f"collision/{name.removeprefix('coll_')}"), label=name, lw=1)
    ax[4].set_yscale("symlog", linthresh=1e-3)
    ax[4].set_title("collision flags per step")
    ax[4].legend(fontsize=6, ncol=2)
    ax[5].plot(*_series(history, "policy_std"), label="policy std")
    lr_x, lr_y = _series(history, "learning_rate")
    ax[5].plot(lr_x, [v * 1e3 for v in lr_y], label="learning rate x 1e3")
    ax[5].legend(fontsize=8)
    ax[5].set_title("optimiser")
    for a in ax:
        a.set_xlabel("wall time [min]")
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=72)
    plt.close(fig)
    os.replace(tmp, path)
    return path
