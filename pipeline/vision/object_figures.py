"""Figures of the objects stage drawn with matplotlib, off-screen, to RGB arrays: the top-down
map of the floor (what a robot's planner would use) and the residual parallax of the solids
after the floor homography (seed 000 §2.1.1, shown in sec2_1.pdf).

Convention
----------
World points ``(X, Y)`` metres on the floor (the frame of floor6_world.jpg); image points
``(x, y)`` = (column, row); parallax in pixels of floor6.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle

from pipeline.common.figure import to_rgb

OBJECT_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


#: a photograph in a figure is drawn from a copy at most this wide: the figure shows a few
#: hundred pixels across, and matplotlib resamples the whole array it is given on every draw
FIGURE_MAX_WIDTH_PX = 1280


def _for_figure(image: np.ndarray, *, nearest: bool = False) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """``image`` shrunk to at most :data:`FIGURE_MAX_WIDTH_PX` wide (area averaging, or the
    nearest pixel for values that must not mix), and the ``imshow`` extent that keeps the
    axes in the full image's pixel coordinates (centres at integers)."""
    from pipeline.vision.warp import shrink_to_width

    h, w = image.shape[:2]
    return shrink_to_width(image, FIGURE_MAX_WIDTH_PX, nearest=nearest), (-0.5, w - 0.5, h - 0.5, -0.5)


def _anchor(kind: str, fp) -> tuple[float, float]:
    """A point of a truth footprint (for the map's extent)."""
    if kind == "cylinder" or kind.endswith("polygon"):
        return (fp[0], fp[1])
    return (fp[0], fp[2])


def topdown_map(
    objects: list[dict],
    views: dict[str, np.ndarray],
    tile_size_m: float | None,
    *,
    cameras: dict[str, np.ndarray] | None = None,
    truth_footprints: list[tuple[str, str, tuple]] | None = None,
    note: str = "",
    frame: str = "world frame of floor6_world.jpg",
) -> np.ndarray:
    """The floor seen from above in world metres.

    Parameters
    ----------
    objects : list of dict
        Per object: ``contact`` and ``centroid`` ``(X, Y)``, ``front_edge`` ``(M, 2)``, the
        visible front edge of its base, and optionally ``rgb`` (its colour in the image, 0-255).
    views : dict
        View name -> the floor it sees, a polygon ``(M, 2)``.
    tile_size_m : float or None
        The tile grid (the world origin sits on a tile corner); ``None``: no grid (a frame
        whose axes need not follow the tiles).
    cameras : dict, optional
        View name -> camera centre ``(X, Y)`` on the floor (where known).
    truth_footprints : list, optional
        ``(name, kind, footprint)`` of a rendered scene's objects, drawn dashed; ``kind``
        ``polygon`` or ``flat_polygon`` has the footprint's corners ``(x0, y0, x1, y1, ...)``.
    note : str
        A line under the map.
    frame : str
        The world frame's name, for the title.
    """
    fig = Figure(figsize=(9.0, 7.4), dpi=100)
    ax = fig.add_axes([0.08, 0.1, 0.6, 0.84])
    # the map spans the objects and the cameras; the views' floor is cut at its edge
    pts = [np.asarray([o["contact"], o["centroid"]]) for o in objects]
    pts += [np.asarray(o["front_edge"]).reshape(-1, 2) for o in objects]
    pts += [np.asarray(c).reshape(1, 2) for c in (cameras or {}).values()]
    pts += [np.asarray(_anchor(kind, fp)).reshape(1, 2) for _, kind, fp in truth_footprints or []]
    if pts:  # and the floor in front of the objects, up to 1 m from them
        near = np.vstack(pts)
        near = near[np.all(np.isfinite(near), axis=1)]
        for poly in views.values():
            poly = np.asarray(poly).reshape(-1, 2)
            gap = np.maximum(np.maximum(near.min(axis=0) - poly, poly - near.max(axis=0)), 0.0)
            pts.append(poly[np.linalg.norm(gap, axis=1) <= 1.0])
    else:
        pts = [np.asarray(p).reshape(-1, 2) for p in views.values()]
    allp = np.vstack(pts)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    lo, hi = allp.min(axis=0) - 0.4, allp.max(axis=0) + 0.4
    s = tile_size_m
    if s is not None:
        for x in np.arange(np.floor(lo[0] / s), np.ceil(hi[0] / s) + 1) * s:
            ax.axvline(x, color="0.8", lw=0.8, zorder=0)
        for y in np.arange(np.floor(lo[1] / s), np.ceil(hi[1] / s) + 1) * s:
            ax.axhline(y, color="0.8", lw=0.8, zorder=0)
    for k, (name, poly) in enumerate(views.items()):
        ax.add_patch(Polygon(poly, closed=True, fill=True, alpha=0.08, color=f"C{k}", zorder=1))
        ax.add_patch(Polygon(poly, closed=True, fill=False, lw=1.2, ls="-", ec=f"C{k}", zorder=1, label=f"floor seen by {name}"))
    for name, kind, fp in truth_footprints or []:
        if kind == "cylinder":
            patch = Circle(fp[:2], fp[2], fill=False, ls="--", lw=1.0, ec="0.3", zorder=2)
        elif kind.endswith("polygon"):
            patch = Polygon(np.reshape(fp, (-1, 2)), closed=True, fill=False, ls="--", lw=1.0, ec="0.3", zorder=2)
        else:
            patch = Rectangle((fp[0], fp[2]), fp[1] - fp[0], fp[3] - fp[2], fill=False, ls="--", lw=1.0, ec="0.3", zorder=2)
        ax.add_patch(patch)
        if kind.startswith("flat"):
            xy = np.reshape(fp, (-1, 2)) if kind.endswith("polygon") else np.array([[fp[0], fp[2]], [fp[1], fp[2]]])
            ax.annotate(f"{name} (flat)", (xy[:, 0].mean(), xy[:, 1].min()), xytext=(0, -10), textcoords="offset points",
                        ha="center", fontsize=7, color="0.35")  # fmt: skip
    for k, o in enumerate(objects):
        c = tuple(np.asarray(o["rgb"]) / 255.0) if "rgb" in o else OBJECT_COLOURS[k % len(OBJECT_COLOURS)]
        edge = np.asarray(o["front_edge"]).reshape(-1, 2)
        if len(edge):
            ax.plot(edge[:, 0], edge[:, 1], color=c, lw=3, solid_capstyle="round", zorder=3)
        ax.plot(*o["contact"], marker="X", ms=10, mec="k", mfc=c, zorder=4)
        ax.plot(*o["centroid"], marker="o", ms=5, mec="k", mfc="none", zorder=4)
        ax.annotate(f"{k + 1}", o["contact"], xytext=(8, -12), textcoords="offset points", fontsize=11, weight="bold", color="k")
    for k, (name, pos) in enumerate((cameras or {}).items()):
        ax.plot(*pos, marker="^", ms=11, mec="k", mfc="w", zorder=5)
        ax.annotate(f"{name} camera", pos, xytext=(-10 if k % 2 == 0 else 10, -16), textcoords="offset points",
                    ha="right" if k % 2 == 0 else "left", fontsize=8)  # fmt: skip
    ax.plot([], [], color="k", lw=3, label="front edge of an object's base")
    ax.plot([], [], ls="none", marker="X", ms=9, mec="k", mfc="0.6", label="ground contact (numbered)")
    ax.plot([], [], ls="none", marker="o", ms=5, mec="k", mfc="none", label="blob centroid on the floor")
    if truth_footprints:
        ax.plot([], [], ls="--", color="0.3", lw=1, label="true footprint")
    if cameras:
        ax.plot([], [], ls="none", marker="^", ms=9, mec="k", mfc="w", label="camera position")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("world X (m)")
    ax.set_ylabel("world Y (m)")
    tiles = f"tiles of {tile_size_m:g} m; " if tile_size_m is not None else ""
    ax.set_title(f"Top-down map of the floor ({tiles}{frame})", fontsize=10, loc="left")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    if note:
        fig.text(0.08, 0.015, note, fontsize=8, wrap=True)
    return to_rgb(fig)


