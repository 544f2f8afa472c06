"""Turn requests measured: tee and cross junctions with the handler's left / right request (early and
late, straight and curved approach, handler on either side) and without one, through ``milo eval``'s
runner (the scenario's ``dpad`` fed through the runtime's D-pad state machine).

A turn scenario's goal is the end of the requested arm, a no-request scenario's the straight way on,
so ``success`` (goal reached, no wall, obstacle or pedestrian contact) is the issue's "requested arm
reached without contact" and "straight on". A tee that ends (no way on) without a request has no
goal: the pair should stop and wait, scored as no contact and standing still at the end.

    python bench/turns.py --write src/milo/scenarios/turns          # the scenario files
    python bench/turns.py --policy policies/milo_cnn_v10.pt --episodes 4 [--controllers guide policy costmap]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from _common import emit, provenance

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "src" / "milo" / "scenarios" / "turns"
JUNCTION_X_M = 12.0
"""Where the approach meets the junction (the approach runs along +x to it)."""
ARM_M = 10.0
"""Distance from the junction to each goal (1 m short of it); the arms run on 5 m beyond, so that the
goal is no dead end (the guide stops the robot where a path ends in view)."""
WIDTH_M = 2.0
SPEED_MPS = 0.9
LATE_BEFORE_M = 2.5
"""A late request comes when the robot is about this far before the junction's near edge."""


def _approach(curved: bool) -> dict:
    points = [[0, -3], [5, -3], [8, 0], [JUNCTION_X_M, 0]] if curved else [[0, 0], [JUNCTION_X_M, 0]]
    return {"kind": "bezier" if curved else "polyline", "points": points, "width_m": WIDTH_M, "walls": "none"}


def _approach_length_m(curved: bool) -> float:
    if not curved:
        return JUNCTION_X_M
    t = np.linspace(0, 1, 400)[:, None]
    p = np.array([[0, -3], [5, -3], [8, 0], [JUNCTION_X_M, 0]], dtype=float)
    c = (1 - t) ** 3 * p[0] + 3 * (1 - t) ** 2 * t * p[1] + 3 * (1 - t) * t ** 2 * p[2] + t ** 3 * p[3]
    return float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum())


def scenario(layout: str, request: str, timing: str, curved: bool, handler: str) -> dict:
    """One scenario as a dict: ``layout`` cross | tee_left | tee_right | tee_end, ``request``
    none | left | right, ``timing`` early | late (ignored without a request)."""
    x = JUNCTION_X_M
    paths = [_approach(curved)]
    far = ARM_M + 5.0
    arms = {"left": [[x, 0], [x, far]], "right": [[x, 0], [x, -far]], "straight": [[x, 0], [x + far, 0]]}
    open_arms = {"cross": ("left", "right", "straight"), "tee_left": ("left", "straight"),
                 "tee_right": ("right", "straight"), "tee_end": ("left", "right")}[layout]
    for arm in open_arms:
        paths.append({"kind": "polyline", "points": arms[arm], "width_m": WIDTH_M, "walls": "none"})
    start = [1.0, -3.0, 0.0] if curved else [1.0, 0.0, 0.0]
    goal_arm = request if request != "none" else "straight"
    end = {"left": [x, ARM_M - 1.0], "right": [x, -ARM_M + 1.0], "straight": [x + ARM_M - 1.0, 0.0]}[goal_arm]
    name = f"{layout}_{request}" + (f"_{timing}" if request != "none" else "") + \
        f"_{'curved' if curved else 'straight'}_h{handler[0]}"
    out: dict[str, Any] = {
        "name": name,
        "description": f"{layout.replace('_', ' ')} junction, request {request}"
                       + (f" ({timing})" if request != "none" else "")
                       + f", {'curved' if curved else 'straight'} approach, handler on the {handler}",
        "paths": paths, "start": start, "handler": {"side": handler, "handle_length_m": 1.0},
        "speed_mps": SPEED_MPS, "time_limit_s": 40.0,
    }
    if goal_arm in open_arms:
        out["goal"] = {"center": end, "radius_m": 1.0}
    if request != "none":
        before_m = _approach_length_m(curved) - 1.0 - 0.5 * WIDTH_M - LATE_BEFORE_M
        t_s = 1.0 if timing == "early" else round(max(1.0, before_m / SPEED_MPS), 1)
        out["dpad"] = [{"t_s": t_s, "button": request}]
    return out


def all_scenarios() -> list[dict]:
    """The measured set: every turn the layout offers (both timings and approaches, both handler sides),
    a request the layout cannot take (a tee's missing side: straight on), no request at each layout."""
    out = []
    for handler in ("right", "left"):
        for curved in (False, True):
            for layout in ("cross", "tee_left", "tee_right", "tee_end"):
                sides = {"cross": ("left", "right"), "tee_left": ("left",), "tee_right": ("right",),
                         "tee_end": ("left", "right")}[layout]
                for side in sides:
                    for timing in ("early", "late"):
                        out.append(scenario(layout, side, timing, curved, handler))
                out.append(scenario(layout, "none", "early", curved, handler))
    return out


