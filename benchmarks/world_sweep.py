"""Every stage's accuracy over many generated rooms: median, 90th percentile, worst, failures.

    python benchmarks/world_sweep.py [--worlds 20] [--first-seed 1000] [--work DIR] [--out FILE] [--auto]

Builds N generated worlds (``render.world: generated``, one Floor-E scene per seed, each with the
tile size :func:`pipeline.render.world.generated_tile_size` draws for it) in one Snakemake run
with ``--keep-going``, so a world whose stage fails does not stop the others. Then, for every
stage's accuracy metric, prints the median, the 90th percentile (the value 90 % of the worlds do
at least as well as), the worst world, and how many worlds failed the stage or missed its goal,
with their seeds: ``render.world: generated`` and ``seed: S`` rebuild one to look at.

The goals are the ones the tests and the README state for the reference room (see ``GOALS``).
``--auto`` builds the worlds without clicks (:data:`AUTO`: every automatic correspondence
setting, the tile lattice and the board's world frame), scored against the same truth.
The render settings are the default config's (640 x 480, 2 x 2 samples); ``--small`` renders at
320 x 240 with one sample per pixel to try the script quickly.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._workflow import ROOT  # noqa: E402
from pipeline.render.world import generated_tile_size  # noqa: E402


@dataclass(frozen=True)
class Metric:
    """One accuracy figure: where it comes from, which way is better, and its goal."""

    stage: str
    name: str
    value: Callable[[dict], float | None]  # from the stage's metrics (None: not defined for this world)
    lower_is_better: bool = True
    goal: float | None = None  # the limit a world must meet (<= or >= by the direction)
    goal_source: str = ""


def _objects(m: dict) -> list[dict]:
    return [o for o in m["objects"].values() if o["solid"]]


def _worst(values, lower_is_better=True):
    values = [v for v in values if v is not None]
    if not values:
        return None
    return max(values) if lower_is_better else min(values)


GOALS = (
    Metric("homography", "h_transfer_rms_px", lambda m: m["h_transfer_rms_px"]),
    Metric(
        "homography", "h_transfer / cv2's", lambda m: m["h_transfer_rms_px"] / m["cv2_h_transfer_rms_px"],
        goal=1.25, goal_source="tests/test_workflow.py: within 1.25 x cv2.findHomography on the same clicks",
    ),
    Metric(
        "overhead", "tile_squareness_error", lambda m: m["tile_squareness_error"],
        goal=0.05, goal_source="tests/test_workflow.py (perspective tiles deviate by > 0.1)",
    ),
    Metric(
        "mosaic", "h_corner_error_px", lambda m: m["h_corner_error_px"],
        goal=20.0, goal_source="tests/test_workflow.py: 12 clicks of 0.5 px extrapolated to the corners",
    ),
    Metric(
        "objects", "solids found (recall)", lambda m: m["recall"], lower_is_better=False,
        goal=1.0, goal_source="#18: every solid found",
    ),
    Metric(
        "objects", "solids without exactly one entry", lambda m: sum(o["n_entries"] != 1 for o in _objects(m)),
        goal=0, goal_source="#18: exactly one entry per solid",
    ),
    Metric(
        "objects", "flat sheets reported", lambda m: int(m["flat_object_reported"]),
        goal=0, goal_source="seed 000 §3: the flat sheet is not an obstacle",
    ),
    Metric("objects", "false blobs", lambda m: m["false_blobs"], goal=0, goal_source="no blob on bare floor"),
    Metric(
        "objects", "worst contact error (m)",
        lambda m: _worst([o.get("contact_world_error_m") for o in _objects(m)]),
        goal=0.02, goal_source="#18: contact error under 2 cm",
    ),
    Metric(
        "objects", "worst mask IoU", lambda m: _worst([o.get("mask_iou") for o in _objects(m)], False),
        lower_is_better=False, goal=0.6, goal_source="#18: mask IoU at least 0.6",
    ),
    Metric(
        "calibration", "fx_rel_error", lambda m: m["fx_rel_error"],
        goal=0.02, goal_source="tests/test_workflow.py",
    ),
    Metric("calibration", "rms_reprojection_px", lambda m: m["rms_reprojection_px"]),
    Metric("calibration", "check_ext rotation_error_deg", lambda m: m["rotation_error_deg"]),
    Metric("calibration", "check_ext translation_error_mm", lambda m: m["translation_error_mm"]),
    Metric("hummingbird", "floor frames translation error (m)", lambda m: m.get("frames_translation_error_m")),
    Metric("hummingbird", "floor frames rotation error (deg)", lambda m: m.get("frames_rotation_error_deg")),
    Metric(
        "hummingbird", "floor frames scale, |1 - s|", lambda m: None if m.get("frames_scale") is None else abs(1.0 - m["frames_scale"]),
        goal=0.1, goal_source="calibration.frames_scale_tol: refused beyond it",
    ),
    Metric(
        "hummingbird", "floor frames disagreement / spread", lambda m: m.get("floor_frames_disagreement_rel"),
        goal=0.25, goal_source="calibration.frames_disagreement_tol: refused beyond it",
    ),
    Metric(
        "hummingbird", "hummingbird object wrong",
        lambda m: None if m.get("hummingbird_true_object") is None else int(not m["hummingbird_correct"]),
        goal=0, goal_source="seed 000 §4.3 (worlds where the point hides an object)",
    ),
    Metric(
        "heights", "worst height error (cm)", lambda m: m.get("height_error_max_cm"),
        goal=2.0, goal_source="#18: within 2 cm on the default world",
    ),
    Metric(
        "heights", "solid entries without a height",
        lambda m: sum(e.get("true_object") is not None and e["true_height_m"] >= 0.02 and e.get("height_m") is None
                      for e in m["height_truth"].values()),
        goal=0, goal_source="#18: a height for every solid the views resolve (a sheet's none is right)",
    ),
    Metric(
        "theory", "true-camera H not exact", lambda m: sum(not v["exact"] for v in m["views"].values()),
        goal=0, goal_source="#18: to machine precision",
    ),
    Metric(
        "theory", "fitted H disagrees", lambda m: sum(v["agrees"] is False for v in m["fitted"].values()),
        goal=0, goal_source="#18: within 3 x its predicted error",
    ),
)  # fmt: skip


#: the settings of a build without clicks (README "Your own scene")
AUTO = {
    "correspondences": {"floor2_floor3": "auto", "floor6_floor7": "auto", "floor2_tiles": "auto"},
    "objects": {"world": "board"},
    "mosaic": {"correspondences": "auto"},
}


def sweep_config(seeds, small: bool, auto: bool = False) -> dict:
    """The config of the sweep: one generated Floor-E scene per seed (no worksheet), with
    :data:`AUTO` for a sweep without clicks."""
    render = {"world": "generated"}
    if small:
        render.update(image_width=320, image_height=240, supersample=1)
    scenes = {
        f"w{s}": {"source": "synthetic", "kind": "floore", "seed": int(s), "tile_size_m": generated_tile_size(s)}
        for s in seeds
    }
    return {"scenes": scenes, "render": render, **(AUTO if auto else {})}


def failure_reason(work: Path, scene: str, stage: str) -> str:
    """The stage's own one-line error from its log, or why there is no log."""
    log = work / "logs" / scene / f"{stage}.log"
    if not log.is_file():
        return "not run (an input failed)"
    lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.startswith("ERROR") or "Error" in ln]
    return lines[-1][:200] if lines else "failed (see its log)"


