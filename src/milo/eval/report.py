"""The comparison report: one Markdown file with PNG plots and trajectory pictures per scenario.

It reads evaluation results (``runner.run_eval`` dicts, e.g. loaded from ``--json`` files) and
puts the runs side by side like the paper's figures: robot (solid) and handler (dashed)
trajectories over the map, collisions marked with an X. It then states, scenario by scenario,
whether the paper's finding holds here (the policy protects the handler; the costmap has a
handler collision in every bridge and bin run) and lists the policy's weak spots.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from milo.eval.metrics import AGENTS, COLLISION_KINDS, FAILING_KINDS
from milo.geometry import body_to_world
from milo.world.model import World
from milo.world.raster import rasterize
from milo.world.scenario import SCENARIO_DIR, load_scenario

PAPER_SCENARIOS: dict[str, tuple[str, tuple[str, ...]]] = {
    "s_bridge": ("costmap: a handler collision with the course boundary in every run; policy: none", ("off",)),
    "bin_planter": ("costmap: a handler collision with the bin in every run; policy: none", ("obst",)),
}
"""Scenarios of the paper's measured experiments: what it found, and the handler collision kinds
that finding is about (the bridge's boundary is leaving the walkable area)."""

ANIMATED: tuple[str, ...] = ("s_bridge", "bin_planter", "corridor_overtaking")
"""Scenarios that also get a GIF of their first episode per run (the paper's three experiments)."""

RUN_COLOURS: dict[str, str] = {"costmap": "#00bcd4", "policy": "#e91e63"}
"""Costmap cyan, policy pink, as in the paper's figures (shaded by speed)."""


def run_label(result: dict) -> str:
    """``controller @ speed`` of one result."""
    speed = result.get("speed_mps")
    return f"{result['controller']} @ {'scenario speed' if speed is None else f'{speed:g} m/s'}"


def _handler_hit(e: dict, kinds: tuple[str, ...] = COLLISION_KINDS) -> bool:
    return e.get("status") == "ok" and any(e["collisions"]["handler"][k] for k in kinds)


def _fmt(v: float | None, digits: int = 2) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _pair(d: dict) -> str:
    """``robot / handler`` of a per-agent dict, one decimal."""
    return f"{_fmt(d['robot'], 1)} / {_fmt(d['handler'], 1)}"


def _colour(result: dict, results: list[dict]) -> tuple[float, ...]:
    from matplotlib.colors import to_rgb

    same = [r for r in results if r["controller"] == result["controller"]]
    k = same.index(result)
    base = np.array(to_rgb(RUN_COLOURS.get(result["controller"], "#607d8b")))
    shade = 0.55 + 0.45 * (k + 1) / len(same)
    return tuple(np.clip(base * shade, 0, 1))


def draw_world(ax: object, world: World, t_max_s: float) -> None:
    """The map (walkable grey, walls red, obstacles blue, pedestrian paths yellow) on ``ax``."""
    import matplotlib.patches as mpatches

    raster = rasterize(world)
    rgb = np.full((*raster.labels.shape, 3), 1.0)
    rgb[raster.labels == 1] = 0.82
    rgb[raster.labels == 2] = (0.85, 0.1, 0.1)
    h, w = raster.labels.shape
    x0, y0 = raster.origin_xy_m
    ax.imshow(rgb, origin="lower", extent=(x0, x0 + w * raster.res_m, y0, y0 + h * raster.res_m))
    for o in world.obstacles:
        if o.shape == "cylinder":
            ax.add_patch(mpatches.Circle(o.center, o.radius_m, color="#1a3cff"))
        else:
            lx, ly = o.size_m
            corner = body_to_world(np.array([*o.center, o.yaw_rad]), np.array([-lx / 2, -ly / 2]))
            ax.add_patch(mpatches.Rectangle(corner, lx, ly, angle=np.degrees(o.yaw_rad), color="#1a3cff"))
    for tr in world.pedestrians:
        keep = tr.times_s <= t_max_s
        ax.plot(tr.xy[keep, 0], tr.xy[keep, 1], color="#e6c200", lw=1.0, alpha=0.7)
    ax.plot(*world.start[:2], marker="o", color="k", ms=4)
    if world.goal is not None:
        ax.add_patch(mpatches.Circle(world.goal.center, world.goal.radius_m, fill=False, ls=":", color="green"))
    ax.set_aspect("equal")
    ax.set_xlim(x0 + 2.5, x0 + w * raster.res_m - 2.5)
    ax.set_ylim(y0 + 2.5, y0 + h * raster.res_m - 2.5)


def trajectory_figure(world: World, runs: list[tuple[str, tuple[float, ...], list[dict]]], path: Path) -> Path:
    """One panel per run: every episode's robot (solid) and handler (dashed) path, collisions as X."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(4.2 * len(runs), 4.2), squeeze=False)
    for ax, (label, colour, episodes) in zip(axes[0], runs, strict=True):
        ok = [e for e in episodes if e.get("trajectory")]
        t_max = max((len(e["trajectory"]["robot"]) * e["trajectory"]["dt_s"] for e in ok), default=0.0)
        draw_world(ax, world, t_max)
        for e in ok:
            robot = np.array(e["trajectory"]["robot"])
            handler = np.array(e["trajectory"]["handler"])
            ax.plot(robot[:, 0], robot[:, 1], color=colour, lw=1.4)
            ax.plot(handler[:, 0], handler[:, 1], color=colour, lw=1.0, ls="--")
            for step, term in e["trajectory"]["collisions"]:
                xy = robot[step, :2] if term.endswith("_robot") else handler[step]
                if term.split("_")[1] in FAILING_KINDS:
                    ax.plot(*xy, marker="x", color="k", ms=7, mew=1.8)
                else:
                    ax.plot(*xy, marker=".", color="#ff6d00", ms=3)
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle(world.name, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _bar_plot(names: list[str], results: list[dict], value: Callable[[dict], float | None], ylabel: str,
              path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(names)), 3.4))
    width = 0.8 / max(len(results), 1)
    for k, r in enumerate(results):
        ys = [value(r["scenarios"][n]) if n in r["scenarios"] else np.nan for n in names]
        ys = [np.nan if y is None else y for y in ys]
        ax.bar(np.arange(len(names)) + (k - (len(results) - 1) / 2) * width, ys, width, label=run_label(r),
               color=_colour(r, results))
    ax.set_xticks(np.arange(len(names)), names, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _finding(name: str, results: list[dict]) -> str:
    """Whether the paper's handler finding holds for one scenario, with the counts."""
    counts = []
    rate: dict[str, list[float]] = {"costmap": [], "policy": []}
    paper = name in PAPER_SCENARIOS
    judged = PAPER_SCENARIOS[name][1] if paper else COLLISION_KINDS
    for r in results:
        sc = r["scenarios"].get(name)
        if sc is None:
            continue
        eps = sc["episodes"]
        hits = sum(_handler_hit(e, judged) for e in eps)
        kinds = ", ".join(f"{k} {n}" for k in COLLISION_KINDS if (n := sum(_handler_hit(e, (k,)) for e in eps)))
        counts.append(f"{run_label(r)}: {hits}/{len(eps)}" + (f" ({kinds})" if kinds else ""))
        rate.setdefault(r["controller"], []).append(hits / max(len(eps), 1))
    cm, po = rate["costmap"], rate["policy"]
    if not cm and not po:
        verdict = "not run"
    elif not po:
        verdict = ("costmap half " + ("holds" if min(cm) == 1.0 else "does not hold") if paper else
                   "costmap only") + "; policy not run yet"
    elif not cm:
        verdict = ("policy half " + ("holds" if max(po) == 0.0 else "does not hold") if paper else
                   "policy only") + "; costmap not run"
    elif paper:
        verdict = ("holds" if min(cm) == 1.0 and max(po) == 0.0 else
                   "partly holds (the policy's handler is hit less often)" if max(po) < min(cm) else "does not hold")
    else:
        verdict = ("no handler collisions either way" if max(po) == 0 and max(cm) == 0 else
                   "policy protects the handler better" if max(po) < min(cm) else
                   "the policy does not protect the handler better")
    what = "/".join(judged) if paper else "any kind, incl. leaving the walkable area"
    return f"{verdict} — episodes with a handler collision ({what}; all kinds in brackets): " + "; ".join(counts)


def _weak_spots(results: list[dict], names: list[str]) -> list[str]:
    lines = []
    for r in results:
        if r["controller"] != "policy":
            continue
        for n in names:
            s = r["scenarios"].get(n, {}).get("summary")
            if not s:
                continue
            robot = {k: v for k, v in s["collisions"]["robot"].items() if v}
            under = s["time_under_m_s"]["0.25"]["robot"]
            bits = []
            if robot:
                bits.append("robot collisions " + ", ".join(f"{k} {v}" for k, v in robot.items()))
            if under:
                bits.append(f"robot under 0.25 m for {under:.1f} s per episode")
            if s["success_rate"] is not None and s["success_rate"] < 1.0:
                bits.append(f"success {s['success_rate']:.0%}")
            if s["errors"]:
                bits.append(f"{s['errors']} failed episodes")
            if bits:
                lines.append(f"- {run_label(r)}, {n}: " + "; ".join(bits))
        over, head_on = (r["scenarios"].get(n, {}).get("summary", {}).get("lateral_near_pedestrian_rms_mps")
                         for n in ("corridor_overtaking", "corridor_oncoming"))
        if over is not None and head_on is not None:
            flag = " — side-steps when overtaken, as in the paper" if over > 1.5 * head_on else ""
            lines.append(f"- {run_label(r)}: lateral speed with a pedestrian within 1 m {over:.2f} m/s when "
                         f"overtaken vs {head_on:.2f} m/s when met head-on{flag}")
    return lines


TABLE_HEADER = (
    "| run | success | time (s) | robot coll. off/wall/obst/ped | handler coll. off/wall/obst/ped | "
    "min clear. robot / handler (m) | under 0.25 m robot / handler (s) | under 0.5 m robot / handler (s) | "
    "off walkable robot / handler (m) | speed (m/s) | jerk (m/s³) | lateral near ped. (m/s) | filter steps | errors |"
)

METRICS_NOTE = """\
Success: goal reached within the time limit with no wall, obstacle or pedestrian contact of robot
or handler (leaving the walkable area is counted and measured, not failed). Collisions are events:
a contact lasting several steps is one; handler "off" = the handler's circle partly off the
walkable area. Clearances are measured on the world's geometry (wall distance transform, analytic
boxes, cylinders and pedestrian circles) from the robot's footprint and the handler's circle;
"min clear." is the minimum over all episodes (walls included), the time under the paper's comfort
lines (0.25 m, 0.5 m around obstacles and pedestrians) is a mean per episode. Off walkable:
distance walked with the centre off the true walkable ground. Jerk: RMS of the executed
translational command's jerk. Lateral near ped.: RMS lateral speed while a pedestrian is within
1 m of the robot (the paper's side-stepping). Filter steps: steps per episode in which the safety
filter changed the command. Scripted and recorded pedestrians do not yield, so pedestrian contacts
include people walking into a robot that has stopped.

Both controllers run behind the same safety filter (its yaw look-ahead over the sim's 0.25 s step)
on synthetic LiDAR points (walls, obstacle outlines, pedestrians within 3 m) and the same actuator
(forward 0-1.8 m/s, so the filter can stop the robot). The costmap reads the true walkable ground
inside its camera's field of view; the policy reads the simulator's BEV (with its segmentation
gaps), as in training. Each scenario's episodes vary the start pose (±0.15 m, ±0.1 rad), the handle
angles and the pedestrians' timing (±1 s) by seed; every run uses the same seeds. The simulated
handle holds its angles for a whole episode: the handler cannot fall in behind the robot."""


def _row(label: str, s: dict) -> str:
    coll = ["/".join(str(s["collisions"][a][k]) for k in COLLISION_KINDS) for a in AGENTS]
    t = s["completion_time_s"]
    clear = s["min_clearance_m"]
    return (f"| {label} | {_fmt(s['success_rate'])} | {_fmt(t['mean'], 1)} ± {_fmt(t['std'], 1)} | {coll[0]} | "
            f"{coll[1]} | {_fmt(clear['robot']['any'])} / {_fmt(clear['handler']['any'])} | "
            f"{_pair(s['time_under_m_s']['0.25'])} | {_pair(s['time_under_m_s']['0.5'])} | "
            f"{_pair(s['off_walkable_m'])} | {_fmt(s['mean_speed_mps'])} | {_fmt(s['jerk_rms_mps3'])} | "
            f"{_fmt(s.get('lateral_near_pedestrian_rms_mps'))} | {_fmt(s['interventions_per_episode'], 1)} | "
            f"{s['errors']} |")


def _scenario_file(source: str | None) -> Path | None:
    """A result's scenario file: a path, or a file name of the shipped library."""
    if source is None:
        return None
    for p in (Path(source), SCENARIO_DIR / source):
        if p.is_file():
            return p
    return None


def _description(source: Path | None) -> str:
    """The scenario file's ``description`` (empty when it has none)."""
    import yaml

    if source is None:
        return ""
    data = yaml.safe_load(source.read_text())
    return str(data.get("description", "")) if isinstance(data, dict) else ""


def write_report(results: list[dict], out_dir: str | Path, title: str = "Milo evaluation") -> Path:
    """Write ``REPORT.md`` with its PNGs into ``out_dir``; returns the Markdown path."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(n for r in results for n in r["scenarios"]))
    sources = {n: _scenario_file(next((r["scenario_files"][n] for r in results if n in r.get("scenario_files", {})),
                                      None)) for n in names}
    md = [f"# {title}", ""]
    md += ["Runs: " + ", ".join(f"`{run_label(r)}` ({r['episodes_per_scenario']} episodes per scenario, "
                                 f"seed {r['seed']}, commit {r.get('commit')})" for r in results), ""]
    md += ["## Does the paper's finding hold?", ""]
    md += [f"- **{n}**: " + _finding(n, results) + (f" (paper: {PAPER_SCENARIOS[n][0]})" if n in PAPER_SCENARIOS
                                                     else "") for n in names]
    md += ["", "## The policy's weak spots", ""]
    weak = _weak_spots(results, names)
    md += weak or ["- no policy run in these results" if not any(r["controller"] == "policy" for r in results)
                   else "- none measured"]
    md += ["", "## Overall", "", TABLE_HEADER, "|---" * 14 + "|"]
    md += [_row(run_label(r), r["overall"]) for r in results]
    md += ["", METRICS_NOTE, "", "## Plots", ""]
    plots = [
        ("success.png", "success rate", lambda sc: sc["summary"]["success_rate"]),
        ("handler_collisions.png", "episodes with a handler collision (any kind)",
         lambda sc: float(np.mean([_handler_hit(e) for e in sc["episodes"]]))),
        ("handler_contacts.png", "episodes with a handler wall/obstacle/pedestrian contact",
         lambda sc: float(np.mean([_handler_hit(e, FAILING_KINDS) for e in sc["episodes"]]))),
        ("min_clearance_robot.png", "robot min clearance, mean over episodes (m)",
         lambda sc: sc["summary"]["mean_min_clearance_m"]["robot"]),
        ("min_clearance_handler.png", "handler min clearance, mean over episodes (m)",
         lambda sc: sc["summary"]["mean_min_clearance_m"]["handler"]),
        ("time_under_025.png", "handler time under 0.25 m (s / episode)",
         lambda sc: sc["summary"]["time_under_m_s"]["0.25"]["handler"]),
    ]
    for file, label, fn in plots:
        _bar_plot(names, results, fn, label, out / file)
        md.append(f"![{label}]({file})")
    md += ["", "## Per scenario", ""]
    for n in names:
        md += [f"### {n}", ""]
        if _description(sources[n]):
            md += [_description(sources[n]), ""]
        md += [TABLE_HEADER, "|---" * 14 + "|"]
        runs = []
        for r in results:
            sc = r["scenarios"].get(n)
            if sc is not None:
                md.append(_row(run_label(r), sc["summary"]))
                runs.append((run_label(r), _colour(r, results), sc["episodes"]))
        errors = sorted({e["error"] for r in results for e in r["scenarios"].get(n, {}).get("episodes", [])
                         if e.get("error")})
        md += [f"- error: `{err}`" for err in errors]
        if sources[n] is not None and runs:
            picture = trajectory_figure(load_scenario(sources[n]), runs, out / f"traj_{n}.png")
            md += ["", f"![{n} trajectories]({picture.name})", "",
                   "Robot solid, handler dashed, one line per episode; X: wall, obstacle or pedestrian contact; "
                   "orange dots: partly off the walkable area; yellow: pedestrian paths; dotted circle: goal."]
            firsts = [(label, colour, next((e for e in eps if e.get("trajectory")), {})) for label, colour, eps in runs]
            if n in ANIMATED and any(e for _, _, e in firsts):
                from milo.eval.animate import episode_gif

                gif = episode_gif(load_scenario(sources[n]), firsts, out / f"anim_{n}.gif")
                md += ["", f"![{n}, first episode of each run]({gif.name})"]
        md.append("")
    path = out / "REPORT.md"
    path.write_text("\n".join(md) + "\n")
    return path
