"""``milo demo``: drive the shipped policy through a scenario and a few generated worlds, write
an animated GIF (and a still PNG) of the BEVs, and print each episode's reward terms.

Runs offline on a CPU with what the repository ships: the demo scenario and, when torch is
installed, the trained policy in ``policies/``; without one it drives straight ahead.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

PANEL_SCALE = 2
"""Each 200 px BEV is shown at this zoom (nearest neighbour, so pixels stay the contract's)."""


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


def _panel(frame_rgb: np.ndarray, title: str, subtitle: str) -> np.ndarray:
    import cv2

    big = np.repeat(np.repeat(frame_rgb, PANEL_SCALE, axis=0), PANEL_SCALE, axis=1)
    out = np.full((big.shape[0] + 36, big.shape[1], 3), 255, np.uint8)
    out[36:] = big
    cv2.putText(out, title, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(out, subtitle, (4, 31), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    return out


def run_demo(scenario: str, generated: int, steps: int, seed: int, out: Path, policy: str | None,
             quiet: bool = False) -> dict:
    """Run the demo; returns per-episode summed reward terms and collision counts."""
    import imageio.v2 as imageio
    from tqdm import tqdm

    from milo.sim import COLLISION_TERMS, make_vec_env
    from milo.spec import frame_from_stack
    from milo.world.scenario import load_scenario

    name, act = _controller(policy, quiet)
    world = load_scenario(scenario)
    # autoreset, so that every episode of a batch ends on its own; an ended one is frozen here
    envs = [("scenario " + world.name, make_vec_env(1, seed=seed, scenario=world))]
    if generated:
        envs.append(("generated", make_vec_env(generated, seed=seed)))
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
    for _ in tqdm(range(steps), desc=f"milo demo ({name})", disable=quiet, unit="step"):
        panels = []
        for k, (_, env) in enumerate(envs):
            for e in range(env.num_envs):
                state = "done" if done[k][e] else f"t={env.t_s[e]:4.1f}s v={env.speed_mps[e]:.1f}m/s"
                panels.append(_panel(frame_from_stack(obs[k][e]), labels[len(panels)], state))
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
            ended = term | trunc
            # an episode that ended keeps its last frame (the env has already started its next one)
            obs[k] = np.where((live & ~ended)[:, None, None, None], o, obs[k])
            done[k] |= ended
        frames.append(np.concatenate(panels, axis=1))
        if all(d.all() for d in done):
            break
    out.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(out / "demo.gif", frames, duration=0.125, loop=0)
    imageio.imwrite(out / "demo.png", frames[min(len(frames) - 1, 12)])
    report = {"controller": name, "episodes": []}
    i = 0
    for k, (_, env) in enumerate(envs):
        for e in range(env.num_envs):
            report["episodes"].append({
                "episode": labels[i],
                "return": float(sum(v[e] for v in totals[k].values())),
                "reward_terms": {n: float(v[e]) for n, v in totals[k].items()},
                "collision_steps": {n: int(collisions[k][e, j]) for j, n in enumerate(COLLISION_TERMS)},
                "steps": int(lengths[k][e]),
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
        print(f"  ep{i}: {ep['episode']}")


def _run(args: argparse.Namespace) -> int:
    from milo.world.scenario import ScenarioError

    try:
        report = run_demo(args.scenario, args.generated, args.steps, args.seed, Path(args.out), args.policy)
    except ScenarioError as e:
        print(f"milo demo: {e}", file=sys.stderr)
        return 2
    _print_report(report)
    print(f"\nwrote {Path(args.out) / 'demo.gif'} and {Path(args.out) / 'demo.png'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="drive the policy through a scenario and generated worlds; write a GIF")
    p.add_argument("--scenario", default="demo_crossing", help="scenario file or shipped scenario name")
    p.add_argument("--generated", type=int, default=3, help="number of generated worlds shown beside it")
    p.add_argument("--steps", type=int, default=100, help="steps (0.25 s each) at most")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default=None, help="policy file (default: $MILO_POLICY or policies/*.pt)")
    p.add_argument("--out", default="out/demo", help="output folder")
    p.set_defaults(func=_run)
