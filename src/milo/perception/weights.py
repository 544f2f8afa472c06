"""Where model weights come from: an explicit path, an environment variable, the cache folder, or the
hub when the user allows downloads; otherwise a ``MissingWeightsError`` that names every place
looked at."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from milo.perception.errors import MissingWeightsError

CACHE_ENV = "MILO_MODEL_DIR"
"""Environment variable overriding the weight cache folder."""


@dataclass(frozen=True, kw_only=True)
class WeightSpec:
    """One model's weights."""

    name: str
    """Short model name used in messages."""
    env_var: str
    """Environment variable that may point at the weights."""
    local_name: str
    """File or folder name inside the cache folder."""
    hub_id: str
    """Hub repository (transformers) or release file name (Ultralytics), used only when downloads are allowed."""


SEGFORMER = WeightSpec(name="SegFormer", env_var="MILO_SEGFORMER_WEIGHTS",
                       local_name="segformer-b0-finetuned-ade-512-512",
                       hub_id="nvidia/segformer-b0-finetuned-ade-512-512")
DEPTH_ANYTHING = WeightSpec(name="Depth Anything V2 metric (indoor, small)", env_var="MILO_DEPTH_WEIGHTS",
                            local_name="Depth-Anything-V2-Metric-Indoor-Small-hf",
                            hub_id="depth-anything/Depth-Anything-V2-Metric-Indoor-Small-hf")
YOLO26N = WeightSpec(name="YOLO26n", env_var="MILO_YOLO_WEIGHTS", local_name="yolo26n.pt", hub_id="yolo26n.pt")
MOBILE_SAM = WeightSpec(name="MobileSAM", env_var="MILO_SAM_WEIGHTS", local_name="mobile_sam.pt",
                        hub_id="mobile_sam.pt")


def cache_dir() -> Path:
    """The weight cache folder: ``$MILO_MODEL_DIR``, else ``~/.cache/milo/models``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "milo" / "models"


def resolve_weights(spec: WeightSpec, path: str | Path | None = None, allow_download: bool = False) -> str:
    """A local path to ``spec``'s weights, or its hub id when nothing is local and downloads are allowed.

    An explicit ``path`` or the environment variable, when given, must exist: a typo fails loudly
    instead of silently falling back.
    """
    if path is not None:
        p = Path(path).expanduser()
        if not p.exists():
            raise MissingWeightsError(f"{spec.name} weights: {p} does not exist")
        return str(p)
    env = os.environ.get(spec.env_var)
    if env:
        p = Path(env).expanduser()
        if not p.exists():
            raise MissingWeightsError(f"{spec.name} weights: ${spec.env_var} = {p} does not exist")
        return str(p)
    cached = cache_dir() / spec.local_name
    if cached.exists():
        return str(cached)
    if allow_download:
        return spec.hub_id
    raise MissingWeightsError(
        f"{spec.name} weights not found: pass a path, set ${spec.env_var}, or put {spec.local_name!r} in "
        f"{cache_dir()} (${CACHE_ENV}); or allow downloads of {spec.hub_id!r}"
    )
