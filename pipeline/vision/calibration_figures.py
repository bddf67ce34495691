"""Figures of a calibration's quality, rendered off-screen to RGB arrays (the writer lives in
io.py): the projection uncertainty and the cross-validation across the image, and the
per-view residuals with the corners' coverage of the image."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.patches import Rectangle

from pipeline.common.figure import figure as _figure
from pipeline.common.figure import to_rgb as _to_rgb

from pipeline.vision.calibration_uncertainty import (
    REGIONS,
    CrossValidation,
    UncertaintyMap,
)


def _view_colours(n: int) -> list:
    """One colour per view: matplotlib's 10 cycle colours, its 20 paired ones beyond 10 views."""
    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(k % cmap.N) for k in range(n)]


def _where(distance_mm: float | None) -> str:
    return "at infinity" if distance_mm is None else f"at {distance_mm / 1000.0:g} m"


#: contour levels (px): a 1-2-5 sequence, readable on any scale
LEVELS = np.array([m * 10.0**e for e in range(-3, 4) for m in (1, 2, 5)])


def _heat(
    ax, fig, xs, ys, values, size, title: str, label: str, vmax: float, corners=None
) -> None:
    """A heat map over the image (pixel axes, row 0 on top), its colours from 0 to ``vmax``
    (larger values in the top colour) and contours at the 1-2-5 levels it spans."""
    w, h = size
    vmax = vmax if vmax > 0 else 1.0
    im = ax.imshow(
        values,
        extent=(xs[0], xs[-1], ys[-1], ys[0]),
        cmap="viridis",
        vmin=0.0,
        vmax=vmax,
        interpolation="bilinear",
    )
    levels = LEVELS[(LEVELS > values.min()) & (LEVELS < values.max())]
    if len(levels) > 6:  # every other level where the values span a wide range
        levels = levels[::2]
    if len(levels):
        cs = ax.contour(xs, ys, values, levels=levels, colors="white", linewidths=0.7)
        ax.clabel(cs, fmt="%g", fontsize=7)
    if corners is not None:
        ax.plot(corners[:, 0], corners[:, 1], ".", color="red", ms=1.5, alpha=0.6)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    fig.colorbar(
        im,
        ax=ax,
        shrink=0.85,
        label=label,
        extend="max" if values.max() > vmax else "neither",
    )


def _colour_top(values: np.ndarray, typical: float) -> float:
    """The top of a colour scale: the largest value, but at most 5 times ``typical`` (the
    centre's), so that the well-determined middle of the image is not one colour beside
    corners many times worse; the contours go on beyond."""
    return (
        float(min(np.max(values), 5.0 * typical))
        if typical > 0
        else float(np.max(values))
    )


def uncertainty_figure(
    maps: list[UncertaintyMap],
    cross: CrossValidation,
    image_size: tuple[int, int],
    corners: np.ndarray,
) -> np.ndarray:
    """Top row: the predicted projection uncertainty (worst-direction standard deviation) at
    infinity and at the distance, the corners observed in red. Bottom row: the
    cross-validation, the difference of the two halves' models beside the one their
    uncertainties predict (on one colour scale), or why it was skipped."""
    fig = _figure(figsize=(12, 9), dpi=100)
    axes = fig.subplots(2, 2)
    for ax, m in zip(axes[0], maps):
        _heat(
            ax, fig, m.xs, m.ys, m.std_px, image_size,
            f"predicted projection uncertainty {_where(m.distance)}\n"
            f"centre {m.named['centre']:.3f} px, worst {m.std_px.max():.3f} px",
            "1-sigma, worst direction (px)", _colour_top(m.std_px, m.named["centre"]), corners,
        )  # fmt: skip
    if cross:
        d, m = cross.difference, maps[0]
        both = np.concatenate(
            [d.diff_px.ravel(), d.predicted_px["at_infinity"].ravel()]
        )
        top = _colour_top(both, float(np.median(d.predicted_px["at_infinity"])))
        _heat(
            axes[1, 0], fig, m.xs, m.ys, d.diff_px, image_size,
            f"cross-validation: the two halves' models differ by\nRMS {d.diff_rms_px:.3f} px "
            f"(after a {d.rotation_deg:.2f} deg rotation; any distance)",
            "difference (px)", top,
        )  # fmt: skip
        _heat(
            axes[1, 1], fig, m.xs, m.ys, d.predicted_px["at_infinity"], image_size,
            f"the difference the halves' uncertainties predict (at infinity)\n"
            f"RMS {d.predicted_rms_px('at_infinity'):.3f} px: ratio {d.ratio('at_infinity'):.2f}, "
            f"{'agrees' if cross.agrees else 'DOES NOT AGREE'} (tolerance {cross.tolerance:g})",
            "RMS difference (px)", top,
        )  # fmt: skip
    else:
        for ax in axes[1]:
            ax.axis("off")
        axes[1, 0].text(
            0.0,
            0.5,
            f"cross-validation skipped:\n{cross.skipped}",
            fontsize=11,
            wrap=True,
            va="center",
        )
    fig.tight_layout()
    return _to_rgb(fig)


