"""``milo sweep``: a grid or random search over training and teacher settings with Ray Tune.

A sweep file (YAML) names the trials' kind, the settings every trial shares and the ones searched:

    name: v10_teacher            # folder OUT/NAME: Tune's state, runs/, results.md, results.json, sweep.png
    trial: teacher               # ppo | imitate (a milo train run each) | teacher (the BEV planner alone)
    search: grid                 # grid: every point; random: `samples` draws from the distributions
    samples: 1                   # random: trials; grid: repeats of every point
    time_budget_s: 600           # training wall time of each ppo / imitate trial (TrainConfig.time_budget_s)
    episodes: 500                # validation episodes per seed
    validation_seeds: 2          # the first K of milo.learn.evaluate.VALIDATION_SEEDS
    trial_cpus: 1                # CPUs Ray reserves per trial
    fixed: {imitation_mpc_clearance_m: 0.4}
    variants: [{}, {imitation_mpc_discount: 0.85}]     # grid: one point each, crossed with `space`
    space: {imitation_mpc_change_cost: [0.0, 0.1]}     # grid: lists; random: {uniform|loguniform|randint: [lo, hi]}
                                                       #   or {choice: [...]}

Settings are named as ``milo train``'s flags without the dashes: a ``TrainConfig`` field
(``learning_rate``), ``imitation_`` + an ``ImitationConfig`` field, ``imitation_mpc_`` + a
``BevMPCConfig`` field. A ppo trial trains with ``milo.learn.train.train`` (``milo train``), an
imitate trial with ``milo.learn.imitate.imitate`` (``milo train --imitate``), each in its own run
folder ``OUT/NAME/runs/TRIAL`` under its time budget, the equivalent command in its ``command.txt``;
then its last checkpoint is validated (``milo.learn.curve.validate``). A teacher trial validates
the BEV planner with its ``imitation_mpc_*`` settings, as the v10 card's teacher sweep did. The
metric is the pooled collision-free share of the validation episodes, never the held-out ones.

Every value of every grid point is checked before anything starts; a sweep file with an unknown
key or a value of the wrong kind is one line naming the file and the key. ``--resume`` continues
an interrupted sweep from Tune's state (a ppo trial resumes its run folder); without it an
existing sweep folder is refused, so no results are overwritten.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import json
import math
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from milo.errors import read_yaml

TRIALS: tuple[str, ...] = ("ppo", "imitate", "teacher")
SEARCHES: tuple[str, ...] = ("grid", "random")
DISTRIBUTIONS: tuple[str, ...] = ("uniform", "loguniform", "randint", "choice")
METRIC = "success_rate"
"""What Tune maximises: the pooled validation collision-free share."""
IMITATION_PREFIX, MPC_PREFIX = "imitation_", "imitation_mpc_"
TEACHER_TRAIN_SETTINGS: tuple[str, ...] = ("obs_size_px", "viewport_m", "handler_model")
"""The ``TrainConfig`` settings a teacher trial's validation episodes use (resolution, viewport, handler)."""


class SweepConfigError(ValueError):
    """A sweep file that cannot run: names the file, the key and what was expected."""


@dataclass(frozen=True, kw_only=True)
class SweepConfig:
    """One sweep file."""

    name: str
    """Folder of the sweep under ``milo sweep --out``."""
    trial: str
    """``ppo`` | ``imitate`` | ``teacher``."""
    search: str = "grid"
    samples: int = 1
    """random: trials drawn; grid: repeats of every point."""
    time_budget_s: float = 0.0
    """Training wall time of each ppo / imitate trial (required there; unused by teacher trials)."""
    episodes: int = 500
    """Validation episodes per seed."""
    validation_seeds: int = 2
    """How many of ``VALIDATION_SEEDS`` (the first ones) a trial is validated on."""
    trial_cpus: int = 1
    """CPUs Ray reserves for each trial."""
    fixed: dict[str, Any] = field(default_factory=dict)
    variants: tuple[dict[str, Any], ...] = ({},)
    space: dict[str, Any] = field(default_factory=dict)

    def points(self) -> list[dict[str, Any]]:
        """Grid search: every trial's searched settings (variants x the product of the space's lists)."""
        keys = list(self.space)
        return [{**v, **dict(zip(keys, combo, strict=True))} for v in self.variants
                for combo in itertools.product(*(self.space[k] for k in keys))]

    def settings_of(self, params: dict[str, Any]) -> dict[str, Any]:
        """A trial's whole settings from its Tune parameters."""
        searched = params["point"] if self.search == "grid" else params
        return {**self.fixed, **searched}


