"""The executors on a real local Ray: order, progress, single-threaded workers, and the bad input
(Ray missing, an unreachable cluster, a worker without the project) as one-line errors."""

from __future__ import annotations

import os
import site
import sys
from pathlib import Path
from types import ModuleType

import pytest

from milo.cli import main
from milo.scale.executor import LocalExecutor, RayConfig, RayExecutor, ScaleError


def test_ray_map_keeps_item_order_and_reports_each_result(ray_session: ModuleType) -> None:
    seen: list[int] = []
    items = ["NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NO_SUCH_VARIABLE_HERE"]
    with RayExecutor(RayConfig(workers=2)) as ex:
        # os.getenv runs in the worker: its environment is single-threaded for every library
        got = ex.map(os.getenv, items, on_result=lambda i, _: seen.append(i))
        assert ex.describe() == {"executor": "ray", "workers": 2, "ray_address": None, "ray_nodes": 1}
    assert got == ["1", "1", "1", None]
    assert sorted(seen) == [0, 1, 2, 3]
    assert LocalExecutor().map(len, ["ab", "c"]) == [2, 1]


def test_a_worker_without_the_project_is_named(ray_session: ModuleType) -> None:
    # a worker Python that skips site-packages' .pth files: Ray imports, the editable milo does not
    no_milo = {"py_executable": f"{sys.executable} -S",
               "env_vars": {"PYTHONPATH": os.pathsep.join(site.getsitepackages())}}
    with pytest.raises(ScaleError, match=r"^Ray node \S+ .*cannot import milo.*install the project on every"):
        RayExecutor(RayConfig(workers=2, runtime_env=no_milo)).__enter__()


def _eval_args(tmp_path: Path, *extra: str) -> list[str]:
    return ["eval", "--controller", "costmap", "--scenarios", "s_bridge", "--episodes", "1", "--max-steps", "2",
            "--no-progress", "--json", str(tmp_path / "out.json"), *extra]


@pytest.mark.parametrize("extra, expected", [
    (("--workers", "2"), "--workers needs Ray, which is not installed: pip install -e \".[scale]\""),
    (("--ray-address", "127.0.0.1:6379"), "--ray-address needs Ray"),
])
def test_without_ray_the_flags_name_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str], extra: tuple[str, ...],
                                              expected: str) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` meets where Ray is not installed
    assert main(_eval_args(tmp_path, *extra)) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
    assert not (tmp_path / "out.json").exists()


@pytest.mark.parametrize("address, expected", [
    ("127.0.0.1:9", "cannot reach the Ray cluster at 127.0.0.1:9: Connection refused"),
    ("ray://127.0.0.1:9", "cannot reach the Ray cluster at ray://127.0.0.1:9"),
    ("headnode", "--ray-address 'headnode': expected HOST:PORT"),
])
def test_an_unreachable_cluster_is_one_line_and_overwrites_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str, expected: str) -> None:
    pytest.importorskip("ray")
    (tmp_path / "out.json").write_text("earlier results")
    assert main(_eval_args(tmp_path, "--ray-address", address)) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"milo eval: {expected}") and err.count("\n") == 1
    assert (tmp_path / "out.json").read_text() == "earlier results"


def test_workers_must_be_a_positive_whole_number(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(_eval_args(tmp_path, "--workers", "0"))
    assert stop.value.code == 2
    assert "--workers: expected a whole number of workers >= 1, got '0'" in capsys.readouterr().err


def test_train_refuses_workers_beside_a_mode_that_does_not_use_them(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--export-only", "x.pt", "--workers", "2"]) == 2
    assert "--workers is for --validate or --eval-only" in capsys.readouterr().err
