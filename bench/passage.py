"""Worlds that can be passed: the privileged planner (``milo.learn.expert``, the simulator's own state,
no policy) on generated validation worlds, before (the paper's rigid handler in the paper's worlds)
and after (the following handler in worlds that keep the pair a passage), and per paper world why
it cannot be passed (``milo.sim.generate.passage_report``).

    python bench/passage.py [--episodes 100] [--seed 4000003]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import emit, provenance

from milo.learn.evaluate import VALIDATION_SEEDS, evaluate
from milo.learn.expert import PrivilegedExpert
from milo.sim.env import handler_overrides, make_vec_env
from milo.sim.generate import WorldGenConfig, passage_report


def _reports(seed: int, episodes: int, num_envs: int) -> list[str | None]:
    """``passage_report`` of the paper's worlds in evaluation order (every slot's first world, then
    every slot's second, ...): one-step episodes redraw every slot's next world at every step."""
    env = make_vec_env(min(num_envs, episodes), seed=seed, obs_size_px=8, episode_steps=1,
                       **handler_overrides("rigid"))
    env.reset()
    rows = [list(env.worlds)]
    while len(rows) * env.num_envs < episodes:
        env.step(np.zeros((env.num_envs, 3), dtype=np.float32))
        rows.append(list(env.worlds))
    return [passage_report(w, WorldGenConfig()) for row in rows for w in row][:episodes]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=VALIDATION_SEEDS[2])
    ap.add_argument("--num-envs", type=int, default=50)
    args = ap.parse_args()
    out = {}
    for model in ("rigid", "follow"):
        t0 = time.perf_counter()
        r = evaluate(PrivilegedExpert(), num_episodes=args.episodes, seed=args.seed, num_envs=args.num_envs,
                     obs_size_px=40, handler_model=model)
        d = r.to_dict()
        out[model] = {"collision_free": d["success_rate"], "failed": list(r.failed_episodes),
                      "wall_s": round(time.perf_counter() - t0, 1),
                      "episode_rates": {k: round(v, 3) for k, v in r.collision_rates.items()},
                      "mean_forward_mps": round(r.mean_forward_mps, 3)}
    reports = _reports(args.seed, args.episodes, args.num_envs)
    narrow = [i for i, rep in enumerate(reports) if rep is not None]
    emit({"benchmark": "passage", **provenance(),
          "config": {"episodes": args.episodes, "seed": args.seed, "expert": "ExpertConfig defaults",
                     "min_passage_m": WorldGenConfig().min_passage_m},
          "expert": out,
          "paper_worlds_without_passage": {"share": len(narrow) / len(reports), "episodes": narrow,
                                           "why": {str(i): reports[i] for i in narrow},
                                           "of_which_rigid_expert_failed": sorted(set(narrow) &
                                                                                  set(out["rigid"]["failed"]))},
          "share_not_passed": {m: round(1.0 - float(np.clip(v["collision_free"], 0, 1)), 3) for m, v in out.items()}})


if __name__ == "__main__":
    main()