def collect(work: Path, seeds) -> dict:
    """Per metric, per seed: the value, or a failure reason."""
    table: dict = {}
    for s in seeds:
        scene = f"w{s}"
        for metric in GOALS:
            path = work / "results" / scene / "metrics" / f"{metric.stage}.json"
            key = (metric.stage, metric.name)
            if not path.is_file():
                table.setdefault(key, {})[s] = ("failed", failure_reason(work, scene, metric.stage))
                continue
            table.setdefault(key, {})[s] = ("value", metric.value(json.loads(path.read_text())))
    return table


def at_least_as_good(values: np.ndarray, share: float, lower_is_better: bool) -> float:
    """The value that ``share`` of the worlds do at least as well as: the ceil(share n)-th best
    (so a goal "holds at the 90th percentile" when 90 % of the worlds meet it)."""
    ranked = np.sort(values) if lower_is_better else np.sort(values)[::-1]
    return float(ranked[int(np.ceil(share * len(ranked))) - 1])


def meets(metric: Metric, v: float) -> bool:
    return v <= metric.goal if metric.lower_is_better else v >= metric.goal


def report(table: dict, seeds, elapsed_s: float | None, small: bool, auto: bool = False, cores: int = 2) -> str:
    size = "320 x 240, 1 sample per pixel" if small else "640 x 480, 2 x 2 samples (the default render)"
    lines = [
        f"{len(seeds)} generated worlds (seeds {seeds[0]}-{seeds[-1]}), {size}" + (", no clicks (--auto)" if auto else "")
        + (f"; built in {elapsed_s:.0f} s on {cores} core{'s' if cores != 1 else ''}." if elapsed_s is not None else "."),
        "",
        "| stage | metric | median | 90th pct | worst (seed) | goal | failed | missed goal (seeds) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    holds = []
    for metric in GOALS:
        rows = table[(metric.stage, metric.name)]
        vals = {s: v for s, (kind, v) in rows.items() if kind == "value" and v is not None}
        failed = sorted(s for s, (kind, _) in rows.items() if kind == "failed")
        if vals:
            arr = np.array(list(vals.values()), float)
            worst_seed = (max if metric.lower_is_better else min)(vals, key=vals.get)
            p90 = at_least_as_good(arr, 0.9, metric.lower_is_better)
            stats = f"{np.median(arr):.4g} | {p90:.4g} | {vals[worst_seed]:.4g} ({worst_seed})"
        else:
            stats, p90 = "- | - | -", None
        if metric.goal is None:
            goal, missed = "-", "-"
        else:
            goal = f"{'<=' if metric.lower_is_better else '>='} {metric.goal:g}"
            bad = sorted(s for s, v in vals.items() if not meets(metric, v))
            missed = f"{len(bad)}" + (f" ({', '.join(map(str, bad))})" if bad else "")
            if p90 is not None:
                holds.append((metric, meets(metric, p90)))
        n_defined = f"{len(vals)}/{len(seeds)}"
        failed_s = f"{len(failed)}" + (f" ({', '.join(map(str, failed))})" if failed else "")
        lines.append(f"| {metric.stage} | {metric.name} [{n_defined}] | {stats} | {goal} | {failed_s} | {missed} |")
    lines += ["", "At the 90th percentile:"]
    for metric, ok in holds:
        lines.append(f"- {metric.stage} {metric.name}: {'holds' if ok else 'MISSED'} ({metric.goal_source})")
    reasons = {}
    for metric in GOALS:
        for s, (kind, why) in table[(metric.stage, metric.name)].items():
            if kind == "failed":
                reasons.setdefault((metric.stage, s), why)
    if reasons:
        lines += ["", "Failed stages:"]
        lines += [f"- seed {s}, {stage}: {why}" for (stage, s), why in sorted(reasons.items(), key=lambda x: (x[0][1], x[0][0]))]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--work", type=Path, help="build here (kept); default: a temporary folder")
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    ap.add_argument("--small", action="store_true", help="320 x 240, one sample per pixel (a quick try)")
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--report-only", action="store_true", help="tabulate an earlier sweep in --work without building")
    ap.add_argument("--auto", action="store_true", help="no clicks: every automatic correspondence setting (AUTO)")
    args = ap.parse_args(argv)
    if args.worlds < 1:
        ap.error("--worlds: expected at least 1")
    seeds = list(range(args.first_seed, args.first_seed + args.worlds))
    if args.report_only:
        if args.work is None or not (args.work / "results").is_dir():
            ap.error("--report-only needs --work: the folder of an earlier sweep")
        text = report(collect(args.work, seeds), seeds, None, args.small, args.auto)
        print(text)
        if args.out:
            args.out.write_text(text + "\n")
        return 0
    work = args.work or Path(tempfile.mkdtemp(prefix="world_sweep_"))
    work.mkdir(parents=True, exist_ok=True)
    cfg = work / "sweep.yaml"
    cfg.write_text(yaml.safe_dump(sweep_config(seeds, args.small, args.auto), sort_keys=False))
    print(f"building {len(seeds)} generated worlds in {work} ...", flush=True)
    import os
    import subprocess

    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), "-d", str(work), "--cores", str(args.cores),
        "--keep-going", "--quiet", "rules", "--configfile", str(cfg),
    ]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, CI="1"))
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0 and not (work / "results").is_dir():
        sys.exit(f"snakemake could not start in {work}:\n{proc.stderr[-3000:]}")
    text = report(collect(work, seeds), seeds, elapsed, args.small, args.auto, args.cores)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
