"""Stage: map the worksheet photograph to sheet coordinates and solve the arm's inverse
kinematics for each target (seed 001, results part a).

Deliverables: ``sheet_homography.txt`` (``H_sheet_from_px``, 0-based pixels -> cm),
``shapes.csv`` (every detected shape), ``joint_angles.csv`` (each target's angles or the reason
it was refused), ``arm_<target>.png`` (the arm reaching each target over the photograph, the
seed's figures 7, 9 and 11) and ``paper_comparison.md`` (the seed's printed values beside ours).
"""

from __future__ import annotations

import logging
import math
from typing import Literal

from pydantic import Field, field_validator

from pipeline import layout
from pipeline.config import JpegQuality, Section
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    deliverable,
    metrics,
    recording,
    scene_file,
    truth,
)

log = logging.getLogger("pipeline")

Color = Literal["red", "green", "blue"]


Point2 = tuple[float, float]


class TargetConfig(Section):
    """A shape the arm is sent to: the detected shape of this colour and kind nearest to
    ``ruler_cm`` (the position measured on the printed sheet)."""

    name: str = Field(pattern=r"^[A-Za-z0-9_]+$")
    color: Color
    kind: Literal["circle", "rectangle"]
    ruler_cm: Point2


class ColorThresholds(Section):
    """Chromaticity thresholds of the seed's ``getColor`` (it uses 0.45 for every colour)."""

    red: float = Field(0.45, gt=1 / 3, lt=1.0)
    green: float = Field(0.45, gt=1 / 3, lt=1.0)
    blue: float = Field(0.45, gt=1 / 3, lt=1.0)


SEED_TARGETS = (
    TargetConfig(name="red_rectangle", color="red", kind="rectangle", ruler_cm=(20.1, 15.6)),
    TargetConfig(name="green_rectangle", color="green", kind="rectangle", ruler_cm=(6.8, 14.6)),
    TargetConfig(name="red_circle", color="red", kind="circle", ruler_cm=(7.4, 19.0)),
)


#: the largest distance two reference circles of a printed worksheet can be apart (cm): an A0
#: sheet's diagonal (84.1 x 118.9 cm); the seed's are 31 cm apart at most
MAX_SHEET_CM = 146.0


class WorksheetConfig(Section):
    """Worksheet mapping (seed 001): colour segmentation, the nine reference circles, targets."""

    #: ruler positions of the nine blue reference circles, in order (the seed's values)
    reference_circles_cm: tuple[Point2, ...] = Field(
        default=(
            (25.2, 1.3),
            (13.2, 1.3),
            (1.0, 1.3),
            (25.2, 12.0),
            (12.8, 12.4),
            (1.3, 12.0),
            (25.2, 20.5),
            (12.0, 20.7),
            (1.4, 20.5),
        ),
        min_length=9,
        max_length=9,
    )
    thresholds: ColorThresholds = ColorThresholds()
    #: take the light's colour out first, by the paper's (the median of the brightest quarter
    #: of the photograph): under a warm lamp or a webcam's white balance the paper's red
    #: chromaticity rises toward the threshold and a red shape's falls toward the paper's
    white_balance: bool = True
    #: regions smaller than this are noise, not shapes (a 1.6 cm circle covers ~1800 px)
    min_area_px: int = Field(150, ge=1, le=10**7)
    #: a shape filling at least this share of its smallest enclosing rectangle is a rectangle,
    #: less a circle (a disc, or the ellipse it is in a view: pi/4 = 0.785; the rendered sheet's
    #: circles 0.77-0.83 and rectangles 0.92-0.98, at full size to a third of it)
    rectangle_fill_min: float = Field(0.875, gt=0.785, lt=1.0)
    #: a shape that is no rectangle is a circle where it overlaps the ellipse of its moments by
    #: at least this (intersection over union, its holes filled), else another shape that no
    #: target is taken for: discs and ellipses 0.97-1.0 (a ragged edge 0.93, a 9 x 4 px ellipse
    #: 0.87), a triangle 0.66, two circles touching into one region 0.79
    circle_ellipse_min: float = Field(0.85, gt=0.0, lt=1.0)
    #: image directions of the sheet's +x and +y axes (the seed's webcam: right and up)
    x_dir_px: Point2 = (1.0, 0.0)
    y_dir_px: Point2 = (0.0, -1.0)
    #: a reference circle further than this from the fitted homography stops the stage
    max_reference_residual_cm: float = Field(0.6, gt=0.0, le=10.0)
    #: a target's detected shape must lie within this of its ruler position; farther (or none of
    #: its colour and kind), the target is refused in joint_angles.csv, with the reason, not an error
    max_target_offset_cm: float = Field(2.0, gt=0.0, le=50.0)
    targets: tuple[TargetConfig, ...] = SEED_TARGETS
    jpeg_quality: JpegQuality = 95

    @field_validator("reference_circles_cm")
    @classmethod
    def _distinct_circles(cls, refs):
        # printed circles 1.6 cm across: two centres closer than 1 cm are one circle given twice
        close = [(a, b) for k, a in enumerate(refs) for b in refs[k + 1 :] if math.dist(a, b) < 1.0]
        if close:
            raise ValueError(f"the nine ruler positions must be distinct circles, at least 1 cm apart; {close[0][0]} and {close[0][1]} are not")
        span = max(math.dist(a, b) for k, a in enumerate(refs) for b in refs[k + 1 :])
        if span > MAX_SHEET_CM:
            raise ValueError(
                f"the ruler positions lie up to {span:.4g} cm apart, more than a printed sheet ({MAX_SHEET_CM:g} cm, an A0 "
                f"sheet's diagonal): reference_circles_cm must be centimetres{' (these look like millimetres)' if span / 10 <= MAX_SHEET_CM else ''}"
            )
        return refs

    @field_validator("x_dir_px", "y_dir_px")
    @classmethod
    def _a_direction(cls, d, info):
        if math.hypot(*d) == 0.0:
            raise ValueError(f"{list(d)} is no direction: give the image direction of the sheet's axis, such as [1, 0] for right")
        other = info.data.get("x_dir_px") if info.field_name == "y_dir_px" else None
        if other is not None and math.hypot(*other) > 0.0:
            sin = abs(other[0] * d[1] - other[1] * d[0]) / (math.hypot(*other) * math.hypot(*d))
            if sin < 0.5:
                raise ValueError(
                    f"{list(d)} lies {math.degrees(math.asin(min(sin, 1.0))):.0f} degrees from the line of x_dir_px {list(other)}: the sheet's "
                    "x and y axes must be at least 30 degrees apart in the photograph (for the seed's webcam: [1, 0] and [0, -1])"
                )
        return d

    @field_validator("targets")
    @classmethod
    def _unique_names(cls, targets):
        names = [t.name for t in targets]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"target names must be unique; repeated: {sorted(dup)}")
        return targets


