"""``milo train --config``: the recipe file checked key by key, and a tiny recipe run end to end
with rsl-rl's real runner."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from milo.cli import main
from milo.learn.recipe import RecipeError, load_recipe
from milo.nav.policy import load_policy

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "configs" / "milo_cnn_v10.yaml"

TINY = {"name": "tiny", "run_dir": "RUN", "export": "RUN/policy",
        "train": {"num_envs": 2, "num_steps_per_env": 4, "obs_size_px": 40, "max_iterations": 2,
                  "num_learning_epochs": 1, "num_mini_batches": 2, "actor_hidden_dims": [16],
                  "critic_hidden_dims": [16], "num_threads": 1, "checkpoint_interval_iters": 1,
                  "figure_interval_iters": 1},
        "validate_rounds": [0, 1], "validate_episodes": 2, "heldout_episodes": 3}


def _write(tmp_path: Path, data: dict) -> Path:
    text = yaml.safe_dump(data).replace("RUN", str(tmp_path / "run"))
    path = tmp_path / "recipe.yaml"
    path.write_text(text)
    return path


def test_the_shipped_recipe_is_v10s_command_line():
    r = load_recipe(SHIPPED)
    assert r.train.num_envs == 128 and r.train.num_steps_per_env == 16 and r.train.time_budget_s == 5000
    assert r.train.reward_coeffs == ("coll_off_robot=-2.0", "coll_off_handler=-1.0", "ahead_contact=-3.0")
    assert r.train.handler_model == "rigid" and r.pretrain_encoder is not None
    im = r.imitation
    assert im is not None and (im.rounds, im.steps_per_round, im.updates_per_round, im.max_frames) == \
        (180, 64, 200, 600000)
    assert (im.expert_share_decay, im.critic_weight, im.mirror, im.final_lr_ratio, im.regret_weight) == \
        (0.7, 0.0, True, 0.1, 0.05)
    assert (im.mpc.clearance_m, im.mpc.clearance_cost, im.mpc.discount) == (0.4, 4.0, 0.85)
    assert r.validate_rounds == (120, 140, 150, 160, 170, 179)


@pytest.mark.parametrize("change, key", [
    ({"trian": {}}, "trian: unknown key"),
    ({"train": {"num_env": 2}}, "train.num_env: unknown key"),
    ({"imitation": {"mpc": {"discount_rate": 0.9}}}, "imitation.mpc.discount_rate: unknown key"),
    ({"imitation": {"mpc": {"discount": 1.5}}}, "imitation.mpc.discount: expected a number within [0, 1]"),
    ({"train": {"learning_rate": -1e-3}}, "train.learning_rate: expected a number within [0, inf]"),
    ({"train": {"num_envs": 0}}, "train: num_envs must be at least 1"),
    ({"train": {"num_envs": 2.5}}, "train.num_envs: expected a whole number"),
    ({"train": {"mirror": True}}, "train.mirror: unknown key"),
    ({"imitation": {"mirror": "yes"}}, "imitation.mirror: expected true or false"),
    ({"train": {"handler_model": "floating"}}, "train: handler_model must be 'follow' or 'rigid'"),
    ({"validate_rounds": [5]}, "validate_rounds: 5 is past the run's last round (1)"),
])
def test_a_bad_key_or_value_is_one_line_naming_it(tmp_path, capsys, change, key):
    data = {**TINY, **change}
    if "train" in change:
        data["train"] = {**TINY["train"], **change["train"]}
    path = _write(tmp_path, data)
    with pytest.raises(RecipeError) as err:
        load_recipe(path)
    assert key in str(err.value) and str(path) in str(err.value)
    assert main(["train", "--config", str(path)]) == 2
    message = capsys.readouterr().err
    assert key in message and message.count("\n") == 1


def test_training_flags_beside_a_recipe_are_refused(tmp_path, capsys):
    assert main(["train", "--config", str(_write(tmp_path, TINY)), "--num-envs", "4"]) == 2
    assert "--num-envs belongs in the recipe file" in capsys.readouterr().err


def test_a_tiny_recipe_trains_validates_exports_and_evaluates(tmp_path, capsys):
    """Two PPO iterations with rsl-rl's runner, both rounds validated, the better exported and
    evaluated held out, from one command."""
    assert main(["train", "--config", str(_write(tmp_path, TINY)), "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["run"]["iterations"] == 2
    assert len(summary["validation"]) == 2
    assert summary["export"]["checkpoint"] in {r["checkpoint"] for r in summary["validation"]}
    load_policy(summary["export"]["torchscript"])
    heldout = json.loads(Path(summary["heldout"]["file"]).read_text())
    assert heldout["episodes"] == 3 and heldout["handler_model"] == "follow"
