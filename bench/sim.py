"""Simulator throughput: full env steps (kinematics, render, rewards, resets) for a batch of envs,
with the speed-up of the numba render kernel over the plain NumPy reference, measured in one run.

    milo bench sim [--envs 64] [--steps 300] [--repeats 5] [--size 200]
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import emit, provenance, repeat, summary
from reference_render import reference_frame, reference_labels

from milo.sim import kernels, make_vec_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=300, help="env steps per timed repeat (3 episodes = 300)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size", type=int, default=200, help="rendered BEV side in pixels")
    ap.add_argument("--reference-frames", type=int, default=16, help="frames rendered by the NumPy reference")
    args = ap.parse_args()

    env = make_vec_env(args.envs, seed=0, obs_size_px=args.size)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (args.steps, args.envs, 3)).astype(np.float32)
    for a in actions[:20]:  # warm-up: JIT compilation and caches
        env.step(a)

    def run_steps() -> None:
        for a in actions:
            env.step(a)

    step_s = repeat(run_steps, args.repeats)
    steps_per_s = args.envs * args.steps / step_s
    render_s = repeat(lambda: env._render(shift=True), max(10, args.repeats * 4))
    kernel_fps = args.envs / render_s

    def run_reference() -> None:
        for e in range(args.reference_frames):
            g = env.env_grid[e % args.envs]
            p = env.poses[e % args.envs]
            lab = reference_labels(
                args.size, env.grids[g], tuple(env.grid_origins[g]), env.cfg.map_res_m, kernels.OBS_GROUND_LUT,
                p[0], p[1], p[2], env.res_m, env.obstacles[e % args.envs, : env.n_obstacles[e % args.envs]],
                env.peds[e % args.envs], env.handlers[e % args.envs], p, *env._half, True)
            reference_frame(lab)

    ref_s = repeat(run_reference, 3)
    ref_fps = args.reference_frames / ref_s
    emit({
        "benchmark": "sim",
        **provenance(),
        "config": {"envs": args.envs, "steps": args.steps, "repeats": args.repeats, "size_px": args.size,
                   "viewport_m": env.cfg.viewport_m, "episode_steps": env.cfg.episode_steps,
                   "numba_threads": __import__("numba").get_num_threads()},
        "metrics": {
            "env_steps_per_s": summary(steps_per_s),
            "kernel_render_frames_per_s": summary(kernel_fps),
            "numpy_reference_render_frames_per_s": summary(ref_fps),
            "render_speedup_vs_numpy": float(np.median(kernel_fps) / np.median(ref_fps)),
        },
    })


if __name__ == "__main__":
    main()
