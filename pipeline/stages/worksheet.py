"""Stage: map the worksheet photograph to sheet coordinates and solve the arm's inverse
kinematics for each target (seed 001, results part a).

Deliverables: ``sheet_homography.txt`` (``H_sheet_from_px``, 0-based pixels -> cm),
``shapes.csv`` (every detected shape), ``joint_angles.csv`` (each target's angles or the reason
it was refused), ``arm_<target>.png`` (the arm reaching each target over the photograph, the
seed's figures 7, 9 and 11) and ``paper_comparison.md`` (the seed's printed values beside ours).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import draw, io, layout, record, seed001
from pipeline.config import ArmConfig, WorksheetConfig, parse_slice
from pipeline.errors import InputFileError
from pipeline.geometry import compute_homography, normalize_homography, rms
from pipeline.kinematics import inverse_kinematics, reach_annulus
from pipeline.stages._cli import log, optional_path, parser, run
from pipeline.worksheet import (
    CHANNEL,
    color_mask,
    find_shapes,
    fit_sheet_homography,
    order_reference_circles,
    select_target,
    sheet_positions,
)

STAGE = "worksheet"


def detect(img, cfg: WorksheetConfig):
    shapes = []
    for color in CHANNEL:
        mask = color_mask(img, color, getattr(cfg.thresholds, color))
        found = find_shapes(mask, color, min_area_px=cfg.min_area_px, circularity_min=cfg.circularity_min)
        log.info("%s: %d shapes (%d circles)", color, len(found), sum(s.kind == "circle" for s in found))
        shapes += found
    return shapes


def reference_fit(shapes, cfg: WorksheetConfig, source: str):
    refs = np.asarray(cfg.reference_circles_cm, float)
    blue = np.array([s.uv for s in shapes if s.color == "blue" and s.kind == "circle"]).reshape(-1, 2)
    if len(blue) != len(refs):
        raise InputFileError(
            f"{source}: found {len(blue)} blue circles; expected exactly {len(refs)} reference circles "
            f"(tune worksheet.thresholds.blue = {cfg.thresholds.blue:g}, worksheet.min_area_px, worksheet.circularity_min)"
        )
    ordered = order_reference_circles(blue, refs, x_dir_px=cfg.x_dir_px, y_dir_px=cfg.y_dir_px)
    return ordered, refs, fit_sheet_homography(ordered, refs, max_residual_cm=cfg.max_reference_residual_cm)


def solve_targets(shapes, sheet_cm, cfg: WorksheetConfig, arm: ArmConfig):
    rows = []
    for t in cfg.targets:
        match = select_target(
            shapes, sheet_cm, color=t.color, kind=t.kind, ruler_cm=t.ruler_cm, max_offset_cm=cfg.max_target_offset_cm
        )
        row = {"target": t.name, "color": t.color, "kind": t.kind, "ruler_cm": list(t.ruler_cm)}
        if not match:
            row.update(status="refused", reason=match.reason)
            rows.append(row)
            continue
        x, y = match.sheet_cm
        sol = inverse_kinematics(x, y, arm.L1_cm, arm.L2_cm, elbow=arm.elbow, rim_tol=arm.rim_tol_cm)
        row.update(uv=list(match.shape.uv), sheet_cm=[float(x), float(y)])
        if not sol:
            row.update(status="refused", reason=sol.reason)
        else:
            row.update(
                status="ok",
                reason="ok",
                q_deg=np.degrees(sol.q).tolist(),
                q_other_deg=np.degrees(sol.q_other).tolist(),
                fk_error_cm=sol.fk_error,
                q=sol.q.tolist(),
            )
        rows.append(row)
        log.info("target %s: %s", t.name, row["reason"] if row["status"] != "ok" else f"({x:.3f}, {y:.3f}) cm")
    return rows


def shapes_csv(shapes, sheet_cm) -> str:
    lines = ["color,kind,u_px,v_px,x_cm,y_cm,area_px,circularity"]
    for s, (x, y) in zip(shapes, sheet_cm):
        lines.append(f"{s.color},{s.kind},{s.uv[0]:.3f},{s.uv[1]:.3f},{x:.4f},{y:.4f},{s.area_px},{s.circularity:.3f}")
    return "\n".join(lines) + "\n"


def angles_csv(rows) -> str:
    lines = ["target,status,x_cm,y_cm,theta1_deg,theta2_deg,other_theta1_deg,other_theta2_deg,fk_error_cm,reason"]
    for r in rows:
        if r["status"] == "ok":
            (x, y), (a, b), (c, d) = r["sheet_cm"], r["q_deg"], r["q_other_deg"]
            lines.append(f"{r['target']},ok,{x:.4f},{y:.4f},{a:.4f},{b:.4f},{c:.4f},{d:.4f},{r['fk_error_cm']:.2e},ok")
        else:
            xy = r.get("sheet_cm", ["", ""])
            xs = ",".join(f"{v:.4f}" if v != "" else "" for v in xy)
            lines.append(f'{r["target"]},refused,{xs},,,,,,"{r["reason"]}"')
    return "\n".join(lines) + "\n"


def paper_comparison(H_sheet_from_px: np.ndarray, rows, arm: ArmConfig) -> str:
    """Markdown: the seed's printed homography, coordinates and angles beside ours."""
    # the seed's pixels are 1-based: x_sheet = H0 (p1 - 1) = H0 T p1 with T a shift by -1
    T = np.array([[1.0, 0, -1.0], [0, 1.0, -1.0], [0, 0, 1.0]])
    H1 = normalize_homography(H_sheet_from_px @ T)
    printed = np.asarray(seed001.H_PRINTED)
    H1 = H1 * printed[2, 2]
    refit = compute_homography(np.asarray(seed001.REFERENCE_PX_MATLAB), np.asarray(seed001.REFERENCE_CM))
    refit = refit * printed[2, 2]
    out = ["# Seed 001's printed values beside this pipeline's", ""]
    out += ["## Homography (pixel -> sheet cm, 1-based pixels, scaled to the printed H[2,2] = 1.0053)", ""]
    out += ["| entry | seed (printed) | refit of the seed's nine pairs | this photograph |", "|---|---:|---:|---:|"]
    for i in range(3):
        for j in range(3):
            out.append(f"| H[{i + 1},{j + 1}] | {printed[i, j]:.4f} | {refit[i, j]:.4f} | {H1[i, j]:.4f} |")
    out += ["", "## Targets (cm)", ""]
    out += ["| target | seed computed | seed ruler | ours | ours - ruler |", "|---|---|---|---|---:|"]
    by_name = {r["target"]: r for r in rows}
    for name, ref in seed001.TARGETS.items():
        r = by_name.get(name)
        ours = "refused" if r is None or "sheet_cm" not in r else f"({r['sheet_cm'][0]:.4f}, {r['sheet_cm'][1]:.4f})"
        diff = (
            ""
            if r is None or "sheet_cm" not in r
            else f"{np.linalg.norm(np.subtract(r['sheet_cm'], ref['ruler_cm'])):.4f}"
        )
        out.append(f"| {name} | {ref['computed_cm']} | {ref['ruler_cm']} | {ours} | {diff} |")
    out += ["", f"## Joint angles (degrees, L1 = {arm.L1_cm:g} cm, L2 = {arm.L2_cm:g} cm, elbow {arm.elbow})", ""]
    out += [
        "| target | seed printed | ours, from the seed's computed coordinates | ours, from this photograph |",
        "|---|---|---|---|",
    ]
    for name, ref in seed001.TARGETS.items():
        sol = inverse_kinematics(*ref["computed_cm"], seed001.L1_CM, seed001.L2_CM, elbow="plus")
        repro = "refused" if not sol else f"({np.degrees(sol.q[0]):.4f}, {np.degrees(sol.q[1]):.4f})"
        r = by_name.get(name)
        ours = "refused" if r is None or r["status"] != "ok" else f"({r['q_deg'][0]:.4f}, {r['q_deg'][1]:.4f})"
        out.append(f"| {name} | {ref['angles_deg']} | {repro} | {ours} |")
    return "\n".join(out) + "\n"


