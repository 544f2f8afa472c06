"""Held-out and validation evaluations as jobs for an executor (``milo.scale.executor``): one
``evaluate`` call each, in this process or as a Ray task, through ``run_eval_job`` either way, so
the figures do not depend on where they ran.

The unit is a whole ``evaluate`` call (one actor, one seed, its episodes): its episodes share one
batched env and one network call per step, and splitting them would change the batch the network
sees. ``milo train --eval-only`` is two jobs (pedestrians giving way, walking blind), ``--validate``
one per checkpoint and validation seed.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from milo.learn.evaluate import Actor, EvalResult, evaluate

if TYPE_CHECKING:
    from milo.nav.policy import Policy
    from milo.scale.executor import Shared


class PolicyFile:
    """A TorchScript policy file as an ``Actor`` that pickles as the file's bytes (a TorchScript
    module does not pickle), so that a Ray worker needs no shared storage to read it."""

    def __init__(self, path: str | Path) -> None:
        from milo.nav.policy import load_policy

        self.source = str(path)
        self._policy: Policy | None = load_policy(path)
        self._data = Path(path).read_bytes()

    def __getstate__(self) -> dict[str, Any]:
        return {"source": self.source, "data": self._data}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.source, self._data, self._policy = state["source"], state["data"], None

    @property
    def policy(self) -> Policy:
        """The loaded policy (loaded from the bytes on first use after unpickling)."""
        if self._policy is None:
            from milo.nav.policy import load_policy

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / Path(self.source).name
                path.write_bytes(self._data)
                self._policy = load_policy(path)
            self._policy.source = self.source
        return self._policy

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.policy.act(obs)

    def reset(self) -> None:
        self.policy.reset()


@dataclass(frozen=True, kw_only=True)
class EvalJob:
    """One ``evaluate`` call: the actor (shared by the jobs that evaluate it) and its arguments."""

    actor: Shared[Actor]
    options: dict[str, Any] = field(default_factory=dict)
    """``evaluate``'s keyword arguments (``num_episodes``, ``seed``, ``obs_size_px``, ...)."""


def run_eval_job(job: EvalJob) -> EvalResult:
    """The job's evaluation (the one code path of every executor)."""
    return evaluate(job.actor.get(), **job.options)
