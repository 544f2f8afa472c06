"""``milo perceive``: synthetic sensors of a scenario through the onboard perception, scored against the
simulator's BEV (per-layer IoU, pedestrian and handler errors, per-stage timings) as JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _run(args: argparse.Namespace) -> int:
    from milo.perception.evaluate import EvalConfig, run_scenario
    from milo.perception.models import build_pipeline
    from milo.perception.pictures import write_stage_pictures
    from milo.world.scenario import load_scenario

    world = load_scenario(args.scenario)
    pipe = build_pipeline(segmenter=args.segmenter, detector=args.detector, depth=args.depth,
                          allow_download=args.allow_download)
    cfg = EvalConfig(duration_s=args.duration_s, warmup_s=args.warmup_s, seed=args.seed)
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
        s = result["summary"]
        print(f"{world.name}: wall/obstacle IoU {s['iou_walls_obstacles_mean']}, walkable IoU "
              f"{s['iou_walkable_mean']}, pedestrian error {s['pedestrian_error_m_mean']} m "
              f"(max {s['pedestrian_error_m_max']}), handler error max {s['handler_error_m_max']} m -> {args.json}",
              file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("perceive", help="run the perception stack on a scenario's synthetic sensors and score it")
    p.add_argument("--scenario", required=True, help="scenario YAML file (or a shipped scenario's name)")
    p.add_argument("--json", type=Path, default=None, help="write the JSON report here ('-' or absent: stdout)")
    p.add_argument("--duration-s", type=float, default=10.0, help="simulated seconds to drive along the first path")
    p.add_argument("--warmup-s", type=float, default=2.0, help="BEVs before this time are left out of the summary")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--segmenter", default="colour", choices=["colour", "segformer", "sam"],
                   help="walkable segmentation (colour: weight-free default)")
    p.add_argument("--detector", default="hog", choices=["lidar", "hog", "yolo"],
                   help="camera detector beside the LiDAR clusters (lidar: none)")
    p.add_argument("--depth", default="none", choices=["none", "depth-anything"],
                   help="pedestrian distance for camera-only people (none: floor projection)")
    p.add_argument("--allow-download", action="store_true", help="let model weights come from the hub")
    p.add_argument("--pictures", type=Path, default=None, help="write one picture per stage into this folder")
    p.add_argument("--picture-at-s", type=float, default=None, help="time of the pictured frame (default: the end)")
    p.set_defaults(func=_run)
