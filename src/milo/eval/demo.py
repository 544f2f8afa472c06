"""``milo demo``: drive the shipped policy through a scenario and a few generated worlds, write
an animated GIF (and a still PNG) of the BEVs with a colour key and each episode's verdict, and
print each episode's reward terms.

Runs offline on a CPU with what the repository ships: the demo scenario and, when torch is
installed, the trained policy in ``policies/``; without one it drives straight ahead.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

import numpy as np

PANEL_SCALE = 2
"""Each 200 px BEV is shown at this zoom (nearest neighbour, so pixels stay the contract's)."""
HEADER_PX = 68
"""Rows of text above each panel: title, state (or how it ended), the robot's and the handler's contacts."""
MAX_GENERATED = 8
"""Most generated worlds shown beside the scenario (each adds a 400 px column to every frame)."""
STARTUP_NOTICE_S = 3.0
"""Say on stderr why nothing moves yet when the first frame takes longer than this: loading torch
and, on a first run, numba compiling the simulator's kernels (~20 s on 2 cores; cached after)."""

LEGEND: tuple[tuple[int, str], ...] = ((0, "off-road"), (1, "walkable"), (2, "wall"), (3, "obstacle"),
                                       (4, "pedestrian"), (5, "handler"), (6, "robot"))
"""The colour key under the panels: ``milo.spec.Label`` values and their names."""

CONTACT_NAMES: dict[str, str] = {"off": "off-road", "wall": "wall", "obst": "obstacle", "ped": "pedestrian"}
"""Collision-term kinds (``coll_<kind>_<body>``) as the verdict names them."""

END_TEXT: dict[str, str] = {"goal": "goal reached", "left_map": "left the map", "time_up": "time limit",
                            "demo_steps": "stopped by --steps"}
"""How each way an episode can end is written in the verdict."""


def _controller(policy_arg: str | None, quiet: bool):
    """(name, act function) for the demo: the policy when available, else straight ahead."""
    from milo.nav.policy import find_default_policy, load_policy

    path = Path(policy_arg) if policy_arg else find_default_policy()
    if path is None:
        if not quiet:
            print("milo demo: no policy in policies/ (set MILO_POLICY or --policy); driving straight ahead")
        return "straight", lambda obs: np.zeros((len(obs), 3), np.float32)
    try:
        policy = load_policy(path)
    except ModuleNotFoundError as e:
        if policy_arg:
            raise SystemExit(f"milo demo: {e.name} is needed to run a policy: pip install -e '.[learn]'") from e
        if not quiet:
            print(f"milo demo: torch is not installed, so {path.name} cannot run; driving straight ahead "
                  "(pip install -e '.[learn]' for the policy)")
        return "straight", lambda obs: np.zeros((len(obs), 3), np.float32)
    return path.stem, policy.act


def contact_text(steps_by_term: dict[str, int], body: str) -> str:
    """``handler: off-road 5, pedestrian 2 steps`` (steps in contact, by collision term), or
    ``handler: no contact``."""
    parts = []
    for term, n in steps_by_term.items():
        _, kind, of = term.split("_")
        if n and of == body:
            parts.append(f"{CONTACT_NAMES[kind]} {n}")
    return f"{body}: " + (", ".join(parts) + " steps" if parts else "no contact")


def verdict_text(end: str, end_s: float, steps_by_term: dict[str, int]) -> str:
    """One line: how the episode ended (``END_TEXT``), when, and the contacts of robot and handler."""
    return (f"{END_TEXT[end]} at {end_s:.1f} s; {contact_text(steps_by_term, 'robot')}; "
            f"{contact_text(steps_by_term, 'handler')}")


def _panel(frame_rgb: np.ndarray, title: str, state: str, hits: dict[str, int]) -> np.ndarray:
    import cv2

    big = np.repeat(np.repeat(frame_rgb, PANEL_SCALE, axis=0), PANEL_SCALE, axis=1)
    out = np.full((big.shape[0] + HEADER_PX, big.shape[1], 3), 255, np.uint8)
    out[HEADER_PX:] = big
    rows = [(title, 0.45, (0, 0, 0)), (state, 0.4, (60, 60, 60))]
    for body in ("robot", "handler"):
        text = contact_text(hits, body)
        rows.append((text, 0.4, (60, 60, 60) if text.endswith("no contact") else (170, 0, 0)))
    for row, (text, scale, colour) in enumerate(rows):
        cv2.putText(out, text, (4, 15 + 16 * row), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return out


def legend_strip(width_px: int) -> np.ndarray:
    """White rows with a swatch and the name of each BEV colour, wrapped to ``width_px``."""
    import cv2

    from milo.spec import PALETTE

    font, scale, row_px = cv2.FONT_HERSHEY_SIMPLEX, 0.4, 20
    places, x, y = [], 6, 0
    for label, name in LEGEND:
        w = 18 + cv2.getTextSize(name, font, scale, 1)[0][0] + 14
        if x + w > width_px and x > 6:
            x, y = 6, y + row_px
        places.append((label, name, x, y))
        x += w
    out = np.full((y + row_px + 4, width_px, 3), 255, np.uint8)
    for label, name, x, y in places:
        cv2.rectangle(out, (x, y + 5), (x + 12, y + 17), tuple(int(c) for c in PALETTE[label]), -1)
        cv2.rectangle(out, (x, y + 5), (x + 12, y + 17), (90, 90, 90), 1)
        cv2.putText(out, name, (x + 18, y + 16), font, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def _startup_notice(quiet: bool) -> threading.Timer:
    notice = threading.Timer(STARTUP_NOTICE_S, lambda: print(
        f"milo demo: still starting after {STARTUP_NOTICE_S:g} s: loading torch and the policy, and on a first run "
        "numba compiles the simulator's kernels (~20 s on 2 cores, up to a minute on a busy machine; "
        "later runs load them from numba's cache)", file=sys.stderr, flush=True))
    notice.daemon = True
    if not quiet:
        notice.start()
    return notice


def run_demo(scenario: str, generated: int, steps: int, seed: int, out: Path, policy: str | None,
             quiet: bool = False) -> dict:
    """Run the demo; returns per-episode summed reward terms, collision counts and verdicts. Episodes
    end at their goal, on leaving the map or at their time limit, whichever comes first."""
    if steps < 1 or not 0 <= generated <= MAX_GENERATED:
        raise ValueError(f"run_demo: expected steps >= 1 and 0 <= generated <= {MAX_GENERATED}, "
                         f"got steps={steps}, generated={generated}")
    import imageio.v2 as imageio
    from tqdm import tqdm

    from milo.sim import COLLISION_TERMS, make_vec_env
    from milo.spec import frame_from_stack
    from milo.world.scenario import load_scenario

    world = load_scenario(scenario)
    notice = _startup_notice(quiet)
    try:
        name, act = _controller(policy, quiet)
        # autoreset, so that every episode of a batch ends on its own; an ended one is frozen here
        envs = [("scenario " + world.name, make_vec_env(1, seed=seed, scenario=world, end_at_goal=True))]
        if generated:
            envs.append(("generated", make_vec_env(generated, seed=seed, end_at_goal=True)))
        labels = []
        obs, done, totals = [], [], []
        for title, env in envs:
            o, _ = env.reset()
            obs.append(o)
            done.append(np.zeros(env.num_envs, bool))
            totals.append({})
            labels += [title] if env.num_envs == 1 else [f"{title} #{i}" for i in range(env.num_envs)]
        frames = []
        collisions = [np.zeros((env.num_envs, len(COLLISION_TERMS)), int) for _, env in envs]
        lengths = [np.zeros(env.num_envs, int) for _, env in envs]
        ends = [np.full(env.num_envs, "demo_steps", dtype=object) for _, env in envs]
        end_s = [np.zeros(env.num_envs) for _, env in envs]

        def frame() -> np.ndarray:
            panels = []
            for k, (_, env) in enumerate(envs):
                for e in range(env.num_envs):
                    hits = dict(zip(COLLISION_TERMS, collisions[k][e].tolist(), strict=True))
                    state = f"done: {END_TEXT[ends[k][e]]} at {end_s[k][e]:.1f} s" if done[k][e] \
                        else f"t={env.t_s[e]:4.1f}s v={env.speed_mps[e]:.1f}m/s"
                    panels.append(_panel(frame_from_stack(obs[k][e]), labels[len(panels)], state, hits))
            return np.concatenate(panels, axis=1)

        for _ in tqdm(range(steps), desc=f"milo demo ({name})", disable=quiet, unit="step"):
            frames.append(frame())
            for k, (_, env) in enumerate(envs):
                if done[k].all():
                    continue
                a = act(obs[k])
                a[done[k]] = 0.0
                o, _, term, trunc, info = env.step(a)
                live = ~done[k]
                for term_name, v in info["reward_terms"].items():
                    totals[k].setdefault(term_name, np.zeros(env.num_envs))[live] += v[live]
                collisions[k][live] += info["collisions"][live]
                lengths[k][live] += 1
                ended = live & (term | trunc)
                end_s[k][live] = info["t_s"][live]
                ends[k][ended & trunc] = "time_up"
                ends[k][ended & info["left_map"]] = "left_map"
                ends[k][ended & info["goal_reached"]] = "goal"
                # an episode that ended keeps its last frame (the env has already started its next one)
                obs[k] = np.where((live & ~ended)[:, None, None, None], o, obs[k])
                done[k] |= ended
            notice.cancel()  # the first step has run every kernel
            if all(d.all() for d in done):
                break
        for d in done:
            d[:] = True  # the last frame gives every episode's verdict; the rest stopped at --steps
        frames.append(frame())
    finally:
        notice.cancel()
    legend = legend_strip(frames[0].shape[1])
    frames = [np.concatenate([f, legend], axis=0) for f in frames]
    out.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(out / "demo.gif", frames, duration=0.125, loop=0)
    imageio.imwrite(out / "demo.png", frames[min(len(frames) - 2, 12)])
    report = {"controller": name, "episodes": []}
    i = 0
    for k, (_, env) in enumerate(envs):
        for e in range(env.num_envs):
            hits = {n: int(collisions[k][e, j]) for j, n in enumerate(COLLISION_TERMS)}
            report["episodes"].append({
                "episode": labels[i],
                "return": float(sum(v[e] for v in totals[k].values())),
                "reward_terms": {n: float(v[e]) for n, v in totals[k].items()},
                "collision_steps": hits,
                "steps": int(lengths[k][e]),
                "end": str(ends[k][e]),
                "end_s": float(end_s[k][e]),
                "verdict": verdict_text(str(ends[k][e]), float(end_s[k][e]), hits),
            })
            i += 1
    return report


def _print_report(report: dict) -> None:
    eps = report["episodes"]
    names = list(eps[0]["reward_terms"])
    width = max(len(n) for n in names) + 2
    print(f"\nsummed reward terms per episode (controller: {report['controller']})")
    print("term".ljust(width) + "".join(f"{'ep' + str(i):>10}" for i in range(len(eps))))
    for n in names:
        print(n.ljust(width) + "".join(f"{ep['reward_terms'][n]:>10.2f}" for ep in eps))
    print("return".ljust(width) + "".join(f"{ep['return']:>10.2f}" for ep in eps))
    for i, ep in enumerate(eps):
        print(f"  ep{i}: {ep['episode']}: {ep['verdict']}")


def _run(args: argparse.Namespace) -> int:
    from milo.nav.policy import PolicyFileError
    from milo.world.scenario import ScenarioError

    try:
        report = run_demo(args.scenario, args.generated, args.steps, args.seed, Path(args.out), args.policy)
    except (ScenarioError, PolicyFileError) as e:
        print(f"milo demo: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"milo demo: cannot write into --out {args.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    _print_report(report)
    print(f"\nwrote {Path(args.out) / 'demo.gif'} and {Path(args.out) / 'demo.png'}")
    return 0


def _count(low: int, high: int | None = None):
    """An argparse type: a whole number in [low, high]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(
                f"expected a whole number >= {low}" + ("" if high is None else f" and <= {high}") + f", got {value}")
        return value
    return parse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="drive the policy through a scenario and generated worlds; write a GIF")
    p.add_argument("--scenario", default="demo_crossing", help="scenario file or shipped scenario name")
    p.add_argument("--generated", type=_count(0, MAX_GENERATED), default=3,
                   help=f"number of generated worlds shown beside it (0-{MAX_GENERATED})")
    p.add_argument("--steps", type=_count(1), default=100, help="steps (0.25 s each) at most")
    p.add_argument("--seed", type=_count(0), default=0)
    p.add_argument("--policy", default=None, help="policy file (default: $MILO_POLICY or policies/*.pt)")
    p.add_argument("--out", default="out/demo", help="output folder")
    p.set_defaults(func=_run)
