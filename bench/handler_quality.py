"""A policy held out with the following handler against the paper's rigid one: the same seed's
episodes (``milo.learn.evaluate``), the rigid run checked episode by episode against the policy's
shipped evaluation (the paper's benchmark keeps its numbers), both with the handler's off-path shares.

    python bench/handler_quality.py [--policy policies/milo_cnn_v10.pt] [--episodes 200] [--blind]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _common import emit, provenance

from milo.learn.evaluate import HELDOUT_SEED, evaluate
from milo.nav.policy import load_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, default=Path("policies/milo_cnn_v10.pt"))
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--blind", action="store_true", help="pedestrians who do not give way")
    args = ap.parse_args()
    policy = load_policy(args.policy)
    runs = {}
    for model in ("rigid", "follow"):
        t0 = time.perf_counter()
        r = evaluate(policy, num_episodes=args.episodes, handler_model=model, pedestrians_give_way=not args.blind)
        d = r.to_dict()
        runs[model] = {"collision_free": d["success_rate"],
                       "collision_free_and_handler_on_path": r.success_incl_handler_offroad_rate,
                       "handler_never_off_path": 1.0 - r.collision_rates["coll_off_handler"],
                       "handler_off_path_steps": r.collision_step_rates["coll_off_handler"],
                       "robot_off_path_steps": r.collision_step_rates["coll_off_robot"],
                       "episode_rates": {k: round(v, 4) for k, v in r.collision_rates.items()},
                       "mean_forward_mps": r.mean_forward_mps, "failed": list(r.failed_episodes),
                       "wall_s": round(time.perf_counter() - t0, 1)}
    shipped = args.policy.with_suffix(".eval.json")
    check = None
    if shipped.is_file():
        key = "blind_pedestrians" if args.blind else "give_way"
        ref = json.loads(shipped.read_text())[key]
        if ref["seed"] == HELDOUT_SEED:  # the same episodes, in the same order
            same = [i for i in ref["failed_episodes"] if i < args.episodes]
            check = {"file": str(shipped), "shipped_failed_in_these_episodes": same,
                     "rigid_identical": same == runs["rigid"]["failed"]}
    emit({"benchmark": "handler_quality", **provenance(),
          "config": {"policy": str(args.policy), "episodes": args.episodes, "pedestrians_give_way": not args.blind},
          "runs": runs, "rigid_against_shipped_eval": check})


if __name__ == "__main__":
    main()