def parallax_figure(
    image: np.ndarray,
    samples: list[dict],
    *,
    source: str,
    overlay: np.ndarray | None = None,
) -> np.ndarray:
    """Where the floor homography fails, and by how many pixels.

    Parameters
    ----------
    image : (rows, cols, 3) uint8
        floor6.
    samples : list of dict
        Per object: ``name``, ``pixels`` ``(N, 2)`` (where it is seen in floor6), ``parallax_px``
        ``(N,)`` and, with truth, ``height_m`` ``(N,)``.
    source : str
        ``truth`` (parallax of the solids' true surfaces, from the true cameras) or
        ``measured`` (the displacement between floor6 and floor7 warped into it, from optical
        flow inside each object's region; ``overlay`` holds it per pixel).
    """
    with_height = source == "truth" and any("height_m" in s for s in samples)
    fig = Figure(figsize=(11.0, 4.6) if with_height else (7.0, 5.0), dpi=100)
    ax = fig.add_axes([0.02, 0.1, 0.55, 0.8] if with_height else [0.03, 0.08, 0.8, 0.84])
    photo, extent = _for_figure(image)
    photo = (0.45 * photo + 0.55 * 128).astype(np.uint8)
    ax.imshow(photo, extent=extent)
    vmax = max([float(np.max(s["parallax_px"])) for s in samples if len(s["parallax_px"])] + [1.0])
    if overlay is not None:
        shown, extent = _for_figure(overlay.astype(np.float32), nearest=True)
        art = ax.imshow(np.ma.masked_less_equal(shown, 0), cmap="magma", vmin=0, vmax=vmax, alpha=0.9, extent=extent)
    else:
        art = None
        for s in samples:
            if len(s["pixels"]):
                art = ax.scatter(s["pixels"][:, 0], s["pixels"][:, 1], c=s["parallax_px"], s=4, cmap="magma", vmin=0, vmax=vmax, lw=0)
    for s in samples:
        if len(s["pixels"]):
            top = s["pixels"][np.argmin(s["pixels"][:, 1])]
            ax.annotate(f"{s['name']}: up to {np.max(s['parallax_px']):.0f} px", top, xytext=(0, -8), textcoords="offset points",
                        ha="center", fontsize=8, color="w", weight="bold")  # fmt: skip
    ax.set_axis_off()
    ax.set_title("floor6: residual parallax after the floor homography (0 on the floor)", fontsize=9)
    if art is not None:
        cax = fig.add_axes([0.54 if with_height else 0.85, 0.1, 0.015, 0.8])
        fig.colorbar(art, cax=cax, label="pixels")
    if with_height:
        ax2 = fig.add_axes([0.7, 0.14, 0.28, 0.74])
        # tallest first, so that the shorter solids' samples stay visible on top
        order = sorted(range(len(samples)), key=lambda k: -float(np.max(samples[k].get("height_m", [0.0]), initial=0.0)))
        for k in order:
            s = samples[k]
            if len(s["parallax_px"]):
                ax2.scatter(s["height_m"] * 100, s["parallax_px"], s=2, color=OBJECT_COLOURS[k % len(OBJECT_COLOURS)], label=s["name"])
        ax2.set_xlabel("height above the floor (cm)")
        ax2.set_ylabel("residual parallax (px)")
        ax2.set_xlim(left=0)
        ax2.set_ylim(bottom=0)
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=7, markerscale=3)
        ax2.set_title("parallax grows with height (truth)", fontsize=9)
    return to_rgb(fig)


