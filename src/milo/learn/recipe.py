"""One recipe, one command: a YAML file that says how a policy is made, end to end.

``milo train --config configs/milo_cnn_v10.yaml`` runs, in order, what the file names:

1. ``pretrain_encoder`` (``EncoderPretrainConfig`` fields; left out: random CNN weights): the CNN
   pretrained to foretell contacts, written to ``RUN_DIR/encoder.pt`` and starting the run;
2. the run: ``imitation`` (``ImitationConfig`` fields, ``mpc:`` for the BEV teacher's
   ``BevMPCConfig``) trains by DAgger; without it, PPO with rsl-rl; ``train`` holds the
   ``TrainConfig`` fields of either;
3. ``validate_rounds``: those checkpoints on the validation seeds (``validate_episodes`` per
   seed), the best one exported to ``export`` (``.pt`` and ``.onnx``); none listed: the last;
4. ``heldout_episodes`` held-out episodes of the exported file, beside it as ``.eval.json``.

Every key is checked before anything runs: an unknown key, a value of the wrong type or outside
its range is one line naming the file and the key (``RecipeError``), so a typo never trains for an
hour under a default. The experiment history behind a recipe's values is in the model card
(``policies/README.md``), not here.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from milo.errors import read_yaml
from milo.learn.config import EncoderPretrainConfig, ExpertConfig, ImitationConfig, TrainConfig
from milo.nav.mpc import BevMPCConfig

TOP_KEYS: tuple[str, ...] = ("name", "run_dir", "export", "train", "pretrain_encoder", "imitation",
                             "validate_rounds", "validate_episodes", "heldout_episodes")
"""The keys a recipe file may hold."""

UNIT_INTERVAL: frozenset[str] = frozenset({
    "gamma", "lam", "clip_param", "pedestrian_give_way_prob", "expert_share_decay", "final_lr_ratio", "discount",
    "action_memory", "desired_kl", "entropy_coef"})
"""Fields whose values are shares or discounts, within [0, 1]."""


class RecipeError(ValueError):
    """A recipe file that cannot run: says the file, the key and what was expected."""


@dataclass(frozen=True, kw_only=True)
class Recipe:
    """A loaded recipe file (module docstring)."""

    name: str
    source: Path
    run_dir: Path
    export: Path
    """Export stem: ``EXPORT.pt``, ``EXPORT.onnx`` and ``EXPORT.eval.json``."""
    train: TrainConfig
    pretrain_encoder: EncoderPretrainConfig | None
    imitation: ImitationConfig | None
    validate_rounds: tuple[int, ...] = ()
    validate_episodes: int = 500
    heldout_episodes: int = 500


def _check_value(where: str, value: Any, hint: Any, name: str) -> Any:
    """``value`` converted to the field type ``hint`` (lists to tuples), or ``RecipeError`` at ``where``."""
    origin = typing.get_origin(hint)
    if origin is tuple:
        item = typing.get_args(hint)[0]
        if not isinstance(value, list):
            raise RecipeError(f"{where}: expected a list, got {value!r}")
        return tuple(_check_value(f"{where}[{i}]", v, item, name) for i, v in enumerate(value))
    if hint is bool:
        if not isinstance(value, bool):
            raise RecipeError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise RecipeError(f"{where}: expected text, got {value!r}")
        return value
    if hint in (int, float):
        whole = hint is int
        ok = not isinstance(value, bool) and isinstance(value, int if whole else int | float) and math.isfinite(value)
        if not ok:
            raise RecipeError(f"{where}: expected {'a whole number' if whole else 'a finite number'}, got {value!r}")
        lo, hi = (0.0, 1.0) if name in UNIT_INTERVAL else (0.0, math.inf)
        if not lo <= value <= hi and not where.endswith("]"):  # list items (actions, offsets) may be negative
            raise RecipeError(f"{where}: expected a number within [{lo:g}, {hi:g}], got {value!r}")
        return float(value) if not whole else value
    raise RecipeError(f"{where}: cannot be set from a recipe file")


def _config(cls: type, data: Any, where: str, nested: dict[str, type] | None = None) -> Any:
    """A ``cls`` dataclass from a mapping of its fields (``nested``: sub-mappings as dataclasses)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise RecipeError(f"{where}: expected a mapping of {cls.__name__} fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in data.items():
        at = f"{where}.{key}"
        if key not in fields:
            raise RecipeError(f"{at}: unknown key; expected one of {', '.join(sorted(fields))}")
        if nested and key in nested:
            values[key] = _config(nested[key], value, at)
        else:
            values[key] = _check_value(at, value, hints[key], key)
    try:
        return cls(**values)
    except (ValueError, TypeError) as e:
        raise RecipeError(f"{where}: {e}") from None


def load_recipe(path: str | Path) -> Recipe:
    """The recipe in ``path``, every key checked (``RecipeError``, one line, naming file and key)."""
    path = Path(path)
    data = read_yaml(path, "recipe", RecipeError)
    if not isinstance(data, dict):
        raise RecipeError(f"{path}: expected a mapping with keys {', '.join(TOP_KEYS)}")
    where = str(path)
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise RecipeError(f"{where}: {unknown[0]}: unknown key; expected one of {', '.join(TOP_KEYS)}")
    for key in ("name", "run_dir", "export"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise RecipeError(f"{where}: {key}: expected text, got {data.get(key)!r}")
    train = _config(TrainConfig, data.get("train"), f"{where}: train")
    pretrain = None if data.get("pretrain_encoder") is None else \
        _config(EncoderPretrainConfig, data["pretrain_encoder"], f"{where}: pretrain_encoder")
    if pretrain is not None and (train.init_encoder or train.init_from):
        raise RecipeError(f"{where}: train.init_encoder / init_from: the recipe pretrains its own encoder")
    nested = {"mpc": BevMPCConfig, "expert": ExpertConfig}
    imitation = None if data.get("imitation") is None else \
        _config(ImitationConfig, data["imitation"], f"{where}: imitation", nested)
    counts = {}
    for key, default in (("validate_episodes", 500), ("heldout_episodes", 500)):
        counts[key] = _check_value(f"{where}: {key}", data.get(key, default), int, key)
    rounds = _check_value(f"{where}: validate_rounds", data.get("validate_rounds", []), tuple[int, ...], "")
    last = (imitation.rounds if imitation is not None else train.max_iterations) - 1
    late = [r for r in rounds if r > last]
    if late:
        raise RecipeError(f"{where}: validate_rounds: {late[0]} is past the run's last round ({last})")
    return Recipe(name=data["name"], source=path, run_dir=Path(data["run_dir"]), export=Path(data["export"]),
                  train=train, pretrain_encoder=pretrain, imitation=imitation, validate_rounds=rounds, **counts)


def run_recipe(recipe: Recipe, *, progress: bool = True) -> dict[str, Any]:
    """Make the recipe's policy (module docstring); returns the summary that ``milo train`` prints."""
    from milo.learn.curve import validate
    from milo.learn.evaluate import evaluate
    from milo.learn.train import export_checkpoint, train
    from milo.nav.policy import load_policy

    started = time.perf_counter()
    config = recipe.train
    summary: dict[str, Any] = {"recipe": recipe.name, "source": str(recipe.source)}
    if recipe.pretrain_encoder is not None:
        from milo.learn.pretrain import pretrain_encoder

        recipe.run_dir.mkdir(parents=True, exist_ok=True)
        enc = pretrain_encoder(config, recipe.pretrain_encoder, recipe.run_dir / "encoder.pt", progress=progress)
        config = dataclasses.replace(config, init_encoder=str(enc.path))
        summary["encoder"] = {"path": str(enc.path), "wall_s": round(enc.wall_s, 1),
                              "heldout_auc": [round(a, 3) for a in enc.heldout_auc]}
    if recipe.imitation is not None:
        from milo.learn.imitate import imitate

        result = imitate(config, recipe.imitation, recipe.run_dir, progress=progress)
    else:
        result = train(config, recipe.run_dir, progress=progress)
    summary["run"] = {"checkpoint": str(result.checkpoint), "iterations": result.iterations,
                      "env_steps": result.env_steps, "wall_s": round(result.wall_s, 1)}
    chosen = result.checkpoint
    if recipe.validate_rounds:
        paths = [recipe.run_dir / f"model_{r}.pt" for r in recipe.validate_rounds]
        rows = validate(paths, num_episodes=recipe.validate_episodes, progress=progress)
        best = max((r for r in rows if "error" not in r), key=lambda r: r["success_rate"])
        chosen = Path(best["checkpoint"])
        summary["validation"] = [{k: r.get(k) for k in ("checkpoint", "success_rate", "mean_forward_mps")}
                                 for r in rows]
    pt, onnx_path = export_checkpoint(chosen, recipe.export,
                                      extra={"command": f"milo train --config {recipe.source}"})
    summary["export"] = {"checkpoint": str(chosen), "torchscript": str(pt), "onnx": str(onnx_path)}
    if recipe.heldout_episodes:
        ev = evaluate(load_policy(pt), num_episodes=recipe.heldout_episodes, handler_model=config.handler_model)
        out = Path(f"{recipe.export}.eval.json")
        out.write_text(json.dumps(ev.to_dict(), indent=2) + "\n")
        result_dict = ev.to_dict()
        summary["heldout"] = {"file": str(out), "collision_free_rate": result_dict["success_rate"],
                              "mean_forward_mps": ev.mean_forward_mps, "handler_model": ev.handler_model}
    summary["wall_s"] = round(time.perf_counter() - started, 1)
    return summary