def residuals_figure(
    view_names: list[str],
    per_view_rms_px: list[float],
    corners: list[np.ndarray],
    residuals: list[np.ndarray],
    image_size: tuple[int, int],
    counts: np.ndarray,
    dropped: dict[str, float] | None = None,
    outlier_factor: float | None = None,
) -> np.ndarray:
    """Left: each view's RMS reprojection error (MATLAB's Camera Calibrator's bar chart), with
    the overall RMS and the views dropped as outliers (their RMS in the first fit). Middle: the
    residual vectors (projected minus detected) at the corners, magnified. Right: where the
    corners fell, with the count in each of the 3 x 3 regions and those without corners
    hatched."""
    dropped = dropped or {}
    w, h = image_size
    fig = _figure(figsize=(16, 5), dpi=100)
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.0, 1.2, 1.2]})
    ax = axes[0]
    names = list(view_names) + list(dropped)
    values = list(per_view_rms_px) + list(dropped.values())
    view_colours = _view_colours(len(view_names))
    colours = view_colours + ["0.6"] * len(dropped)
    y = np.arange(len(names))
    ax.barh(y, values, color=colours)
    overall = float(np.sqrt(np.mean(np.square(per_view_rms_px))))
    ax.axvline(overall, color="k", ls="--", lw=1, label=f"overall RMS {overall:.3f} px")
    if outlier_factor is not None:
        limit = outlier_factor * float(np.median(per_view_rms_px))
        ax.axvline(
            limit,
            color="r",
            ls=":",
            lw=1,
            label=f"{outlier_factor:g} x median = {limit:.3f} px",
        )
    ax.set_yticks(
        y, [f"{n} (dropped)" if n in dropped else n for n in names], fontsize=8
    )
    ax.invert_yaxis()
    ax.set_xlabel("RMS reprojection error (px)")
    ax.set_title("each view's RMS", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(axis="x", alpha=0.3)

    ax = axes[1]
    pts = np.vstack(corners)
    res = np.vstack(residuals)
    typical = float(np.median(np.linalg.norm(res, axis=1))) or 1.0
    gain = (
        0.04 * max(w, h) / typical
    )  # a typical residual as an arrow of 4 % of the image
    gain = float(10 ** np.floor(np.log10(gain)))  # a round magnification
    for k, (c, r) in enumerate(zip(corners, residuals)):
        ax.quiver(
            c[:, 0], c[:, 1], gain * r[:, 0], gain * r[:, 1], color=view_colours[k],
            angles="xy", scale_units="xy", scale=1.0, width=0.003,
        )  # fmt: skip
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"residuals (projected - detected) x {gain:g}", fontsize=10)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")

    ax = axes[2]
    ax.plot(pts[:, 0], pts[:, 1], ".", ms=2, color="C0")
    for r in range(3):
        for c in range(3):
            x0, y0 = -0.5 + c * w / 3, -0.5 + r * h / 3
            if counts[r, c] == 0:
                ax.add_patch(
                    Rectangle(
                        (x0, y0), w / 3, h / 3, fill=False, hatch="//", color="C3", lw=0
                    )
                )
            label = (
                f"{REGIONS[r][c]}\n{counts[r, c]} corners"
                if counts[r, c]
                else f"{REGIONS[r][c]}\nno corners"
            )
            ax.text(x0 + w / 6, y0 + h / 6, label, ha="center", va="center", fontsize=8,
                    color="C3" if counts[r, c] == 0 else "k",
                    bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})  # fmt: skip
    for k in (1, 2):
        ax.axvline(-0.5 + k * w / 3, color="0.5", lw=0.8)
        ax.axhline(-0.5 + k * h / 3, color="0.5", lw=0.8)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"coverage: {len(pts)} corners in {len(corners)} views", fontsize=10)
    ax.set_xlabel("x (px)")
    fig.tight_layout()
    return _to_rgb(fig)
