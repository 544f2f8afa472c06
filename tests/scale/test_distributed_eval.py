"""``milo eval`` and ``milo train --eval-only`` on Ray workers: the same records as one process,
episode by episode, and a worker that dies loses only its own batch."""

from __future__ import annotations

import json
import os
import pickle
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

CFG = EvalConfig(episodes=3, max_batch=2, max_steps=8)
"""Three episodes of a scenario in batches of two: two batches, two tasks."""


def test_episodes_are_identical_in_one_process_and_on_2_workers(ray_session: ModuleType, tiny_policy: Path) -> None:
    scenarios = [("s_bridge", load_scenario("s_bridge"))]
    controller = PolicyController(tiny_policy)  # travels to the workers as the policy file's bytes
    local = run_eval(controller, scenarios, CFG, progress=False)
    with RayExecutor(RayConfig(workers=2)) as ex:
        remote = run_eval(controller, scenarios, CFG, progress=False, executor=ex)
    assert (local["executor"], local["workers"]) == ("process", 1)
    assert (remote["executor"], remote["workers"], remote["ray_address"]) == ("ray", 2, None)
    assert remote["scenarios"] == local["scenarios"]  # every record of every episode, trajectories included
    assert local["overall"]["episodes"] == 3 and local["overall"]["errors"] == 0


def test_the_policy_controller_pickles_as_its_file(tiny_policy: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy.pt"
    copy.write_bytes(tiny_policy.read_bytes())
    controller = PolicyController(copy, turn_guide=False)
    copy.unlink()  # a worker without the file still gets the policy
    back = pickle.loads(pickle.dumps(controller))
    assert (back.source, back.takes_turn_requests) == (str(copy), False)
    obs = np.zeros((2, 9, 200, 200), dtype=np.uint8)
    assert np.array_equal(back.policy.act(obs), controller.policy.act(obs))


class DiesOnSingleBatches:
    """The costmap, except that a worker given a batch of one episode logs the attempt in ``log``
    and exits at its first step, as in a crash or an out-of-memory kill."""

    name = "dies"

    def __init__(self, log: Path) -> None:
        self.inner, self.log, self.single = CostmapController(), log, False

    def reset(self, num_envs: int) -> None:
        self.inner.reset(num_envs)
        self.single = num_envs == 1

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        if self.single:
            with self.log.open("a") as f:
                f.write(f"{os.getpid()}\n")
            os._exit(1)
        return self.inner.command(obs, ctxs)

    def __getattr__(self, name: str) -> object:  # taken, waiting, takes_turn_requests: the costmap's
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


def test_a_worker_that_dies_is_retried_once_and_loses_only_its_batch(ray_session: ModuleType,
                                                                     tmp_path: Path) -> None:
    ray_session.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests/
    scenarios = [("s_bridge", load_scenario("s_bridge"))]
    reference = run_eval(CostmapController(), scenarios, CFG, progress=False)["scenarios"]["s_bridge"]["episodes"]
    with RayExecutor(RayConfig(workers=2)) as ex:
        got = run_eval(DiesOnSingleBatches(tmp_path / "attempts"), scenarios, CFG, progress=False, executor=ex)
    attempts = (tmp_path / "attempts").read_text().split()
    assert len(attempts) == 2 and attempts[0] != attempts[1]  # two processes died: the task and its one retry
    eps = got["scenarios"]["s_bridge"]["episodes"]
    assert eps[:2] == reference[:2]  # the other batch is untouched
    assert eps[2]["episode"] == 2 and eps[2]["status"] == "error" and eps[2]["error"].startswith("WorkerCrashedError")
    assert got["overall"]["errors"] == 1


def test_train_eval_only_on_workers_matches_one_process(ray_session: ModuleType, tiny_policy: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    outputs = []
    for extra in ([], ["--workers", "2"]):
        assert main(["train", "--eval-only", str(tiny_policy), "--eval-episodes", "1", *extra]) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    one, two = outputs
    assert (one["executor"], two["executor"], two["workers"]) == ("process", "ray", 2)
    assert one["give_way"] == two["give_way"] and one["blind_pedestrians"] == two["blind_pedestrians"]
