"""Scale-out on Ray: ``milo eval`` with Ray workers against one process, per-task overhead, and
episodes per second against workers on a simulated cluster (several local Ray nodes).

    milo bench scale --part speedup --json out/bench_scale_speedup.json     # ~5 min + the Ray run
    milo bench scale --part overhead
    milo bench scale --part cluster --nodes 1 2 3 4

speedup: the shipped policy on the shipped scenarios (``--episodes`` each) and ``--generated``
generated episodes, once in this process (the reference) and once with ``--workers 2`` on a local
Ray, in the same run; the records must be identical, and the ratio
is of end-to-end wall times (Ray's start and the workers' imports included). overhead: an empty
Ray task's round trip, and an evaluation task's (one episode of one step) against the same call
in this process. cluster: ``ray.cluster_utils.Cluster`` with N one-CPU nodes, an evaluation (4
scenarios x ``--cluster-episodes`` in batches of ``--cluster-batch``, at most ``--cluster-max-steps``
steps each) sent to it through its address as ``--ray-address`` would. Load averages are recorded
beside each part: the machine is shared.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from _common import emit, provenance, summary

from milo.eval.controllers import PolicyController
from milo.eval.runner import BatchJob, EvalConfig, run_eval, run_job
from milo.scale.executor import LocalExecutor, RayConfig, RayExecutor
from milo.world.scenario import list_scenarios, load_scenario

POLICY = Path(__file__).resolve().parents[1] / "policies" / "milo_cnn_v10.pt"


def _load() -> dict[str, float]:
    one, five, fifteen = os.getloadavg()
    return {"1min": one, "5min": five, "15min": fifteen}


def _scenarios(names: list[str] | None) -> list[tuple[str, object]]:
    worlds = [load_scenario(n) for n in (names or [str(p) for p in list_scenarios()])]
    return [(w.name, w) for w in worlds]


def _timed_eval(cfg: EvalConfig, scenarios: list, generated: int,
                workers: int | None = None) -> tuple[dict, dict[str, float]]:
    """One evaluation end to end: (result, {"start_s", "eval_s", "total_s"})."""
    controller = PolicyController(POLICY)
    t0 = time.perf_counter()
    if workers is None:
        result = run_eval(controller, scenarios, cfg, generated=generated, progress=False)
        t1 = t0
    else:
        with RayExecutor(RayConfig(workers=workers)) as ex:
            t1 = time.perf_counter()
            result = run_eval(controller, scenarios, cfg, generated=generated, progress=False, executor=ex)
    t2 = time.perf_counter()
    return result, {"start_s": t1 - t0, "eval_s": t2 - t1, "total_s": t2 - t0}


def speedup(args: argparse.Namespace) -> dict:
    scenarios = _scenarios(args.scenarios)
    cfg = EvalConfig(episodes=args.episodes, keep_trajectories=False)
    warm = dataclasses.replace(cfg, episodes=1, max_steps=2)
    run_eval(PolicyController(POLICY), scenarios[:1], warm, progress=False)  # numba's cache, torch: loaded once here
    load_before = _load()
    one, t_one = _timed_eval(cfg, scenarios, generated=args.generated)
    load_mid = _load()
    two, t_two = _timed_eval(cfg, scenarios, generated=args.generated, workers=2)
    episodes = one["overall"]["episodes"]
    return {
        "config": {"policy": POLICY.name, "scenarios": len(scenarios), "episodes_per_scenario": args.episodes,
                   "generated": args.generated, "episodes": episodes, "max_batch": cfg.max_batch},
        "identical_records": one["scenarios"] == two["scenarios"],
        "one_process_s": t_one["total_s"],
        "workers_2": {"total_s": t_two["total_s"], "ray_start_s": t_two["start_s"], "eval_s": t_two["eval_s"]},
        "speedup_end_to_end": t_one["total_s"] / t_two["total_s"],
        "speedup_eval_only": t_one["total_s"] / t_two["eval_s"],
        "episodes_per_s": {"one_process": episodes / t_one["total_s"], "workers_2": episodes / t_two["total_s"]},
        "load_average": {"before": load_before, "between": load_mid, "after": _load()},
    }


def _noop(x: int) -> int:
    return x


def overhead(args: argparse.Namespace) -> dict:
    """Per-task overhead: an evaluation task of one episode of one step on one worker against the same
    call here, single-threaded as the workers are, alternated so that the shared machine's load
    drifts over both alike; and an empty task's round trip."""
    import numba
    import torch

    numba.set_num_threads(1)
    torch.set_num_threads(1)
    world = load_scenario("s_bridge")
    cfg = EvalConfig(episodes=1, max_steps=1, keep_trajectories=False)
    load_before = _load()
    job = BatchJob(world=world, first=0, size=1, cfg=cfg, controller=LocalExecutor().share(PolicyController(POLICY)))
    run_job(job)
    here, task, noop = [], [], []
    with RayExecutor(RayConfig(workers=1)) as ex:
        remote_job = dataclasses.replace(job, controller=ex.share(PolicyController(POLICY)))
        ex.map(run_job, [remote_job])  # the worker imports milo and fetches the policy once
        ex.map(_noop, [0])
        for _ in range(args.repeats):
            here.append(_time(lambda: run_job(job)))
            task.append(_time(lambda: ex.map(run_job, [remote_job])))
            noop.append(_time(lambda: ex.map(_noop, [0])))
    here_a, task_a = np.array(here), np.array(task)
    return {
        "empty_task_round_trip_ms": summary(1e3 * np.array(noop)),
        "eval_task_ms": summary(1e3 * task_a),
        "same_call_in_process_ms": summary(1e3 * here_a),
        "eval_task_overhead_ms": summary(1e3 * (task_a - here_a)),
        "repeats": args.repeats,
        "load_average": {"before": load_before, "after": _load()},
    }


