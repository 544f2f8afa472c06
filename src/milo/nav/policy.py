"""Policy files: one format (TorchScript + JSON metadata) and one loader for every consumer.

A policy file is a TorchScript module saved with an extra file ``milo.json`` holding
``PolicyMetadata``. The module maps a float32 (N, 9, H, W) BEV stack scaled to [0, 1] to the
(N, 3) mean action; ``Policy.act`` adds the uint8 -> float conversion and clipping. The loader
refuses a file whose metadata does not match this build's BEV contract or action scaling,
because such a policy would see a different world than the one it was trained in.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from milo.geometry import LIMITS
from milo.spec import BEV_SIZE_PX, FRAME_STACK, PALETTE_VERSION, VIEWPORTS_M

METADATA_FILE = "milo.json"
FORMAT_VERSION = 1


class PolicyFileError(ValueError):
    """A policy file is missing, unreadable or does not match this build's contract."""


@dataclass(frozen=True, kw_only=True)
class PolicyMetadata:
    """What a policy was trained on; checked on load."""

    obs_size_px: int = BEV_SIZE_PX
    """Side of the BEV image the module takes (the contract's 200)."""
    obs_channels: int = 3 * FRAME_STACK
    viewport_m: float = 4.0
    palette_version: int = PALETTE_VERSION
    target_forward_mps: float = LIMITS.target_forward_mps
    forward_action_scale_mps: float = LIMITS.forward_action_scale_mps
    max_lateral_mps: float = LIMITS.max_lateral_mps
    max_yaw_radps: float = LIMITS.max_yaw_radps
    format_version: int = FORMAT_VERSION
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form provenance (command, iterations, git commit, metrics)."""

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, source: str) -> PolicyMetadata:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise PolicyFileError(f"{source}: metadata {METADATA_FILE} is not valid JSON ({e})") from e
        if not isinstance(data, dict):
            raise PolicyFileError(f"{source}: metadata {METADATA_FILE} is a JSON {type(data).__name__}; "
                                  "expected an object of the policy's fields")
        known = {f.name for f in dataclasses.fields(cls)}
        missing = known - set(data) - {"extra"}
        if missing:
            raise PolicyFileError(f"{source}: metadata lacks {sorted(missing)}")
        return cls(**{k: v for k, v in data.items() if k in known})


def expected_metadata(viewport_m: float = 4.0) -> PolicyMetadata:
    """The metadata a policy must carry to run in this build."""
    return PolicyMetadata(viewport_m=viewport_m)


def check_metadata(meta: PolicyMetadata, source: str, viewport_m: float | None = None) -> None:
    """Raise ``PolicyFileError`` naming every field that does not match this build."""
    want = expected_metadata(meta.viewport_m if viewport_m is None else viewport_m)
    problems = []
    for f in ("obs_size_px", "obs_channels", "palette_version", "target_forward_mps", "forward_action_scale_mps",
              "max_lateral_mps", "max_yaw_radps", "format_version", "viewport_m"):
        have, need = getattr(meta, f), getattr(want, f)
        if have != need:
            problems.append(f"{f} is {have!r}, this build needs {need!r}")
    if meta.viewport_m not in VIEWPORTS_M:
        problems.append(f"viewport_m {meta.viewport_m!r} is not one of {VIEWPORTS_M}")
    if problems:
        raise PolicyFileError(f"{source}: policy does not match this build: " + "; ".join(problems))


def save_policy(module: Any, path: str | Path, metadata: PolicyMetadata) -> Path:
    """Script ``module`` (a ``torch.nn.Module``) and write it with ``metadata``; atomic."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scripted = module if isinstance(module, torch.jit.ScriptModule) else torch.jit.script(module.eval())
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.jit.save(scripted, str(tmp), _extra_files={METADATA_FILE: metadata.to_json()})
    tmp.replace(path)
    return path


class Policy:
    """A loaded policy: ``act`` maps uint8 BEV stacks to actions in [-1, 1]."""

    def __init__(self, module: Any, metadata: PolicyMetadata, source: str) -> None:
        self.module = module
        self.metadata = metadata
        self.source = source

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(N, 9, H, W) uint8 -> (N, 3) float32 mean actions clipped to [-1, 1]."""
        import torch

        obs = np.asarray(obs)
        m = self.metadata
        want = (m.obs_channels, m.obs_size_px, m.obs_size_px)
        if obs.ndim != 4 or obs.shape[1:] != want:
            raise ValueError(f"{self.source}: observations must have shape (N, {', '.join(map(str, want))}), "
                             f"got {obs.shape}")
        if obs.dtype != np.uint8:
            raise ValueError(f"{self.source}: observations must be uint8 BEV images, got {obs.dtype}")
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(obs)).float().div_(255.0)
            out = self.module(x).float().numpy()
        if out.shape != (len(obs), 3):
            raise PolicyFileError(f"{self.source}: module returned shape {out.shape}, expected ({len(obs)}, 3)")
        if not np.isfinite(out).all():
            raise FloatingPointError(f"{self.source}: policy produced non-finite actions")
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    def reset(self) -> None:
        """Clear internal state between episodes (the shipped CNN policies are stateless)."""


def load_policy(path: str | Path, viewport_m: float | None = None) -> Policy:
    """Load a policy file, checking its metadata; clear errors for missing or foreign files."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: policy file not found")
    extra = {METADATA_FILE: ""}
    try:
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except Exception as e:  # torch raises RuntimeError/ValueError/zip errors for corrupt files
        raise PolicyFileError(f"{path}: not a readable TorchScript policy ({type(e).__name__}: {e})") from e
    if not extra[METADATA_FILE]:
        raise PolicyFileError(f"{path}: TorchScript file has no {METADATA_FILE} metadata; export it with "
                              "milo.nav.policy.save_policy")
    meta = PolicyMetadata.from_json(extra[METADATA_FILE], str(path))
    check_metadata(meta, str(path), viewport_m)
    module.eval()
    return Policy(module, meta, str(path))


POLICY_ENV_VAR = "MILO_POLICY"
"""Environment variable naming the policy file to use when none is given."""


def _version_key(path: Path) -> tuple[Any, ...]:
    """Sort key that orders the numbers in a file name by value (``v10`` after ``v9``)."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name))


def find_default_policy(bases: tuple[Path, ...] | None = None) -> Path | None:
    """``$MILO_POLICY``, else the newest ``policies/*.pt`` (highest version in its name) of the
    source checkout or the working directory (or of ``bases``), else None."""
    import os

    if os.environ.get(POLICY_ENV_VAR):
        return Path(os.environ[POLICY_ENV_VAR])
    for base in bases or (Path(__file__).resolve().parents[3], Path.cwd()):
        found = sorted((base / "policies").glob("*.pt"), key=_version_key)
        if found:
            return found[-1]
    return None
