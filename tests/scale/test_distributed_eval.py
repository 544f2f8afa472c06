"""``milo eval`` and ``milo train --eval-only`` on Ray workers: the same records as one process,
episode by episode, and a worker that dies loses only its own batch."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from milo.cli import main
from milo.eval.controllers import CostmapController, PolicyController, StepContext
from milo.eval.runner import EvalConfig, run_eval
from milo.scale.executor import RayConfig, RayExecutor
from milo.world.scenario import load_scenario

CFG = EvalConfig(episodes=3, max_batch=2, max_steps=10)
"""Two scenarios of 3 episodes in batches of 2: four batches, four tasks."""


@pytest.fixture(scope="module")
def scenarios() -> list[tuple[str, object]]:
    return [(n, load_scenario(n)) for n in ("s_bridge", "narrow_doorway")]


def test_episodes_are_identical_in_one_process_and_on_1_or_2_workers(
        ray_session: ModuleType, tiny_policy: Path, scenarios: list) -> None:
    controller = PolicyController(tiny_policy)
    local = run_eval(controller, scenarios, CFG, progress=False)
    assert local["executor"] == "process"
    for workers in (1, 2):
        with RayExecutor(RayConfig(workers=workers)) as ex:
            remote = run_eval(controller, scenarios, CFG, progress=False, executor=ex)
        assert (remote["executor"], remote["workers"], remote["ray_address"]) == ("ray", workers, None)
        assert remote["scenarios"] == local["scenarios"]  # every record of every episode, trajectories included
    assert local["overall"]["episodes"] == 6 and local["overall"]["errors"] == 0


class DiesOnSingleBatches:
    """The costmap, except that a worker given a batch of one episode exits at its first step (once
    when ``marker`` names a file to leave behind, else every time)."""

    name = "dies"

    def __init__(self, marker: Path | None) -> None:
        self.inner, self.marker, self.single = CostmapController(), marker, False

    def reset(self, num_envs: int) -> None:
        self.inner.reset(num_envs)
        self.single = num_envs == 1

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        if self.single and (self.marker is None or not self.marker.exists()):
            if self.marker is not None:
                self.marker.touch()
            os._exit(1)  # the worker process dies, as in a crash or an out-of-memory kill
        return self.inner.command(obs, ctxs)

    def __getattr__(self, name: str) -> object:  # taken, waiting, takes_turn_requests: the costmap's
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


def test_a_worker_that_dies_loses_only_its_batch_retried_once(ray_session: ModuleType, tmp_path: Path,
                                                              scenarios: list) -> None:
    ray_session.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests/
    reference = run_eval(CostmapController(), scenarios, CFG, progress=False)
    with RayExecutor(RayConfig(workers=2)) as ex:
        once = run_eval(DiesOnSingleBatches(tmp_path / "died"), scenarios, CFG, progress=False, executor=ex)
        always = run_eval(DiesOnSingleBatches(None), scenarios, CFG, progress=False, executor=ex)
    assert (tmp_path / "died").exists()
    assert once["scenarios"] == reference["scenarios"]  # the retry ran the batch whole
    for name in ("s_bridge", "narrow_doorway"):
        eps = always["scenarios"][name]["episodes"]
        assert eps[:2] == reference["scenarios"][name]["episodes"][:2]  # the batch of two is untouched
        assert eps[2]["episode"] == 2 and eps[2]["status"] == "error" and "Worker" in eps[2]["error"]
    assert always["overall"]["errors"] == 2


def test_train_eval_only_on_workers_matches_one_process(ray_session: ModuleType, tiny_policy: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    outputs = []
    for extra in ([], ["--workers", "2"]):
        assert main(["train", "--eval-only", str(tiny_policy), "--eval-episodes", "2", *extra]) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    one, two = outputs
    assert (one["executor"], two["executor"], two["workers"]) == ("process", "ray", 2)
    assert one["give_way"] == two["give_way"] and one["blind_pedestrians"] == two["blind_pedestrians"]