def main(args) -> None:
    cfg: WorksheetConfig = parse_slice(WorksheetConfig, args.params, STAGE)
    arm: ArmConfig = parse_slice(ArmConfig, args.arm, "arm")
    sheet_file = Path(args.scene_dir) / layout.SHEET
    img = io.read_image(sheet_file)
    shapes = detect(img, cfg)
    ordered, refs, fit = reference_fit(shapes, cfg, str(sheet_file))
    H = fit.H
    H_px = np.linalg.inv(H)
    sheet_cm = sheet_positions(H, np.array([s.uv for s in shapes]).reshape(-1, 2))
    rows = solve_targets(shapes, sheet_cm, cfg, arm)

    r_in, r_out = reach_annulus(arm.L1_cm, arm.L2_cm)
    metrics = {
        "H_sheet_from_px": H,
        "reference_residual_rms_cm": rms(fit.residuals_px),
        "reference_residual_max_cm": float(np.max(fit.residuals_px)),
        "n_shapes": {c: sum(s.color == c for s in shapes) for c in CHANNEL},
        "reach_annulus_cm": [r_in, r_out],
        "targets": {},
    }
    truth = io.read_json(args.truth) if args.truth else None
    truth_pos = {s["name"]: np.asarray(s["center_cm"]) for s in truth["shapes"]} if truth else {}
    for r in rows:
        entry = {k: r[k] for k in ("status", "reason") if k in r}
        if "sheet_cm" in r:
            entry["sheet_cm"] = r["sheet_cm"]
            entry["ruler_offset_cm"] = float(np.linalg.norm(np.subtract(r["sheet_cm"], r["ruler_cm"])))
            if r["target"] in truth_pos:
                entry["world_error_cm"] = float(np.linalg.norm(np.subtract(r["sheet_cm"], truth_pos[r["target"]])))
        if r["status"] == "ok":
            entry.update(q_deg=r["q_deg"], fk_error_cm=r["fk_error_cm"])
        metrics["targets"][r["target"]] = entry

    out = Path(args.out_dir)
    images = {}
    for r in rows:
        if r["status"] == "ok":
            images[r["target"]] = draw.draw_arm(img, H_px, np.asarray(r["q"]), arm.L1_cm, arm.L2_cm, label=r["target"])
    for r in rows:
        if r["status"] != "ok":  # a refused target's figure says so, and shows no arm
            images[r["target"]] = draw.caption(img, f"{r['target']}: refused, {r['reason']}")
    io.write_text(out / "sheet_homography.txt", "\n".join(" ".join(f"{v:.10g}" for v in row) for row in H) + "\n")
    io.write_text(out / "shapes.csv", shapes_csv(shapes, sheet_cm))
    io.write_text(out / "joint_angles.csv", angles_csv(rows))
    io.write_text(out / "paper_comparison.md", paper_comparison(H, rows, arm))
    for name, image in images.items():
        io.write_image(out / f"arm_{name}.png", image)
    io.write_json(args.out_metrics, metrics)

    views = ["sheet"] + [f"arm_{n}" for n in images]
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views(STAGE, views)
    ) as rec:
        record.log_image(rec, f"/{STAGE}/sheet/image", img)
        record.log_points(
            rec,
            f"/{STAGE}/sheet/image/references",
            ordered,
            labels=[str(k + 1) for k in range(len(ordered))],
            color=record.COLORS["predicted"],
            radius=6.0,
        )
        uv = np.array([s.uv for s in shapes]).reshape(-1, 2)
        record.log_points(
            rec,
            f"/{STAGE}/sheet/image/shapes",
            uv,
            labels=[f"{s.color} {s.kind} ({x:.1f}, {y:.1f})" for s, (x, y) in zip(shapes, sheet_cm)],
        )
        axes = np.array([[0, 0], [5, 0], [0, 0], [0, 5]], float)
        record.log_segments(
            rec,
            f"/{STAGE}/sheet/image/sheet_axes",
            sheet_positions(H_px, axes[[0, 2]]),
            sheet_positions(H_px, axes[[1, 3]]),
            color=record.COLORS["truth"],
        )
        for name, image in images.items():
            record.log_image(rec, f"/{STAGE}/arm_{name}/image", image)


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--arm", required=True, help="the arm's config slice as JSON")
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--truth", type=optional_path, default=None)
    p.add_argument("--out-dir", required=True)
    p.add_argument("--targets", required=True, help="comma-separated target names (the arm_<target>.png outputs)")
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    out = Path(args.out_dir)
    files = [out / f for f in ("sheet_homography.txt", "shapes.csv", "joint_angles.csv", "paper_comparison.md")]
    files += [out / f"arm_{t}.png" for t in args.targets.split(",") if t]
    run(STAGE, main, args, files + [Path(args.out_metrics), Path(args.recording)])


if __name__ == "__main__":
    cli()