def _fields(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.name in hints}


def _settings_fields() -> dict[str, tuple[str, str, Any]]:
    """Setting name -> (which config, field name, type hint)."""
    from milo.learn.config import ImitationConfig, TrainConfig
    from milo.nav.mpc import BevMPCConfig

    out = {name: ("train", name, hint) for name, hint in _fields(TrainConfig).items()}
    out |= {IMITATION_PREFIX + n: ("imitation", n, h) for n, h in _fields(ImitationConfig).items() if n != "mpc"}
    out |= {MPC_PREFIX + n: ("mpc", n, h) for n, h in _fields(BevMPCConfig).items()}
    return out


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """``value`` as the field type ``hint`` wants (lists to tuples, ints to floats), or why not."""
    if typing.get_origin(hint) is tuple:
        if isinstance(value, list | tuple):
            return tuple(value)
        raise SweepConfigError(f"{where}: expected a list, got {value!r}")
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    if hint in (int, str, bool) and type(value) is hint:
        return value
    if isinstance(hint, type) and hint in (int, float, str, bool):
        raise SweepConfigError(f"{where}: expected {'a finite number' if hint is float else 'a ' + hint.__name__}, "
                               f"got {value!r}")
    raise SweepConfigError(f"{where}: a {hint} setting cannot be swept")


