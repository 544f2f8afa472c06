"""The following handler's cost: full env steps with ``handler_model="follow"`` against the paper's
rigid handler (the reference) in the same run, same envs, same commands, at the training render
size; and the what-if probe the privileged planner and the BEV teacher's rewards call
(``probe_contacts``, which places a following handler where it would settle).

    python bench/handler.py [--envs 128] [--steps 100] [--repeats 5] [--size 40]
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import emit, provenance, repeat, summary

from milo.sim import make_vec_env


def _step_s(model: str, args: argparse.Namespace, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from milo.sim.env import handler_overrides

    env = make_vec_env(args.envs, seed=0, obs_size_px=args.size, **handler_overrides(model))
    env.reset()
    for a in actions[:10]:  # warm-up: JIT compilation and caches
        env.step(a)

    def run() -> None:
        for a in actions:
            env.step(a)

    steps = repeat(run, args.repeats) / len(actions)
    poses = np.repeat(env.poses[:, None], 105, axis=1)
    probe = repeat(lambda: env.probe_contacts(poses, np.full(105, 0.5)), args.repeats)
    return steps, probe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size", type=int, default=40, help="rendered BEV side in pixels (training: 40)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (args.steps, args.envs, 3)).astype(np.float32)
    rigid_step, rigid_probe = _step_s("rigid", args, actions)
    follow_step, follow_probe = _step_s("follow", args, actions)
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
