"""``milo sweep``: the sweep file's checks, the v10 card's example, and a real teacher sweep on Ray
Tune that writes its table and plot, refuses to run over itself and resumes."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

from milo.cli import main
from milo.learn.sweep import SweepConfigError, load_sweep

ROOT = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    return path


TEACHER = """name: tiny
trial: teacher
episodes: 2
validation_seeds: 1
fixed: {imitation_mpc_clearance_m: 0.4}
variants: [{}, {imitation_mpc_discount: 0.85}]
"""


def test_the_v10_card_teacher_sweep_is_the_example() -> None:
    cfg = load_sweep(ROOT / "sweeps" / "v10_teacher.yaml")
    points = cfg.points()
    assert (cfg.trial, cfg.episodes, cfg.validation_seeds, len(points)) == ("teacher", 500, 2, 10)
    assert {"imitation_mpc_discount": 0.85} in points and {} in points
    assert cfg.settings_of({"point": {}}) == {"handler_model": "rigid", "imitation_mpc_clearance_m": 0.4,
                                              "imitation_mpc_clearance_cost": 4.0}


@pytest.mark.parametrize("text, expected", [
    (TEACHER + "epsiodes: 3\n", "top level: unknown key 'epsiodes' (did you mean episodes?)"),
    (TEACHER.replace("imitation_mpc_discount", "imitation_mpc_dicount"),
     "variants[1].imitation_mpc_dicount: unknown setting (did you mean imitation_mpc_discount?)"),
    (TEACHER + "space: {learning_rate: [0.001]}\n", "learning_rate: has no effect on a teacher trial"),
    (TEACHER.replace("0.85", "fast"), "variants[1].imitation_mpc_discount: expected a finite number, got 'fast'"),
    (TEACHER.replace("teacher", "dagger", 1), "trial: expected one of ppo, imitate, teacher, got 'dagger'"),
    ("name: p\ntrial: ppo\nfixed: {num_envs: 2}\n", "time_budget_s: a ppo trial needs a training budget"),
    ("name: p\ntrial: ppo\ntime_budget_s: 5\nsearch: random\nspace: {learning_rate: {uniform: [1, 0]}}\n",
     "space.learning_rate.uniform: expected [lo, hi] with lo < hi"),
    ("name: p\ntrial: ppo\ntime_budget_s: 5\nspace: {num_envs: [2, 0]}\n", "trial 1 (num_envs=0): num_envs"),
])
def test_a_sweep_file_that_cannot_run_is_one_line(tmp_path: Path, text: str, expected: str) -> None:
    with pytest.raises(SweepConfigError, match=None) as err:
        load_sweep(_write(tmp_path, text))
    assert expected in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith(str(tmp_path / "sweep.yaml"))


def test_unknown_key_through_the_cli_exits_2_and_touches_nothing(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "out" / "tiny").mkdir(parents=True)
    (tmp_path / "out" / "tiny" / "results.md").write_text("earlier")
    path = _write(tmp_path, TEACHER + "seeds: 3\n")
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("milo sweep: ") and "unknown key 'seeds'" in err and err.count("\n") == 1
    assert (tmp_path / "out" / "tiny" / "results.md").read_text() == "earlier"


def test_without_ray_the_sweep_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` meets where Ray is not installed
    assert main(["sweep", str(_write(tmp_path, TEACHER)), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith('milo sweep: milo sweep needs Ray, which is not installed: pip install -e ".[scale]"')
    assert err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_a_teacher_sweep_runs_refuses_to_overwrite_and_resumes(ray_session: ModuleType, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    path, out = _write(tmp_path, TEACHER), tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 0, capsys.readouterr().err
    table = capsys.readouterr().out
    root = out / "tiny"
    assert "| base |" in table and "| imitation_mpc_discount=0.85 |" in table
    assert (root / "sweep.png").stat().st_size > 0 and (root / "results.md").read_text().count("\n| ") == 3
    trials = json.loads((root / "results.json").read_text())["trials"]
    assert len(trials) == 2 and all(t["error"] is None and t["episodes"] == 2 for t in trials)
    assert sorted(p.name for p in (root / "runs").iterdir()) == sorted(t["trial"] for t in trials)

    before = (root / "results.json").read_text()
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    assert "a sweep of this name exists; --resume continues it" in capsys.readouterr().err
    assert (root / "results.json").read_text() == before

    assert main(["sweep", str(path), "--out", str(out), "--resume"]) == 0, capsys.readouterr().err  # nothing rerun
    again = json.loads((root / "results.json").read_text())["trials"]
    assert [t["success_rate"] for t in again] == [t["success_rate"] for t in trials]
