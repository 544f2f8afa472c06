"""Simulator kernel backends behind one small interface, chosen by name in ``SimConfig.backend``.

A backend provides the three batched kernels with the signatures of ``milo.sim.kernels``
(arrays in, results written into the given output arrays): ``render_batch``,
``reward_features`` and ``bake_gaps``. The numba CPU kernels are the reference; a GPU backend
(numba.cuda, Taichi) registers here and must match them pixel for pixel
(``tests/sim/test_render.py`` checks the CPU kernels against the NumPy specification in
``bench/reference_render.py``; a second backend gets the same test).
"""

from __future__ import annotations

import importlib
from types import ModuleType

BACKENDS: dict[str, str] = {"numba-cpu": "milo.sim.kernels"}
"""Backend name -> module implementing the kernels."""

REQUIRED = ("render_batch", "reward_features", "bake_gaps")


def get_backend(name: str) -> ModuleType:
    """The kernel module of backend ``name``; raises with the known names if it is unknown."""
    if name not in BACKENDS:
        raise ValueError(f"unknown simulator backend {name!r}: expected one of {sorted(BACKENDS)}")
    module = importlib.import_module(BACKENDS[name])
    missing = [f for f in REQUIRED if not hasattr(module, f)]
    if missing:
        raise TypeError(f"backend {name!r} ({module.__name__}) lacks {missing}")
    return module
