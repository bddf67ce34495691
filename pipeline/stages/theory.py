"""Stage: the homography proof and §2.1.1's answer (seed 000 §2.1, §2.1.1), checked on the
scene's true cameras.

Deliverable: ``sec2_1.pdf``: the proof that two views of a plane are related by
``x2 ~ K2 (R + t n^T / d) K1^-1 x1``, its degenerate case, §2.1.1's answer, the objects stage's
residual-parallax figure and, for a scene with truth, the numerical check: the homography built
from the true ``K, R, t`` and the floor's ``n, d`` against the truth's plane homographies, and
the fitted homographies against it within the error their own residuals predict.
"""

from __future__ import annotations

import logging

from pydantic import Field

from pipeline import layout
from pipeline.config import Section
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    deliverable,
    metrics,
    recording,
    truth,
    upstream,
)

log = logging.getLogger("pipeline")


class TheoryConfig(Section):
    """The proof's numerical check (seed 000 §2.1)."""

    #: spacing of the first view's pixel grid on which homographies are compared; 8 px is the
    #: homography stage's own scoring grid (a few thousand points: the RMS is settled, and cheap)
    grid_step_px: int = Field(8, ge=1, le=256)
    #: "machine precision" for two constructions of one homography, as a transfer distance:
    #: double precision leaves about 1e-13 px on a 640-px image; 1e-9 px allows for the
    #: conditioning of K^-1 and of the inverse in H2 H1^-1 and is still 9 orders below a pixel
    exact_tol_px: float = Field(1e-9, gt=0.0, le=1e-3)
    #: a fitted H agrees with the true one when its transfer error is within this many times
    #: the error its own residuals predict (three standard errors)
    agreement_factor: float = Field(3.0, ge=1.0, le=100.0)


def _synthetic(ctx) -> bool:
    return ctx.synthetic


STAGE = Stage(
    name="theory",
    run="pipeline.stages.theory:run",
    config={"theory": TheoryConfig},
    inputs={
        "truth": truth(layout.TRUTH_FLOORE),
        # the fitted floor2 -> floor3 homography with its points (pts1, pts2, H)
        "fit": upstream("homography", "mat", when=_synthetic),
        # floor6 -> floor7's fitted H, and the per-object parallax numbers
        "objects": upstream("objects", "metrics"),
        "parallax": upstream("objects", "parallax"),
    },
    outputs={
        "pdf": deliverable("sec2_1.pdf", caption="theory.rst", section="000 §2.1"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(300),
    work=Work(1.2),  # 1.0-1.3 s: the PDF's formulas (benchmarks/README.md)
)


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.vision.plane_homography import (
        check_fitted_homography,
        check_plane_homographies,
    )
    from pipeline.vision.theory_document import document_pages, pdf_bytes

    cfg: TheoryConfig = job.config["theory"]
    i, o = job.inputs, job.outputs
    objects = io.read_json(i.objects)
    parallax = io.read_image(i.parallax) if i.parallax else None
    check = None
    if i.truth:
        truth = io.read_json(i.truth)
        check = check_plane_homographies(truth["views"], truth["homographies"], cfg.grid_step_px, cfg.exact_tol_px)
        check["agreement_factor"] = cfg.agreement_factor
        fitted = {}
        if i.fit:
            mat = io.read_mat(i.fit)
            fitted["floor3_from_floor2"] = check_fitted_homography(
                mat["H"], check["views"]["floor3_from_floor2"], truth["views"]["floor2"], cfg.grid_step_px,
                pts=(mat["pts1"], mat["pts2"]), factor=cfg.agreement_factor, source="homography stage",
            )  # fmt: skip
        if "H_7_from_6" in objects:
            fitted["floor7_from_floor6"] = check_fitted_homography(
                np.asarray(objects["H_7_from_6"]), check["views"]["floor7_from_floor6"], truth["views"]["floor6"],
                cfg.grid_step_px, residual_rms_px=objects.get("residual_rms_px"), n_points=objects.get("n_points"),
                source="objects stage",
            )  # fmt: skip
        check["fitted"] = fitted
        for name, c in check["views"].items():
            log.info("%s: built from K, R, t, n, d vs the truth: %.2e px (exact: %s)", name, c["transfer_rms_px"], c["exact"])
        for name, f in fitted.items():
            log.info("%s (%s): transfer %.3f px against the built H, agrees: %s", name, f["source"], f["transfer_rms_px"], f["agrees"])
    note = _parallax_note(objects)
    pages = document_pages(job.scene, check, parallax, note)
    pdf = pdf_bytes(pages, title=f"sec2_1 - {job.scene}")
    with io.atomic_path(o.pdf) as tmp:
        tmp.write_bytes(pdf)
    io.write_json(o.metrics, {"has_truth": check is not None, "parallax_figure": parallax is not None, **(check or {})})
    _record(job, check, parallax)


def _parallax_note(objects: dict) -> str:
    """One line on the parallax per object, from the objects stage's metrics."""
    par = objects.get("parallax", {})
    per = par.get("objects", {})
    if not per:
        return ""
    what = "largest residual parallax" if par.get("source") == "truth" else "largest measured displacement"
    return f"{what.capitalize()} per object: " + ", ".join(f"{n} {v['max_px']:.0f} px" for n, v in per.items()) + "."


def _record(job, check, parallax) -> None:
    from pipeline import record

    stage = job.stage
    views = ["parallax"] if parallax is not None else []
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, views)) as rec:
        if parallax is not None:
            record.log_image(rec, f"/{stage}/parallax/image", parallax)
        lines = ["sec2_1: x2 ~ K2 (R + t n^T / d) K1^-1 x1 for the plane n^T X = d in camera 1's frame."]
        for name, c in (check or {}).get("views", {}).items():
            lines.append(f"- {name}: built vs truth {c['transfer_rms_px']:.2e} px (exact: {c['exact']})")
        for name, f in (check or {}).get("fitted", {}).items():
            lines.append(f"- fitted {name}: {f['transfer_rms_px']:.3f} px from the built H (agrees: {f['agrees']})")
        record.log_text(rec, f"/{stage}/summary", "\n".join(lines))
