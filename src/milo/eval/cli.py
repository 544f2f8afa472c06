"""``milo eval``: run controllers on scenarios and write JSON results or the comparison report.

    milo eval --controller costmap --scenarios s_bridge bin_planter --episodes 5 --json out/costmap.json
    milo eval --controller policy --policy policies/milo_cnn_v10.pt --speed 1.2 --generated 20 --json out/p.json
    milo eval --compare --policy policies/milo_cnn_v10.pt --episodes 5          # report in out/eval
    milo eval --compare out/*.json --out out/report   # report from earlier --json results

The committed report (docs/eval) is rewritten only when ``--out docs/eval`` says so.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from milo.scale.executor import Executor
    from milo.world.model import World

POLICY_SPEEDS_MPS: tuple[float, ...] = (0.6, 0.9, 1.2)
"""The policy's walking speeds in the comparison, as in the paper."""
COSTMAP_SPEED_MPS = 0.9
"""The costmap's fixed speed in the comparison."""
DEFAULT_REPORT_DIR = Path("out/eval")
"""Where ``--compare`` writes without ``--out``: an untracked folder, never the committed docs/eval."""


class ResultFileError(ValueError):
    """A ``--compare`` input is not a ``milo eval --json`` result."""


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


def _walking_speed(text: str) -> float:
    """An argparse type: a walking speed within the scenario files' range."""
    from milo.world.scenario import LIMITS

    lo, hi = LIMITS.walking_speed_mps
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a walking speed in m/s, got {text!r}") from None
    if not lo <= value <= hi:  # also refuses nan
        raise argparse.ArgumentTypeError(f"expected a walking speed in [{lo:g}, {hi:g}] m/s, got {text}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    from milo.scale.executor import add_flags

    p = subparsers.add_parser("eval", help="evaluate controllers on scenarios (metrics JSON, comparison report)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", default=None, help="policy | costmap")
    p.add_argument("--policy", type=Path, default=None, help="TorchScript policy file (controller 'policy')")
    p.add_argument("--scenarios", nargs="+", default=None, metavar="PATH",
                   help="scenario files or names from the shipped library (default: all shipped; none with "
                        "--generated only)")
    p.add_argument("--episodes", type=_whole(1), default=3, help="runs per scenario (seeded variation)")
    p.add_argument("--generated", type=_whole(0), default=0, metavar="K", help="also run K generated episodes")
    p.add_argument("--speed", type=_walking_speed, default=None, metavar="MPS",
                   help="walking speed, 0.5-1.5 m/s (default: the scenario's)")
    p.add_argument("--seed", type=_whole(0), default=0)
    p.add_argument("--handler", choices=("follow", "rigid"), default="follow",
                   help="the simulated handler: follows the robot (default) or the paper's rigid one")
    p.add_argument("--max-steps", type=_whole(1), default=None, help="cap steps per episode (smoke tests)")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the results here")
    p.add_argument("--compare", nargs="*", type=Path, default=None, metavar="JSON",
                   help="write the comparison report: from these result files, or (none given) by running the "
                        "costmap at 0.9 m/s and, with --policy, the policy at 0.6/0.9/1.2 m/s")
    p.add_argument("--out", type=Path, default=DEFAULT_REPORT_DIR,
                   help="report folder (with --compare; default %(default)s, untracked)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_flags(p, "episode batches")
    p.set_defaults(func=run)


def _scenarios(args: argparse.Namespace) -> list[tuple[str, World, str]]:
    from milo.world.scenario import SCENARIO_DIR, list_scenarios, load_scenario

    paths = args.scenarios
    if paths is None:
        paths = [] if args.generated and args.compare is None else [str(p) for p in list_scenarios()]
    out = []
    for p in paths:
        world = load_scenario(p)
        name = p if p.endswith(".yaml") else f"{p}.yaml"
        resolved = (Path(p) if Path(p).exists() else SCENARIO_DIR / name).resolve()
        # shipped scenarios are recorded by file name, so results stay readable on another checkout
        shipped = resolved.parent == SCENARIO_DIR.resolve()
        out.append((world.name, world, resolved.name if shipped else str(resolved)))
    return out


def _run_one(controller_name: str, args: argparse.Namespace, scenarios: list, speed: float | None,
             executor: Executor) -> dict:
    from milo.eval.controllers import PolicyController, make_controller
    from milo.eval.runner import EvalConfig, run_eval

    controller = make_controller(controller_name, args.policy)
    # the policy sees the viewport it was trained on; the costmap reads its own 8 m camera view
    viewport = controller.policy.metadata.viewport_m if isinstance(controller, PolicyController) else 4.0
    cfg = EvalConfig(episodes=args.episodes, seed=args.seed, speed_mps=speed, max_steps=args.max_steps,
                     viewport_m=viewport, handler_model=args.handler)
    meta = {"policy": None if args.policy is None or controller_name != "policy" else str(args.policy),
            "scenario_files": {name: src for name, _, src in scenarios}}
    return run_eval(controller, [(n, w) for n, w, _ in scenarios], cfg, generated=args.generated,
                    progress=not args.no_progress, meta=meta, executor=executor)


def _print_summary(result: dict) -> None:
    from milo.eval.report import run_label

    print(run_label(result))
    for name, sc in result["scenarios"].items():
        s = sc["summary"]
        hc = sum(s["collisions"]["handler"].values())
        rc = sum(s["collisions"]["robot"].values())
        clear = s["min_clearance_m"]["robot"]["any"]
        clear_txt = "-" if clear is None else f"{clear:.2f} m"
        print(f"  {name:22s} success {s['success_rate']:.2f}  robot coll {rc:3d}  handler coll {hc:3d}  "
              f"min clear robot {clear_txt}  errors {s['errors']}")


def load_result(path: Path) -> dict:
    """One ``milo eval --json`` result, or ``ResultFileError`` naming the file and what it lacks."""
    from milo.eval.runner import SCHEMA

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ResultFileError(f"{path}: cannot read results file ({e.strerror})") from e
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ResultFileError(f"{path}: expected a JSON results file from milo eval --json, got invalid JSON ({e})") \
            from e
    expected = f"expected a milo eval --json result (schema {SCHEMA!r})"
    if not isinstance(data, dict):
        raise ResultFileError(f"{path}: {expected}, got a JSON {type(data).__name__}")
    if data.get("schema") != SCHEMA:
        raise ResultFileError(f"{path}: {expected}, got schema {data.get('schema')!r}")
    for key, kind in (("controller", str), ("episodes_per_scenario", int), ("seed", int), ("scenarios", dict),
                      ("overall", dict)):
        if not isinstance(data.get(key), kind):
            raise ResultFileError(f"{path}: key '{key}': expected a {kind.__name__}, got {data.get(key)!r:.60}")
    for name, sc in data["scenarios"].items():
        if not (isinstance(sc, dict) and isinstance(sc.get("summary"), dict) and isinstance(sc.get("episodes"), list)
                and all(isinstance(e, dict) for e in sc["episodes"])):
            raise ResultFileError(f"{path}: key 'scenarios.{name}': expected a mapping with a 'summary' mapping and "
                                  "an 'episodes' list of mappings")
    return data


def run(args: argparse.Namespace) -> int:
    from milo.eval.controllers import ControllerError
    from milo.nav.policy import PolicyFileError
    from milo.scale.executor import ScaleError, make_executor
    from milo.world.scenario import ScenarioError

    if args.compare is not None and (args.controller is not None or args.json is not None or args.speed is not None):
        print("milo eval: --compare runs its own controllers at their own speeds and writes a report into --out; "
              "expected no --controller, --json or --speed with it", file=sys.stderr)
        return 2
    if args.compare and (args.policy is not None or args.scenarios is not None or args.generated):
        print("milo eval: --compare FILE... makes the report from those results; expected no --policy, --scenarios "
              "or --generated with them", file=sys.stderr)
        return 2
    try:
        if args.compare:
            from milo.eval.report import write_report

            results = [load_result(Path(p)) for p in args.compare]
            print(write_report(results, args.out))
            return 0
        scenarios = _scenarios(args)
        if args.compare is None and args.controller is None:
            print("milo eval: give --controller policy|costmap (or --compare)", file=sys.stderr)
            return 2
        if args.compare is None and not scenarios and not args.generated:
            print("milo eval: nothing to run: give --scenarios and/or --generated K", file=sys.stderr)
            return 2
        with make_executor(args.workers, args.ray_address) as executor:
            if args.compare is not None:
                return _compare(args, scenarios, executor)
            result = _run_one(args.controller, args, scenarios, args.speed, executor)
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result, indent=1))
    except (ControllerError, PolicyFileError, ScenarioError, ResultFileError, ScaleError) as e:
        print(f"milo eval: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"milo eval: cannot write {e.filename or args.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    _print_summary(result)
    if args.json is not None:
        print(f"wrote {args.json}")
    return _failed_runs([result])


def _failed_runs(results: list[dict]) -> int:
    """1 (and why, on stderr) when every episode of a run failed, else 0: such a run measured nothing."""
    from milo.eval.report import run_label

    failed = [r for r in results if r["overall"]["episodes"] and r["overall"]["errors"] == r["overall"]["episodes"]]
    for r in failed:
        first = next(e["error"] for sc in r["scenarios"].values() for e in sc["episodes"] if e.get("error"))
        print(f"milo eval: every episode of {run_label(r)} failed (first: {first})", file=sys.stderr)
    return 1 if failed else 0


def _compare(args: argparse.Namespace, scenarios: list, executor: Executor) -> int:
    from milo.eval.report import write_report

    runs = [("costmap", COSTMAP_SPEED_MPS)]
    if args.policy is not None:
        runs += [("policy", s) for s in POLICY_SPEEDS_MPS]
    results = []
    args.out.mkdir(parents=True, exist_ok=True)
    for name, speed in runs:
        result = _run_one(name, args, scenarios, speed, executor)
        (args.out / f"results_{name}_{speed:g}.json").write_text(json.dumps(result, separators=(",", ":")))
        _print_summary(result)
        results.append(result)
    print(write_report(results, args.out))
    return _failed_runs(results)