class ArmConfig(Section):
    """The two-link arm of seed 001 (lengths in cm, its unit)."""

    L1_cm: float = Field(15.0, gt=0.0, le=1000.0)
    L2_cm: float = Field(15.0, gt=0.0, le=1000.0)
    #: ``plus``: sin(theta2) >= 0, the seed's formula; ``minus``: the other elbow
    elbow: Literal["plus", "minus"] = "plus"
    #: targets this close to the rim of the reachable annulus are refused (elbow singularity)
    rim_tol_cm: float = Field(1e-3, ge=0.0, le=10.0)



def _arm_figures(ctx) -> list[str]:
    return [f"arm_{t.name}.png" for t in ctx.section("worksheet").targets]


STAGE = Stage(
    name="worksheet",
    run="pipeline.stages.worksheet:run",
    config={"worksheet": WorksheetConfig, "arm": ArmConfig},
    kinds=("worksheet",),
    inputs={"sheet": scene_file(layout.SHEET), "truth": truth(layout.TRUTH_WORKSHEET)},
    outputs={
        "homography": deliverable("sheet_homography.txt"),
        "shapes": deliverable("shapes.csv"),
        "angles": deliverable("joint_angles.csv"),
        "comparison": deliverable("paper_comparison.md"),
        "arms": deliverable(_arm_figures, caption="worksheet.rst", section="001 worksheet and IK"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(450, 150),
    work=Work(0.3, 0.25),  # 0.5 s for the 0.9 MP worksheet (benchmarks/README.md)
)


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.arm.kinematics import reach_annulus
    from pipeline.arm.targets import (
        angles_csv,
        paper_comparison,
        shapes_csv,
        solve_targets,
    )
    from pipeline.common.projective import rms
    from pipeline.vision.scoring import score_targets
    from pipeline.vision.worksheet import (
        CHANNEL,
        detect_shapes,
        fit_reference_circles,
        paper_white,
        sheet_positions,
    )

    cfg: WorksheetConfig = job.config["worksheet"]
    arm: ArmConfig = job.config["arm"]
    img = io.read_image(job.inputs.sheet)
    white = paper_white(img) if cfg.white_balance else None
    if white is not None:
        log.info("the paper's white (linear RGB, mean 1): %s; the colours are taken relative to it", " ".join(f"{v:.3f}" for v in white))
    shapes = detect_shapes(
        img, cfg.thresholds.model_dump(), min_area_px=cfg.min_area_px, rectangle_fill_min=cfg.rectangle_fill_min,
        circle_ellipse_min=cfg.circle_ellipse_min, white=white
    )
    for color in CHANNEL:
        mine = [s for s in shapes if s.color == color]
        log.info("%s: %d shapes (%d circles)", color, len(mine), sum(s.kind == "circle" for s in mine))
    hint = f" (tune worksheet.thresholds.blue = {cfg.thresholds.blue:g}, worksheet.min_area_px, worksheet.rectangle_fill_min, worksheet.circle_ellipse_min"
    if white is not None:
        hint += "; or set worksheet.white_balance: false if the brightest quarter of the photograph is not the paper"
    hint += ")"
    refs = np.asarray(cfg.reference_circles_cm, float)
    ordered, fit = fit_reference_circles(
        shapes, refs, x_dir_px=cfg.x_dir_px, y_dir_px=cfg.y_dir_px, max_residual_cm=cfg.max_reference_residual_cm,
        source=str(job.inputs.sheet), hint=hint,
    )  # fmt: skip
    H = fit.H
    H_px = np.linalg.inv(H)
    sheet_cm = sheet_positions(H, np.array([s.uv for s in shapes]).reshape(-1, 2))
    rows = solve_targets(
        shapes, sheet_cm, cfg.targets, max_offset_cm=cfg.max_target_offset_cm,
        L1=arm.L1_cm, L2=arm.L2_cm, elbow=arm.elbow, rim_tol=arm.rim_tol_cm,
    )  # fmt: skip

    r_in, r_out = reach_annulus(arm.L1_cm, arm.L2_cm)
    truth = io.read_json(job.inputs.truth) if job.inputs.truth else None
    metrics = {
        "H_sheet_from_px": H,
        "reference_residual_rms_cm": rms(fit.residuals_px),
        "reference_residual_max_cm": float(np.max(fit.residuals_px)),
        "n_shapes": {c: sum(s.color == c for s in shapes) for c in CHANNEL},
        "paper_white_linear_rgb": None if white is None else [float(v) for v in white],
        "reach_annulus_cm": [r_in, r_out],
        "targets": score_targets(rows, truth),
    }
    images = _figures(img, rows, H_px, arm)
    o = job.outputs
    io.write_text(o.homography, "\n".join(" ".join(f"{v:.10g}" for v in row) for row in H) + "\n")
    io.write_text(o.shapes, shapes_csv(shapes, sheet_cm))
    io.write_text(o.angles, angles_csv(rows))
    io.write_text(o.comparison, paper_comparison(H, rows, arm.L1_cm, arm.L2_cm, arm.elbow))
    figure_files = dict(zip((t.name for t in cfg.targets), o.arms))
    for name, image in images.items():
        io.write_image(figure_files[name], image)
    io.write_json(o.metrics, metrics)
    _record(job, img, ordered, shapes, sheet_cm, H_px, images)


def _figures(img, rows, H_px, arm) -> dict:
    """The arm over the photograph for each reached target; a refused target's figure says so."""
    import numpy as np

    from pipeline.arm.figures import draw_arm
    from pipeline.common import draw

    images = {}
    for r in rows:
        if r["status"] == "ok":
            images[r["target"]] = draw_arm(img, H_px, np.asarray(r["q"]), arm.L1_cm, arm.L2_cm, label=r["target"])
    for r in rows:
        if r["status"] != "ok":
            images[r["target"]] = draw.caption(img, f"{r['target']}: refused, {r['reason']}")
    return images


def _record(job, img, ordered, shapes, sheet_cm, H_px, images) -> None:
    import numpy as np

    from pipeline import record
    from pipeline.vision.worksheet import sheet_positions

    stage = job.stage
    views = ["sheet"] + [f"arm_{n}" for n in images]
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, views)) as rec:
        record.log_image(rec, f"/{stage}/sheet/image", img)
        record.log_points(
            rec, f"/{stage}/sheet/image/references", ordered, labels=[str(k + 1) for k in range(len(ordered))],
            color=record.COLORS["predicted"], radius=6.0,
        )  # fmt: skip
        uv = np.array([s.uv for s in shapes]).reshape(-1, 2)
        labels = [f"{s.color} {s.kind} ({x:.1f}, {y:.1f})" for s, (x, y) in zip(shapes, sheet_cm)]
        record.log_points(rec, f"/{stage}/sheet/image/shapes", uv, labels=labels)
        axes = np.array([[0, 0], [5, 0], [0, 0], [0, 5]], float)
        record.log_segments(
            rec, f"/{stage}/sheet/image/sheet_axes", sheet_positions(H_px, axes[[0, 2]]),
            sheet_positions(H_px, axes[[1, 3]]), color=record.COLORS["truth"],
        )  # fmt: skip
        for name, image in images.items():
            record.log_image(rec, f"/{stage}/arm_{name}/image", image)
