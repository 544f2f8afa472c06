"""``milo perceive``: synthetic sensors of a scenario through the onboard perception, scored against the
simulator's BEV (per-layer IoU, pedestrian and handler errors, per-stage timings) as JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from milo.world.model import World


MAX_DURATION_S = 600.0
"""Longest simulated drive (the scenario time limits are 40-60 s; 10 s take ~30 s on 2 cores)."""


def _fmt(value: float | None, unit: str = "") -> str:
    """IoUs to 3 decimals, distances to 3 significant digits (handler errors are fractions of a mm)."""
    if value is None:
        return "-"
    return f"{value:.3g}{unit}" if unit else f"{value:.3f}"


def summary_line(name: str, summary: dict, out: Path) -> str:
    """The one-line, rounded summary printed after a run that wrote ``out``."""
    s = summary
    return (f"{name}: wall/obstacle IoU {_fmt(s['iou_walls_obstacles_mean'])}, walkable IoU "
            f"{_fmt(s['iou_walkable_mean'])}, pedestrian error {_fmt(s['pedestrian_error_m_mean'], ' m')} "
            f"(max {_fmt(s['pedestrian_error_m_max'], ' m')}), handler error max "
            f"{_fmt(s['handler_error_m_max'], ' m')} -> {out}")


def _check_times(args: argparse.Namespace) -> str | None:
    """Why the time flags cannot describe a run, or None."""
    if not 0.0 < args.duration_s <= MAX_DURATION_S:  # also refuses nan
        return f"--duration-s: expected a time in (0, {MAX_DURATION_S:g}] s, got {args.duration_s}"
    if not 0.0 <= args.warmup_s < args.duration_s:
        return f"--warmup-s: expected a time in [0, --duration-s = {args.duration_s:g}) s, got {args.warmup_s}"
    if args.picture_at_s is not None and not 0.0 <= args.picture_at_s <= args.duration_s:
        return f"--picture-at-s: expected a time in [0, --duration-s = {args.duration_s:g}] s, got {args.picture_at_s}"
    return None


def _run(args: argparse.Namespace) -> int:
    from milo.perception.errors import BackendUnavailableError, MissingWeightsError
    from milo.world.scenario import ScenarioError, load_scenario

    problem = _check_times(args)
    if problem:
        print(f"milo perceive: {problem}", file=sys.stderr)
        return 2
    try:
        world = load_scenario(args.scenario)
        return _perceive(args, world)
    except (ScenarioError, MissingWeightsError, BackendUnavailableError) as e:
        print(f"milo perceive: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"milo perceive: cannot write {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 2


def _perceive(args: argparse.Namespace, world: World) -> int:
    from milo.eval.perception import PerceptionEvalConfig, run_scenario
    from milo.perception.models import build_pipeline
    from milo.perception.pictures import write_stage_pictures

    pipe = build_pipeline(segmenter=args.segmenter, detector=args.detector, depth=args.depth,
                          allow_download=args.allow_download)
    cfg = PerceptionEvalConfig(duration_s=args.duration_s, warmup_s=args.warmup_s, seed=args.seed)
    picture_t = args.picture_at_s if args.picture_at_s is not None else args.duration_s
    written: list[str] = []

    def on_frame(t, pose, sensors, pipeline, fused, truth) -> None:
        if args.pictures is not None and abs(t - picture_t) < 0.126 and not written:
            frame = sensors.camera_frame(pose, t)
            written.extend(str(p) for p in write_stage_pictures(args.pictures, frame, pipeline, pose, fused, truth))

    result = run_scenario(world, pipe, cfg, on_frame=on_frame)
    result["pipeline"] = {"segmenter": pipe.segmenter.name,
                          "detector": pipe.detector.name if pipe.detector else "lidar",
                          "depth": pipe.depth.name if pipe.depth else None}
    result["pictures"] = written
    text = json.dumps(result, indent=1)
    if args.json is None or str(args.json) == "-":
        print(text)
    else:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
        print(summary_line(world.name, result["summary"], Path(args.json)), file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("perceive", help="run the perception stack on a scenario's synthetic sensors and score it")
    p.add_argument("--scenario", required=True, help="scenario YAML file (or a shipped scenario's name)")
    p.add_argument("--json", type=Path, default=None, help="write the JSON report here ('-' or absent: stdout)")
    p.add_argument("--duration-s", type=float, default=10.0, help="simulated seconds to drive along the first path")
    p.add_argument("--warmup-s", type=float, default=2.0, help="BEVs before this time are left out of the summary")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--segmenter", default="ground", choices=["ground", "colour", "segformer", "sam"],
                   help="walkable segmentation (ground: the weight-free default, region growing stopped at edges; "
                        "colour: its colour-only predecessor)")
    p.add_argument("--detector", default="hog", choices=["lidar", "hog", "yolo"],
                   help="camera detector beside the LiDAR clusters (lidar: none)")
    p.add_argument("--depth", default="none", choices=["none", "depth-anything"],
                   help="pedestrian distance for camera-only people (none: floor projection)")
    p.add_argument("--allow-download", action="store_true", help="let model weights come from the hub")
    p.add_argument("--pictures", type=Path, default=None, help="write one picture per stage into this folder")
    p.add_argument("--picture-at-s", type=float, default=None, help="time of the pictured frame (default: the end)")
    p.set_defaults(func=_run)
