"""The arm's targets on the worksheet (seed 001, results part a): the detected shape each target
names, the joint angles that reach it, and the seed's printed values beside this pipeline's.

Lengths in cm, angles in degrees where a name ends in ``_deg`` (radians in ``q``).
"""

from __future__ import annotations

import logging

import numpy as np

from pipeline.arm.kinematics import inverse_kinematics
from pipeline.common import seed001
from pipeline.common.projective import normalize_homography
from pipeline.vision.geometry import compute_homography
from pipeline.vision.worksheet import select_target

__all__ = ["angles_csv", "paper_comparison", "shapes_csv", "solve_targets"]

log = logging.getLogger("pipeline")


def solve_targets(shapes, sheet_cm, targets, *, max_offset_cm: float, L1: float, L2: float, elbow: str, rim_tol: float) -> list[dict]:
    """For each target (``name``, ``color``, ``kind``, ``ruler_cm``), the detected shape it
    names and the arm's joint angles to reach it, or the reason it was refused."""
    rows = []
    for t in targets:
        match = select_target(
            shapes, sheet_cm, color=t.color, kind=t.kind, ruler_cm=t.ruler_cm, max_offset_cm=max_offset_cm
        )
        row = {"target": t.name, "color": t.color, "kind": t.kind, "ruler_cm": list(t.ruler_cm)}
        if not match:
            row.update(status="refused", reason=match.reason)
            rows.append(row)
            log.info("target %s: refused, %s", t.name, match.reason)
            continue
        x, y = match.sheet_cm
        sol = inverse_kinematics(x, y, L1, L2, elbow=elbow, rim_tol=rim_tol)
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
        log.info("target %s: %s", t.name, f"refused, {row['reason']}" if row["status"] != "ok" else f"({x:.3f}, {y:.3f}) cm")
    return rows


def shapes_csv(shapes, sheet_cm) -> str:
    """``shapes.csv``: every detected shape with its pixel and sheet position."""
    lines = ["color,kind,u_px,v_px,x_cm,y_cm,area_px,circularity,rectangle_fill"]
    for s, (x, y) in zip(shapes, sheet_cm):
        lines.append(f"{s.color},{s.kind},{s.uv[0]:.3f},{s.uv[1]:.3f},{x:.4f},{y:.4f},{s.area_px},{s.circularity:.3f},{s.fill:.3f}")
    return "\n".join(lines) + "\n"


def angles_csv(rows) -> str:
    """``joint_angles.csv``: each target's angles, or the reason it was refused."""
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


def paper_comparison(H_sheet_from_px: np.ndarray, rows, L1: float, L2: float, elbow: str) -> str:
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
    out += ["", f"## Joint angles (degrees, L1 = {L1:g} cm, L2 = {L2:g} cm, elbow {elbow})", ""]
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
