"""``milo train``: train, resume, export and quick-evaluate the navigation policy.

Every ``TrainConfig`` field is a flag (``--num-envs 16``). With ``--resume`` the run's saved
config is the base and only the flags given are compared against it, so
``milo train --run-dir runs/a --resume`` continues exactly, ``--max-iterations`` extends a run,
and any other changed flag is refused. ``--init-from CHECKPOINT`` starts a new run from another
run's networks under a changed config (its time and steps count toward the new run's).
``--eval-only POLICY.pt`` evaluates a policy file on held-out episodes, with pedestrians giving
way and walking blind (``expert`` and ``mpc`` instead of a file: the two planners).
``--imitate`` trains the same network by DAgger from a planner instead of PPO
(``milo.learn.imitate``; its ``--imitation-*`` flags), into a new run
folder whose checkpoints ``--init-from`` can fine-tune with PPO. ``--pretrain-encoder OUT.pt``
pretrains the CNN to foretell contacts ahead (``milo.learn.pretrain``, ``EncoderPretrainConfig``
defaults) for ``--init-encoder OUT.pt``. Heavy imports stay inside the functions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import typing
from pathlib import Path

if typing.TYPE_CHECKING:
    from milo.learn.config import ImitationConfig

MPC_PREFIX = "imitation_mpc_"
"""Namespace prefix of the ``--imitation-mpc-*`` flags (``BevMPCConfig``'s numbers and candidate lists)."""

MODES: tuple[str, ...] = ("export_only", "quality_curve", "eval_only", "validate", "pretrain_encoder", "imitate",
                          "resume", "config")
"""What ``milo train`` does instead of a new PPO run; at most one per command (argparse refuses two)."""
NO_TRAINING_MODES: tuple[str, ...] = ("export_only", "quality_curve", "eval_only", "validate")
"""Modes that train nothing, so a training-configuration flag beside them would be ignored."""


def _finite(text: str) -> float:
    """An argparse type: a finite number (no flag of ``milo train`` means anything as nan or inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value


def _whole(low: int):
    """An argparse type: a whole number >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, got {value}")
        return value
    return parse


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def _add_fields(group: argparse._ArgumentGroup, cls: type, flag_prefix: str, dest_prefix: str,
                help_prefix: str = "") -> None:
    """One flag per bool, number, string or tuple field of the dataclass ``cls`` (nested configs are
    left out), from the field defaults, not ``cls()``: ``TrainConfig``'s checks import the sim."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        flag, dest, hint = flag_prefix + f.name.replace("_", "-"), dest_prefix + f.name, hints[f.name]
        if hint is bool:
            group.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction, default=argparse.SUPPRESS,
                               help=f"{help_prefix}default {f.default}")
        elif typing.get_origin(hint) is tuple:
            item = typing.get_args(hint)[0]
            group.add_argument(flag, dest=dest, type=_finite if item is float else item, nargs="*",
                               default=argparse.SUPPRESS, help=f"{help_prefix}default {' '.join(map(str, f.default))}")
        elif hint in (int, float, str):
            group.add_argument(flag, dest=dest, type=_finite if hint is float else hint, default=argparse.SUPPRESS,
                               help=f"{help_prefix}default {f.default}")


def _field_values(args: argparse.Namespace, cls: type, dest_prefix: str) -> dict[str, object]:
    """The ``_add_fields`` flags of ``cls`` that were given, by field name (lists back to tuples)."""
    names = {f.name for f in dataclasses.fields(cls)}
    values = {k.removeprefix(dest_prefix): v for k, v in vars(args).items() if k.startswith(dest_prefix)}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if k in names}


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    from milo.learn.config import TrainConfig

    group = p.add_argument_group("training configuration (defaults: TrainConfig, the paper's PPO table)")
    _add_fields(group, TrainConfig, "--", "")


def _add_imitation_flags(p: argparse.ArgumentParser) -> None:
    from milo.learn.config import ImitationConfig
    from milo.nav.mpc import BevMPCConfig

    group = p.add_argument_group("imitation (with --imitate; defaults: ImitationConfig)")
    _add_fields(group, ImitationConfig, "--imitation-", "imitation_")
    _add_fields(group, BevMPCConfig, "--imitation-mpc-", MPC_PREFIX, "the BEV teacher's setting, ")


def _imitation_config(args: argparse.Namespace) -> ImitationConfig:
    from milo.learn.config import ImitationConfig
    from milo.nav.mpc import BevMPCConfig

    values = _field_values(args, ImitationConfig, "imitation_")
    mpc = _field_values(args, BevMPCConfig, MPC_PREFIX)
    if mpc:
        values["mpc"] = BevMPCConfig(**mpc)  # type: ignore[arg-type]
    return ImitationConfig(**values)  # type: ignore[arg-type]


def _overrides(args: argparse.Namespace) -> dict[str, object]:
    from milo.learn.config import TrainConfig

    return _field_values(args, TrainConfig, "")


def _ignored_flags(args: argparse.Namespace) -> str | None:
    """Why a flag given beside the chosen mode would have no effect, or None."""
    from milo.learn.config import ImitationConfig, TrainConfig

    mode = next((m for m in MODES if getattr(args, m)), None)
    given = {k for k in vars(args) if k not in MODES}
    mpc = sorted(k for k in given if k.startswith(MPC_PREFIX))
    imitation = sorted(k for k in given if k in {"imitation_" + f.name for f in dataclasses.fields(ImitationConfig)})
    trained = given & {f.name for f in dataclasses.fields(TrainConfig)}
    if mode == "config" and (imitation or mpc or trained):
        return f"{_flag(sorted([*imitation, *mpc, *trained])[0])} belongs in the recipe file (--config)"
    if imitation and mode != "imitate":
        return f"{_flag(imitation[0])} is for --imitate"
    if mpc and mode != "imitate" and str(args.eval_only) != "mpc":
        return f"{_flag(mpc[0])} is for --imitate or --eval-only mpc"
    if (args.workers or args.ray_address) and mode not in ("validate", "eval_only"):
        return f"{'--workers' if args.workers else '--ray-address'} is for --validate or --eval-only (they run on Ray)"
    config = sorted(given & {f.name for f in dataclasses.fields(TrainConfig)})
    if config and mode in NO_TRAINING_MODES:
        return f"{_flag(config[0])} has no effect with {_flag(mode)} (it trains nothing)"
    return None


def _run(args: argparse.Namespace) -> int:
    ignored = _ignored_flags(args)
    if ignored:
        print(f"milo train: {ignored}", file=sys.stderr)
        return 2
    # before torch loads OpenMP: idle threads sleep instead of spinning; on a shared 2-core
    # machine spinning made an update step 4.8x slower (bench/train.py notes)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from milo.learn.config import TrainConfig
    from milo.learn.train import CheckpointError, checkpoint_config, export_checkpoint, latest_checkpoint, train
    from milo.scale.executor import ScaleError

    try:
        if args.config:
            from milo.learn.recipe import load_recipe, run_recipe

            print(json.dumps(run_recipe(load_recipe(args.config), progress=not args.no_progress), indent=2))
            return 0
        if args.export_only:
            pt, onnx_path = export_checkpoint(args.export_only, args.out)
            print(json.dumps({"torchscript": str(pt), "onnx": str(onnx_path)}))
            return 0
        run_dir = Path(args.run_dir)
        if args.quality_curve:
            return _quality_curve(run_dir, args)
        if args.eval_only is not None:
            return _eval_only(args)
        if args.validate:
            return _validate(args)
        overrides = _overrides(args)
        if args.pretrain_encoder:
            from milo.learn.config import EncoderPretrainConfig
            from milo.learn.pretrain import pretrain_encoder

            enc = pretrain_encoder(TrainConfig(**overrides), EncoderPretrainConfig(),  # type: ignore[arg-type]
                                   args.pretrain_encoder, progress=not args.no_progress)
            print(json.dumps({"encoder": str(enc.path), "wall_s": round(enc.wall_s, 1),
                              "heldout_auc": [round(a, 3) for a in enc.heldout_auc]}))
            return 0
        if args.imitate:
            from milo.learn.imitate import imitate

            result = imitate(TrainConfig(**overrides), _imitation_config(args), run_dir,  # type: ignore[arg-type]
                             progress=not args.no_progress)
        else:
            if args.resume:
                ckpt = latest_checkpoint(run_dir) if run_dir.is_dir() else None
                if ckpt is None:
                    raise CheckpointError(f"{run_dir}: nothing to resume (no model_<it>.pt checkpoint)")
                config = dataclasses.replace(checkpoint_config(ckpt), **overrides)  # type: ignore[arg-type]
            else:
                config = TrainConfig(**overrides)  # type: ignore[arg-type]
            result = train(config, run_dir, resume=args.resume, progress=not args.no_progress)
        pt, onnx_path = export_checkpoint(result.checkpoint, args.out or run_dir / "policy",
                                          extra={"command": " ".join(["milo", *sys.argv[1:]])})
        summary: dict[str, object] = {"checkpoint": str(result.checkpoint), "torchscript": str(pt),
                                      "onnx": str(onnx_path), "iterations": result.iterations,
                                      "env_steps": result.env_steps, "wall_s": round(result.wall_s, 1)}
        if args.eval_episodes:
            from milo.learn.evaluate import evaluate
            from milo.nav.policy import load_policy

            ev = evaluate(load_policy(pt), num_episodes=args.eval_episodes).to_dict()
            (run_dir / "eval.json").write_text(json.dumps(ev, indent=2) + "\n")
            summary["eval"] = ev
        print(json.dumps(summary, indent=2))
        return 0
    except (CheckpointError, ValueError, ScaleError) as e:
        print(f"milo train: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"milo train: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 2


def _eval_only(args: argparse.Namespace) -> int:
    from milo.learn.jobs import EvalJob, PolicyFile, run_eval_job
    from milo.scale.executor import TaskFailure, make_executor

    if str(args.eval_only) == "expert":
        from milo.learn.expert import PrivilegedExpert

        policy = PrivilegedExpert()
    elif str(args.eval_only) == "mpc":
        from milo.nav.mpc import SimBevMPC

        policy = SimBevMPC(config=_imitation_config(args).mpc)
    else:
        policy = PolicyFile(args.eval_only)
    n = args.eval_episodes or 500
    with make_executor(args.workers, args.ray_address) as executor:
        actor = executor.share(policy)
        results = executor.map(run_eval_job, [EvalJob(actor=actor, options={"num_episodes": n}),
                                              EvalJob(actor=actor, options={"num_episodes": n,
                                                                            "pedestrians_give_way": False})])
        out: dict[str, object] = {"policy": str(args.eval_only), **executor.describe()}
    for name, result in zip(("give_way", "blind_pedestrians"), results, strict=True):
        out[name] = {"error": result.error} if isinstance(result, TaskFailure) else result.to_dict()
    print(json.dumps(out, indent=2))
    return 1 if any(isinstance(r, TaskFailure) for r in results) else 0


def _validate(args: argparse.Namespace) -> int:
    from milo.learn.curve import validate
    from milo.scale.executor import make_executor

    with make_executor(args.workers, args.ray_address) as executor:
        rows = validate(args.validate, num_episodes=args.eval_episodes or 500, progress=not args.no_progress,
                        executor=executor)
        where = executor.describe()
    done = [r for r in rows if "error" not in r]
    if not done:
        print(f"milo train: every checkpoint's validation failed (first: {rows[0]['error']})", file=sys.stderr)
        return 1
    best = max(done, key=lambda r: r["success_rate"])
    print(json.dumps({"best": best["checkpoint"], **where, "checkpoints": rows}, indent=1))
    return 0 if len(done) == len(rows) else 1


def _quality_curve(run_dir: Path, args: argparse.Namespace) -> int:
    from milo.learn.curve import plot_quality_curve, quality_curve

    rows = quality_curve(run_dir, num_episodes=args.curve_episodes, every=args.curve_every,
                         progress=not args.no_progress)
    log = run_dir / "metrics.jsonl" if (run_dir / "metrics.jsonl").is_file() else run_dir / "imitation.jsonl"
    history = [json.loads(line) for line in log.read_text().splitlines() if line.strip()] if log.is_file() else []
    plot_quality_curve(rows, history, args.quality_curve, title=run_dir.name)
    print(json.dumps([{k: r[k] for k in ("it", "wall_s", "env_steps", "success_rate", "mean_forward_mps")}
                      for r in rows], indent=1))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from milo.scale.executor import add_flags

    p = sub.add_parser("train", help="train the navigation policy with PPO (rsl-rl) on the BEV simulator",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run-dir", default="runs/milo_cnn",
                   help="run folder: checkpoints, logs, figure (default %(default)s)")
    modes = p.add_mutually_exclusive_group()
    modes.add_argument("--resume", action="store_true", help="continue the latest checkpoint in --run-dir")
    modes.add_argument("--config", type=Path, default=None, metavar="YAML",
                       help="make a policy from a recipe file, end to end (milo.learn.recipe; the shipped one: "
                            "configs/milo_cnn_v10.yaml)")
    p.add_argument("--out", type=Path, default=None,
                   help="export stem: writes OUT.pt (TorchScript) and OUT.onnx (default RUN_DIR/policy)")
    modes.add_argument("--export-only", type=Path, default=None, metavar="CHECKPOINT",
                       help="only export CHECKPOINT to --out (no training)")
    p.add_argument("--eval-episodes", type=_whole(0), default=0,
                   help="after training, evaluate on this many held-out generated episodes")
    modes.add_argument("--eval-only", type=Path, default=None, metavar="POLICY",
                   help="no training: evaluate POLICY (.pt) on --eval-episodes (default 500) held-out episodes, "
                        "with pedestrians giving way and walking blind; 'expert': the privileged planner, "
                        "'mpc': the BEV planner (milo.nav.mpc) as the --imitation-mpc-* flags set it")
    modes.add_argument("--validate", type=Path, nargs="+", default=None, metavar="CHECKPOINT",
                   help="no training: evaluate CHECKPOINTs on --eval-episodes (default 500) episodes of each of the "
                        "4 validation seeds at the training resolution and name the best (choose a run's checkpoint "
                        "on these, report the held-out figure of --eval-only)")
    modes.add_argument("--quality-curve", type=Path, default=None, metavar="PNG",
                       help="no training: evaluate the checkpoints of --run-dir on held-out episodes and draw PNG")
    p.add_argument("--curve-episodes", type=_whole(1), default=100, help="episodes per checkpoint for --quality-curve")
    p.add_argument("--curve-every", type=_whole(1), default=4, help="evaluate every this many checkpoints")
    modes.add_argument("--imitate", action="store_true",
                       help="train by DAgger from a planner (--imitation-teacher) instead of PPO (milo.learn.imitate)")
    modes.add_argument("--pretrain-encoder", type=Path, default=None, metavar="OUT",
                       help="no training: pretrain the CNN to foretell contacts ahead and write OUT for --init-encoder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_flags(p, "evaluations of --validate and --eval-only")
    _add_config_flags(p)
    _add_imitation_flags(p)
    p.set_defaults(func=_run)