def split_settings(settings: dict[str, Any], where: str = "settings") -> dict[str, dict[str, Any]]:
    """{"train": ..., "imitation": ..., "mpc": ...} field values of a trial's settings, checked."""
    known = _settings_fields()
    out: dict[str, dict[str, Any]] = {"train": {}, "imitation": {}, "mpc": {}}
    for key, value in settings.items():
        if key not in known:
            close = difflib.get_close_matches(str(key), list(known), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise SweepConfigError(f"{where}.{key}: unknown setting{hint}; expected a TrainConfig field, "
                                   "imitation_<ImitationConfig field> or imitation_mpc_<BevMPCConfig field>")
        kind, name, hint_type = known[key]
        out[kind][name] = _coerce(value, hint_type, f"{where}.{key}")
    return out


def build_configs(settings: dict[str, Any], where: str = "settings") -> tuple[Any, Any]:
    """(TrainConfig, ImitationConfig with its BevMPCConfig) of a trial's settings; their own checks
    raise as ``SweepConfigError`` naming ``where``."""
    from milo.learn.config import ImitationConfig, TrainConfig
    from milo.nav.mpc import BevMPCConfig

    parts = split_settings(settings, where)
    try:
        return (TrainConfig(**parts["train"]),
                ImitationConfig(**parts["imitation"], mpc=BevMPCConfig(**parts["mpc"])))
    except (ValueError, TypeError) as e:
        raise SweepConfigError(f"{where}: {e}") from None


def _check_keys(data: dict[str, Any], allowed: set[str], where: str) -> None:
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise SweepConfigError(f"{where}: unknown key {key!r}{hint}; expected one of {', '.join(sorted(allowed))}")


def load_sweep(path: str | Path) -> SweepConfig:
    """A sweep file, checked whole (every grid point's configs built), or ``SweepConfigError``."""
    path = Path(path)
    data = read_yaml(path, "sweep file", SweepConfigError)
    if not isinstance(data, dict):
        raise SweepConfigError(f"{path}: expected a mapping of sweep settings, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(SweepConfig)}
    _check_keys(data, set(fields), f"{path}: top level")
    for key in ("name", "trial"):
        if key not in data:
            raise SweepConfigError(f"{path}: {key}: missing")
    if not isinstance(data["name"], str) or not data["name"] or "/" in data["name"] or data["name"].startswith("."):
        raise SweepConfigError(f"{path}: name: expected a folder name, got {data['name']!r}")
    for key, options in (("trial", TRIALS), ("search", SEARCHES)):
        if key in data and data[key] not in options:
            raise SweepConfigError(f"{path}: {key}: expected one of {', '.join(options)}, got {data[key]!r}")
    for key in ("samples", "episodes", "validation_seeds", "trial_cpus"):
        if key in data and (type(data[key]) is not int or data[key] < 1):
            raise SweepConfigError(f"{path}: {key}: expected a whole number >= 1, got {data[key]!r}")
    from milo.learn.evaluate import VALIDATION_SEEDS

    if data.get("validation_seeds", 1) > len(VALIDATION_SEEDS):
        raise SweepConfigError(f"{path}: validation_seeds: there are {len(VALIDATION_SEEDS)}, got "
                               f"{data['validation_seeds']}")
    budget = data.get("time_budget_s", 0.0)
    if isinstance(budget, bool) or not isinstance(budget, int | float) or not math.isfinite(budget) or budget < 0:
        raise SweepConfigError(f"{path}: time_budget_s: expected seconds >= 0, got {budget!r}")
    if data["trial"] != "teacher" and budget <= 0:
        raise SweepConfigError(f"{path}: time_budget_s: a {data['trial']} trial needs a training budget in seconds")
    for key in ("fixed", "space"):
        if not isinstance(data.get(key, {}), dict):
            raise SweepConfigError(f"{path}: {key}: expected a mapping of settings")
    variants = data.get("variants", [{}])
    if not isinstance(variants, list) or not variants or not all(isinstance(v, dict) for v in variants):
        raise SweepConfigError(f"{path}: variants: expected a list of mappings of settings")
    search = data.get("search", "grid")
    if search == "random" and variants != [{}]:
        raise SweepConfigError(f"{path}: variants: only with search: grid")
    cfg = SweepConfig(**{**data, "time_budget_s": float(budget), "variants": tuple(variants),
                         "fixed": data.get("fixed") or {}, "space": data.get("space") or {}})
    split_settings(cfg.fixed, f"{path}: fixed")
    for i, v in enumerate(cfg.variants):
        split_settings(v, f"{path}: variants[{i}]")
    for key, spec in cfg.space.items():
        _check_space(key, spec, search, f"{path}: space.{key}")
    if cfg.trial == "teacher":
        for key in {**cfg.fixed, **cfg.space, **{k: 0 for v in cfg.variants for k in v}}:
            if not key.startswith(MPC_PREFIX) and key not in TEACHER_TRAIN_SETTINGS:
                raise SweepConfigError(f"{path}: {key}: has no effect on a teacher trial (its settings are "
                                       f"imitation_mpc_* and {', '.join(TEACHER_TRAIN_SETTINGS)})")
    for i, settings in enumerate(_endpoints(cfg)):
        build_configs(settings, f"{path}: trial {i} ({_label(settings, cfg.fixed)})")
    return cfg


def _check_space(key: str, spec: Any, search: str, where: str) -> None:
    split_settings({key: _first_value(spec)}, where.rsplit(".", 1)[0])
    if search == "grid":
        if not isinstance(spec, list) or not spec:
            raise SweepConfigError(f"{where}: expected a list of values to try (search: grid)")
        return
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise SweepConfigError(f"{where}: expected one of {{uniform|loguniform|randint: [lo, hi]}} or "
                               "{choice: [values]} (search: random)")
    (kind, args), = spec.items()
    if not isinstance(args, list) or not args:
        raise SweepConfigError(f"{where}.{kind}: expected a list")
    if kind != "choice" and (len(args) != 2 or not all(isinstance(a, int | float) and not isinstance(a, bool)
                                                       for a in args) or not args[0] < args[1]):
        raise SweepConfigError(f"{where}.{kind}: expected [lo, hi] with lo < hi, got {args!r}")
    if kind == "loguniform" and args[0] <= 0:
        raise SweepConfigError(f"{where}.loguniform: expected lo > 0, got {args[0]!r}")


def _first_value(spec: Any) -> Any:
    if isinstance(spec, list) and spec:
        return spec[0]
    if isinstance(spec, dict) and len(spec) == 1:
        (_, args), = spec.items()
        if isinstance(args, list) and args:
            return args[0]
    return spec


def _endpoints(cfg: SweepConfig) -> list[dict[str, Any]]:
    """Settings to check before the sweep: every grid point, or each distribution's ends and choices."""
    if cfg.search == "grid":
        return [{**cfg.fixed, **p} for p in cfg.points()]
    out = []
    for key, spec in cfg.space.items():
        (kind, args), = spec.items()
        values = args if kind == "choice" else [args[0], (args[1] - 1) if kind == "randint" else args[1]]
        out += [{**cfg.fixed, key: v} for v in values]
    return out or [dict(cfg.fixed)]


def _label(settings: dict[str, Any], fixed: dict[str, Any]) -> str:
    """The settings a trial changes beside the fixed ones, ``key=value, ...`` (``base`` for none)."""
    changed = {k: v for k, v in settings.items() if k not in fixed or fixed[k] != v}
    return ", ".join(f"{k}={_fmt(v)}" for k, v in changed.items()) or "base"


def _fmt(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(list(value) if isinstance(value, tuple) else value)


def param_space(cfg: SweepConfig) -> dict[str, Any]:
    """Tune's parameter space of the sweep."""
    from ray import tune

    if cfg.search == "grid":
        return {"point": tune.grid_search(cfg.points())}
    make = {"uniform": tune.uniform, "loguniform": tune.loguniform, "randint": tune.randint}
    return {k: tune.choice(args) if kind == "choice" else make[kind](*args)
            for k, spec in cfg.space.items() for kind, args in spec.items()}


def _command(cfg: SweepConfig, settings: dict[str, Any], run_dir: Path) -> str:
    """The ``milo train`` command line that trains the same run."""
    flags = [f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, tuple | list) else v}"
             for k, v in settings.items()]
    mode = ["--imitate"] if cfg.trial == "imitate" else []
    return " ".join(["milo train", *mode, "--run-dir", str(run_dir), "--time-budget-s", f"{cfg.time_budget_s:g}",
                     *flags, "--no-progress"])


def trial_metrics(cfg: SweepConfig, settings: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """Run one trial in ``run_dir`` and return its validation figures (the metric under ``METRIC``)."""
    from milo.learn.evaluate import VALIDATION_SEEDS, evaluate

    start, label = time.monotonic(), _label(settings, cfg.fixed)
    seeds = VALIDATION_SEEDS[: cfg.validation_seeds]
    train_cfg, imitation = build_configs(settings)
    run_dir.mkdir(parents=True, exist_ok=True)
    if cfg.trial == "teacher":
        from milo.nav.mpc import SimBevMPC

        teacher = SimBevMPC(config=imitation.mpc)
        results = [evaluate(teacher, num_episodes=cfg.episodes, seed=s, obs_size_px=train_cfg.obs_size_px,
                            viewport_m=train_cfg.viewport_m, handler_model=train_cfg.handler_model) for s in seeds]
        per_seed = {str(r.seed): r.success_rate for r in results}
        forward = sum(r.mean_forward_mps for r in results) / len(results)
        checkpoint = None
    else:
        from milo.learn.curve import validate
        from milo.learn.train import latest_checkpoint

        # as many threads as the CPUs Ray reserves for the trial, unless the sweep says otherwise
        settings = {"num_threads": cfg.trial_cpus, **settings}
        train_cfg = dataclasses.replace(train_cfg, time_budget_s=cfg.time_budget_s, num_threads=settings["num_threads"])
        (run_dir / "command.txt").write_text(_command(cfg, settings, run_dir) + "\n")
        if cfg.trial == "ppo":
            from milo.learn.train import train

            result = train(train_cfg, run_dir, resume=latest_checkpoint(run_dir) is not None, progress=False)
        else:
            from milo.learn.imitate import imitate

            attempt = run_dir / f"attempt_{sum(1 for _ in run_dir.glob('attempt_*'))}"  # a restart begins afresh
            result = imitate(train_cfg, imitation, attempt, progress=False)
        checkpoint = str(result.checkpoint)
        row = validate([result.checkpoint], num_episodes=cfg.episodes, seeds=seeds)[0]
        per_seed = {s: v["success_rate"] for s, v in row["per_seed"].items()}
        forward = row["mean_forward_mps"]
    return {METRIC: sum(per_seed.values()) / len(per_seed), "per_seed": per_seed, "mean_forward_mps": forward,
            "episodes": cfg.episodes * len(seeds), "trial_wall_s": round(time.monotonic() - start, 1),
            "checkpoint": checkpoint, "label": label, "settings": settings}


def run_trial(config: dict[str, Any], cfg: SweepConfig, root: str) -> None:
    """Tune's trainable (``config``: Tune's parameters): one trial in ``root/runs/<trial name>``,
    its figures reported once."""
    from ray import tune

    name = tune.get_context().get_trial_name()
    metrics = trial_metrics(cfg, cfg.settings_of(config), Path(root) / "runs" / name)
    tune.report({**json.loads(json.dumps(metrics)), "trial": name})


def sweep_folder(cfg: SweepConfig, out_dir: Path, *, resume: bool) -> Path:
    """The sweep's folder, ``out_dir / cfg.name``; one that exists is refused unless ``resume``."""
    root = (out_dir / cfg.name).resolve()
    if root.exists() and not resume:
        raise SweepConfigError(f"{root}: a sweep of this name exists; --resume continues it, or give another name "
                               "or --out")
    return root


def run_sweep(cfg: SweepConfig, out_dir: Path, *, resume: bool = False, max_concurrent: int = 0) -> list[dict]:
    """Run (or with ``resume`` continue) the sweep into ``out_dir / cfg.name`` on the Ray session
    open now; returns the results table's rows and writes results.md, results.json and sweep.png."""
    from ray import tune

    root = sweep_folder(cfg, out_dir, resume=resume)
    trainable = tune.with_resources(tune.with_parameters(run_trial, cfg=cfg, root=str(root)), {"cpu": cfg.trial_cpus})
    if resume:
        if not tune.Tuner.can_restore(str(root)):
            raise SweepConfigError(f"{root}: no sweep to resume (run it without --resume first)")
        tuner = tune.Tuner.restore(str(root), trainable=trainable, resume_errored=True)
    else:
        tuner = tune.Tuner(
            trainable, param_space=param_space(cfg),
            tune_config=tune.TuneConfig(metric=METRIC, mode="max", num_samples=cfg.samples,
                                        max_concurrent_trials=max_concurrent or None),
            run_config=tune.RunConfig(name=cfg.name, storage_path=str(root.parent), verbose=1,
                                      failure_config=tune.FailureConfig(max_failures=1)))
    grid = tuner.fit()
    rows = []
    for result in grid:
        m = result.metrics or {}
        error = str(result.error).strip().splitlines()[-1] if result.error else None
        rows.append({"trial": m.get("trial") or Path(result.path).name[:40],
                     "label": m.get("label") or _label(cfg.settings_of(result.config), cfg.fixed),
                     **{k: m.get(k) for k in (METRIC, "per_seed", "mean_forward_mps", "episodes", "trial_wall_s",
                                              "checkpoint")}, "error": error})
    rows.sort(key=lambda r: (r[METRIC] is None, -(r[METRIC] or 0.0)))
    write_results(rows, root, cfg)
    return rows


def results_table(rows: list[dict]) -> str:
    """The Markdown table of a sweep's trials, best first."""
    lines = ["| trial | settings | validation collision-free | per seed | forward speed [m/s] | wall [s] |",
             "|---|---|---:|---|---:|---:|"]
    for r in rows:
        if r[METRIC] is None:
            lines.append(f"| {r['trial']} | {r['label']} | failed: {r['error']} | | | |")
            continue
        seeds = " / ".join(f"{100 * v:.1f}" for v in r["per_seed"].values())
        lines.append(f"| {r['trial']} | {r['label']} | {100 * r[METRIC]:.2f} % | {seeds} | "
                     f"{r['mean_forward_mps']:.2f} | {r['trial_wall_s']:.0f} |")
    return "\n".join(lines) + "\n"


def write_results(rows: list[dict], root: Path, cfg: SweepConfig) -> None:
    """results.md, results.json and sweep.png (validation rate per trial) in ``root``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root.mkdir(parents=True, exist_ok=True)
    (root / "results.md").write_text(f"# sweep {cfg.name} ({cfg.trial}, {cfg.search})\n\n" + results_table(rows))
    (root / "results.json").write_text(json.dumps({"sweep": dataclasses.asdict(cfg), "trials": rows}, indent=1) + "\n")
    done = [r for r in rows if r[METRIC] is not None][::-1]
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(done) + 1.4))
    ax.barh(range(len(done)), [100 * r[METRIC] for r in done], color="tab:blue", alpha=0.6, label="pooled")
    for i, r in enumerate(done):
        ax.plot([100 * v for v in r["per_seed"].values()], [i] * len(r["per_seed"]), "k.", ms=5)
    ax.set_yticks(range(len(done)), [r["label"] for r in done], fontsize=7)
    if done:
        lo = min(min(r["per_seed"].values()) for r in done)
        ax.set_xlim(max(0.0, 100 * lo - 5), 100)
    ax.set_xlabel("validation episodes collision-free [%] (bar: pooled, dots: per seed)")
    ax.set_title(f"milo sweep {cfg.name}")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(root / "sweep.png", dpi=90)
    plt.close(fig)
