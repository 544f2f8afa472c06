"""The following handler's cost: full env steps with ``handler_model="follow"`` against the paper's
rigid handler (the reference) in the same run, same worlds, same commands, at the training render
size, the two timed in alternation; and the what-if probe the privileged planner and the BEV teacher's rewards call
(``probe_contacts``, which places a following handler where it would settle).

    python bench/handler.py [--envs 128] [--steps 100] [--repeats 5] [--size 40]
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import emit, provenance, repeat, summary

from milo.sim import make_vec_env


def _env(model: str, args: argparse.Namespace, actions: np.ndarray):
    from milo.sim.env import handler_overrides

    env = make_vec_env(args.envs, seed=0, obs_size_px=args.size, **handler_overrides(model))
    env.reset()
    for a in actions[:10]:  # warm-up: JIT compilation and caches
        env.step(a)
    return env


def _timed(env, actions: np.ndarray) -> tuple[float, float]:
    """(s per env step over ``actions``, s per probe of 105 poses per env) of one repeat."""
    def run() -> None:
        for a in actions:
            env.step(a)

    poses = np.repeat(env.poses[:, None], 105, axis=1)
    step = repeat(run, 1)[0] / len(actions)
    probe = repeat(lambda: env.probe_contacts(poses, np.full(105, 0.5)), 1)[0]
    return step, probe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--size", type=int, default=40, help="rendered BEV side in pixels (training: 40)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (args.steps, args.envs, 3)).astype(np.float32)
    envs = {m: _env(m, args, actions) for m in ("rigid", "follow")}
    # interleaved repeats, so that a machine shared with other work slows both alike
    times = {m: [] for m in envs}
    for _ in range(args.repeats):
        for m, env in envs.items():
            times[m].append(_timed(env, actions))
    (rigid_step, rigid_probe), (follow_step, follow_probe) = (np.array(times[m]).T for m in ("rigid", "follow"))
    emit({
        "benchmark": "handler",
        **provenance(),
        "config": {"envs": args.envs, "steps": args.steps, "repeats": args.repeats, "size_px": args.size,
                   "probe_poses_per_env": 105, "numba_threads": __import__("numba").get_num_threads()},
        "step_ms": {"rigid": summary(rigid_step * 1e3), "follow": summary(follow_step * 1e3)},
        "step_ratio_follow_over_rigid": float(np.median(follow_step) / np.median(rigid_step)),
        "probe_ms": {"rigid": summary(rigid_probe * 1e3), "follow": summary(follow_probe * 1e3)},
        "probe_ratio_follow_over_rigid": float(np.median(follow_probe) / np.median(rigid_probe)),
    })


if __name__ == "__main__":
    main()