def write(folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for sc in all_scenarios():
        p = folder / f"{sc['name']}.yaml"
        text = yaml.safe_dump(sc, sort_keys=False, default_flow_style=None, width=110)
        p.write_text(f"# written by bench/turns.py\n{text}")
        paths.append(p)
    return paths


def _failing(e: dict) -> bool:
    return any(e["collisions"][a][k] for a in ("robot", "handler") for k in ("wall", "obst", "ped"))


def _outcome(episodes: list[dict], has_goal: bool) -> dict:
    """Episodes that did the right thing: reached the goal without contact or, with no goal (a tee's
    end and no request), stood still at the end (last second) without contact."""
    ok = [e for e in episodes if e.get("status") == "ok"]
    if has_goal:
        good = sum(bool(e["success"]) for e in ok)
    else:
        good = 0
        for e in ok:
            robot = np.array(e["trajectory"]["robot"])
            last_s = int(round(1.0 / e["trajectory"]["dt_s"]))
            still = len(robot) > last_s and float(np.hypot(*(robot[-1, :2] - robot[-1 - last_s, :2]))) < 0.05
            good += bool(still and not _failing(e))
    return {"good": good, "episodes": len(episodes)}


def measure(controller_name: str, policy: Path | None, files: list[Path], episodes: int, seed: int) -> dict:
    """One controller on every file: per scenario, the episodes that did the right thing."""
    from milo.eval.controllers import PolicyController, make_controller
    from milo.eval.runner import EvalConfig, run_eval
    from milo.world.scenario import load_scenario

    # "guide": the policy behind the junction guide (milo.nav.turns); "policy": without it (requests cancelled)
    controller = PolicyController(policy, turn_guide=True) if controller_name == "guide" else \
        make_controller(controller_name, policy)
    viewport = controller.policy.metadata.viewport_m if isinstance(controller, PolicyController) else 4.0
    cfg = EvalConfig(episodes=episodes, seed=seed, viewport_m=viewport)
    scenarios = [(p.stem, load_scenario(p)) for p in files]
    t0 = time.perf_counter()
    rows = {}
    for name, world in scenarios:  # one at a time, each row printed to stderr as it is measured
        sc = next(iter(run_eval(controller, [(name, world)], cfg, progress=False)["scenarios"].values()))
        rows[name] = {**_outcome(sc["episodes"], world.goal is not None),
                      "dpad": sc["episodes"][0].get("dpad", []) if sc["episodes"] else []}
        print(json.dumps({"controller": controller_name, "scenario": name, **rows[name]}), file=sys.stderr,
              flush=True)
    return {"controller": controller_name, "wall_s": round(time.perf_counter() - t0, 1), "scenarios": rows}


def table(rows: dict[str, dict]) -> dict[str, dict]:
    """Shares by group: turns by layout, timing, approach and handler side; no request by layout."""
    groups: dict[str, list[int]] = {}

    def add(key: str, r: dict) -> None:
        g = groups.setdefault(key, [0, 0])
        g[0] += r["good"]
        g[1] += r["episodes"]

    for name, r in rows.items():
        layout = next(k for k in ("cross", "tee_left", "tee_right", "tee_end") if name.startswith(k + "_"))
        parts = name[len(layout) + 1:].split("_")  # request, [timing,] approach, h<side>
        if parts[0] == "none":
            add(f"no request, {layout}", r)
            continue
        add(f"turn {parts[0]}, {layout}", r)
        add(f"turn, {parts[1]} request", r)
        add(f"turn, {parts[2]} approach", r)
        add(f"turn, handler {parts[3][1:]}", r)
        add("turn, all", r)
    return {k: {"good": g, "episodes": n, "share": round(g / n, 3) if n else None} for k, (g, n) in groups.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", type=Path, default=None, metavar="DIR", help="write the scenario files and stop")
    ap.add_argument("--policy", type=Path, default=Path("policies/milo_cnn_v10.pt"))
    ap.add_argument("--controllers", nargs="+", default=["guide", "costmap"], help="guide | policy | costmap")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="*", default=None, help="scenario name prefixes to run")
    args = ap.parse_args()
    if args.write is not None:
        print("\n".join(str(p) for p in write(args.write)))
        return
    files = sorted(SCENARIO_DIR.glob("*.yaml"))
    if args.only:
        files = [f for f in files if any(f.stem.startswith(o) for o in args.only)]
    runs = [measure(c, args.policy if c != "costmap" else None, files, args.episodes, args.seed)
            for c in args.controllers]
    emit({"benchmark": "turns", **provenance(),
          "config": {"episodes": args.episodes, "seed": args.seed, "scenarios": len(files),
                     "policy": str(args.policy)},
          "results": [{**r, "table": table(r["scenarios"])} for r in runs]})


if __name__ == "__main__":
    main()
