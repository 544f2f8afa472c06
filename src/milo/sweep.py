"""``milo sweep CONFIG.yaml``: a grid or random search over training and teacher settings on Ray
Tune, each trial in its own folder, then a results table and a plot (``milo.learn.sweep``).

    milo sweep sweeps/v10_teacher.yaml --workers 2              # the v10 card's teacher sweep
    milo sweep my_sweep.yaml --resume                           # continue an interrupted sweep
    milo sweep my_sweep.yaml --ray-address HEAD:6379 --out /shared/sweeps   # on a cluster

Results in OUT/NAME: results.md (the table, best first), results.json, sweep.png, runs/ (a folder
per trial) and Ray Tune's state. Exit 0 when every trial ran, 1 when some failed (the table says
why), 2 for a sweep file, address or folder that cannot run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from milo.scale.executor import add_flags

    p = sub.add_parser("sweep", help="grid or random search over training / teacher settings with Ray Tune",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", type=Path, metavar="CONFIG.yaml", help="the sweep file (format: milo.learn.sweep)")
    p.add_argument("--out", type=Path, default=Path("runs/sweeps"),
                   help="folder of sweeps (default %(default)s; on a cluster, storage every node shares)")
    p.add_argument("--resume", action="store_true", help="continue the sweep of this name in --out")
    add_flags(p, "trials")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from milo.learn.sweep import SweepConfigError, load_sweep, results_table, run_sweep, sweep_folder
    from milo.scale.executor import RayConfig, RayExecutor, ScaleError, import_ray

    try:
        cfg = load_sweep(args.config)
        root = sweep_folder(cfg, args.out, resume=args.resume)  # before Ray starts
        import_ray("milo sweep")  # it always runs on Ray, with or without --workers
        with RayExecutor(RayConfig(workers=args.workers, address=args.ray_address)):
            rows = run_sweep(cfg, args.out, resume=args.resume, max_concurrent=args.workers or 0)
    except (SweepConfigError, ScaleError) as e:
        print(f"milo sweep: {e}", file=sys.stderr)
        return 2
    print(results_table(rows))
    print(f"wrote {root / 'results.md'}, results.json, sweep.png")
    failed = [r for r in rows if r["error"]]
    if failed:
        print(f"milo sweep: {len(failed)} of {len(rows)} trials failed (first: {failed[0]['error']})", file=sys.stderr)
    return 1 if failed else 0
