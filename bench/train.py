"""Learning throughput of the shipped training configuration: env steps consumed per second by
rsl-rl's PPO, with the simulator, the rollout's policy inference and the PPO update timed apart;
the reference, measured in the same run, is the bare simulator at the same batch and size.

    milo bench train [--iterations 5] [--obs-size-px 40] [--num-envs 16] [--num-threads 2]

Other flags are ``TrainConfig`` fields; use them to measure alternatives (resolution, envs,
steps, shared encoder, threads) with the same script.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as milo train does, before torch loads OpenMP

import numpy as np
import torch
from _common import emit, provenance, repeat, summary

from milo.learn.config import TrainConfig
from milo.learn.train import _make_runner
from milo.sim import make_vec_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=5, help="timed PPO iterations (after one warm-up)")
    ap.add_argument("--obs-size-px", type=int, default=None)
    ap.add_argument("--num-envs", type=int, default=None)
    ap.add_argument("--num-steps-per-env", type=int, default=None)
    ap.add_argument("--num-threads", type=int, default=None)
    ap.add_argument("--share-cnn-encoder", action=argparse.BooleanOptionalAction, default=None)
    ap.add_argument("--channels-last", action="store_true", help="convert actor and critic to channels_last")
    args = ap.parse_args()
    overrides = {k: v for k, v in vars(args).items() if k not in ("iterations", "channels_last") and v is not None}
    config = dataclasses.replace(TrainConfig(), **overrides)
    torch.set_num_threads(config.num_threads)
    torch.manual_seed(0)

    runner = _make_runner(config, None, env_seed=0)
    if args.channels_last:
        runner.alg.actor.to(memory_format=torch.channels_last)
        runner.alg.critic.to(memory_format=torch.channels_last)
    env = runner.env
    rows: list[dict[str, float]] = []
    clock = {"t": time.perf_counter(), "sim": 0.0}

    def on_iteration(r: object, it: int, loss: dict, stats: dict) -> None:
        now = time.perf_counter()
        update = now - env.last_step_end_s
        rows.append({"iteration_s": now - clock["t"], "update_s": update,
                     "rollout_s": now - clock["t"] - update, "sim_s": env.sim_time_s - clock["sim"]})
        clock["t"], clock["sim"] = now, env.sim_time_s

    runner.iteration_callbacks.append(on_iteration)
    runner.learn(1 + args.iterations)
    timed = rows[1:]
    samples = config.num_envs * config.num_steps_per_env
    col = {k: np.array([r[k] for r in timed]) for k in timed[0]}

    sim = make_vec_env(config.num_envs, seed=0, obs_size_px=config.obs_size_px)
    sim.reset()
    zeros = np.zeros((config.num_envs, 3), dtype=np.float32)
    for _ in range(10):
        sim.step(zeros)
    sim_s = repeat(lambda: [sim.step(zeros) for _ in range(config.num_steps_per_env)], max(3, args.iterations))

    emit({
        "benchmark": "train",
        **provenance(),
        "config": {**config.to_dict(), "iterations_timed": args.iterations, "samples_per_iteration": samples,
                   "channels_last": args.channels_last, "torch": torch.__version__},
        "metrics": {
            "learning_env_steps_per_s": summary(samples / col["iteration_s"]),
            "iteration_s": summary(col["iteration_s"]),
            "rollout_s": summary(col["rollout_s"]),
            "rollout_sim_s": summary(col["sim_s"]),
            "rollout_policy_s": summary(col["rollout_s"] - col["sim_s"]),
            "update_s": summary(col["update_s"]),
            "update_share": summary(col["update_s"] / col["iteration_s"]),
        },
        "reference": {
            "what": "bare simulator (zero actions), same envs and size, no learning",
            "sim_env_steps_per_s": summary(samples / sim_s),
        },
    })


if __name__ == "__main__":
    main()