def heights_figure(heights, rows: list[dict], truth_m: dict[int, float] | None = None) -> np.ndarray:
    """Each object's height from the two views.

    Parameters
    ----------
    heights : pipeline.vision.heights.Heights
        The sweep's result: the undistorted working image of floor6, its labels and the height
        each confident pixel matched at.
    rows : list of dict
        Per object: ``object`` (its label), ``height_m`` (``None`` when not estimated) and ``note``.
    truth_m : dict, optional
        Object label -> true height (m), drawn beside the estimate.
    """
    n = len(rows)
    fig = Figure(figsize=(12.0, 5.2), dpi=100)
    ax = fig.add_axes([0.01, 0.08, 0.52, 0.84])
    ax.imshow((0.45 * heights.image + 0.55 * 128).astype(np.uint8))
    vmax = max([r["height_m"] for r in rows if r["height_m"] is not None] + [0.05]) * 1.25
    shown = np.ma.masked_invalid(heights.height_map)
    art = ax.imshow(shown, cmap="viridis", vmin=0.0, vmax=vmax, interpolation="nearest")
    for k, r in enumerate(rows):
        ys, xs = np.nonzero(heights.labels == r["object"])
        if not len(xs):
            continue
        text = f"{r['object']}: {r['height_m'] * 100:.1f} cm" if r["height_m"] is not None else f"{r['object']}: no height"
        if truth_m and r["object"] in truth_m:
            text += f"\n(true {truth_m[r['object']] * 100:.1f})"
        top = (float(np.median(xs)), float(ys.min()))
        ax.annotate(text, top, xytext=(0, 6), textcoords="offset points", ha="center", va="bottom", fontsize=8, color="w",
                    weight="bold", bbox={"boxstyle": "round,pad=0.2", "fc": "0.15", "lw": 2,
                    "ec": OBJECT_COLOURS[k % len(OBJECT_COLOURS)], "alpha": 0.8})  # fmt: skip
    ax.set_axis_off()
    ax.set_title("floor6 (undistorted): the height each textured pixel matched at", fontsize=9)
    cax = fig.add_axes([0.535, 0.1, 0.012, 0.8])
    fig.colorbar(art, cax=cax, label="height above the floor (m)")
    ax2 = fig.add_axes([0.655, 0.12, 0.33, 0.76])
    for k, r in enumerate(rows):
        vals = heights.height_map[heights.labels == r["object"]]
        vals = vals[np.isfinite(vals)]
        c = OBJECT_COLOURS[k % len(OBJECT_COLOURS)]
        if len(vals):
            ax2.hist(vals * 100, bins=np.arange(0, heights.max_height_m * 100 + 1, 1.0), histtype="step", color=c, label=f"object {r['object']}")
        if r["height_m"] is not None:
            ax2.axvline(r["height_m"] * 100, color=c, lw=1.5)
        if truth_m and r["object"] in truth_m:
            ax2.axvline(truth_m[r["object"]] * 100, color=c, lw=1.0, ls=":")
    ax2.set_xlabel("matched height (cm); solid line: estimate" + (", dotted: truth" if truth_m else ""))
    ax2.set_ylabel("pixels")
    ax2.set_xlim(0, heights.max_height_m * 100)
    ax2.grid(alpha=0.3)
    if n:
        ax2.legend(fontsize=7)
    ax2.set_title("each object's pixels by height:\nits top is the highest strong mode above the floor", fontsize=9)
    if not n:
        ax.text(0.5, 0.5, "no objects detected", transform=ax.transAxes, ha="center", color="w", fontsize=14)
    return to_rgb(fig)