def _time(fn: object) -> float:
    t0 = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - t0


def cluster(args: argparse.Namespace) -> dict:
    import ray
    from ray.cluster_utils import Cluster

    scenarios = _scenarios(args.scenarios or ["s_bridge", "bin_planter", "narrow_doorway", "zara_sidewalk"])
    cfg = EvalConfig(episodes=args.cluster_episodes, max_batch=args.cluster_batch, max_steps=args.cluster_max_steps,
                     keep_trajectories=False)
    rows, reference = [], None
    for nodes in args.nodes:
        c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        for _ in range(nodes - 1):
            c.add_node(num_cpus=1)
        c.wait_for_nodes()
        load_before = _load()
        rates = []
        try:
            with RayExecutor(RayConfig(address=c.address)) as ex:
                controller = PolicyController(POLICY)
                run_eval(controller, scenarios[:1], dataclasses.replace(cfg, episodes=1, max_steps=2),
                         progress=False, executor=ex)  # every worker process started and importing
                for _ in range(args.cluster_repeats):
                    t0 = time.perf_counter()
                    result = run_eval(controller, scenarios, cfg, progress=False, executor=ex)
                    rates.append(result["overall"]["episodes"] / (time.perf_counter() - t0))
                    reference = reference or result["scenarios"]
                    assert result["scenarios"] == reference, "records changed with the number of nodes"
                described = ex.describe()
        finally:
            ray.shutdown()
            c.shutdown()
        rows.append({"nodes": nodes, "workers": described["workers"], "ray_nodes": described["ray_nodes"],
                     "episodes_per_s": summary(np.array(rates)), "load_average_before": load_before})
    return {"config": {"scenarios": [n for n, _ in scenarios], "episodes_per_scenario": args.cluster_episodes,
                       "max_steps": args.cluster_max_steps,
                       "max_batch": args.cluster_batch, "cpus_per_node": 1, "repeats": args.cluster_repeats},
            "rows": rows, "identical_records_across_nodes": True}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("speedup", "overhead", "cluster"), nargs="+", default=["overhead"])
    ap.add_argument("--scenarios", nargs="+", default=None, help="default: every shipped scenario")
    ap.add_argument("--episodes", type=int, default=3, help="speedup: episodes per scenario")
    ap.add_argument("--generated", type=int, default=64, help="speedup: generated episodes beside the scenarios")
    ap.add_argument("--repeats", type=int, default=30, help="overhead: tasks timed")
    ap.add_argument("--cluster-repeats", type=int, default=2, help="cluster: runs per node count")
    ap.add_argument("--nodes", type=int, nargs="+", default=[1, 2, 3, 4], help="cluster: node counts")
    ap.add_argument("--cluster-episodes", type=int, default=4, help="cluster: episodes per scenario")
    ap.add_argument("--cluster-batch", type=int, default=2, help="cluster: episodes per task")
    ap.add_argument("--cluster-max-steps", type=int, default=40, help="cluster: steps per episode at most")
    ap.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = ap.parse_args()
    parts = {"speedup": speedup, "overhead": overhead, "cluster": cluster}
    result = {**provenance(), "benchmark": "scale",
              **{name: parts[name](args) for name in args.part}}
    emit(result)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
