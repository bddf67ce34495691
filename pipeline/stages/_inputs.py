"""Loading of the clicked-point tables shared by several stages (read, then validate, and a
pairs file refused where its numbers look meant another way), and the check that check_ext was taken
from floor6's camera position."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pipeline import io
from pipeline.vision.correspondences import (
    PAIR_COLUMNS,
    TILE_COLUMNS,
    check_pairs,
    check_point_set,
)

log = logging.getLogger("pipeline")


def load_pairs(path: Path, img1: np.ndarray, img2: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """``x1,y1,x2,y2`` rows of ``path``, validated against the two images' shapes
    (``cfg``: the correspondences section) and refused where the numbers look meant another way
    (:func:`check_pair_reading`)."""
    p1, p2 = check_pairs(
        io.read_csv_table(path, PAIR_COLUMNS),
        source=str(path),
        shape1=img1.shape,
        shape2=img2.shape,
        collinearity_tol=cfg.collinearity_tol,
        outside_tolerance_px=cfg.outside_tolerance_px,
    )
    check_pair_reading(path, img1, img2, p1, p2)
    return p1, p2


#: a pairs file is taken as misread when another reading of its numbers lays the first image on
#: the second with a difference this many times smaller than the numbers as given leave ...
SWAPPED_RATIO = 1.5
#: ... and those leave more than this (median, 8-bit levels). On the default world the clicks
#: as given leave 2 on floor6 -> floor7 and floor2 -> floor3 and 5 on the panorama pair; with
#: the columns swapped, 9-10 and 9
SWAPPED_MIN_LEVELS = 4.0
#: ... and the other reading lays it there well: within this (a fold of four clicked pairs
#: over the horizon leaves no overlap as written, and 48 levels with the columns swapped) ...
OTHER_MAX_LEVELS = 8.0
#: ... over at least this share of the second image, and half the share the numbers as written
#: cover (a few clicks bunched in a corner, read another way, can lay a sliver of plain floor
#: on plain floor)
OTHER_MIN_SHARE = 0.1
#: the levels above are for a photograph of this mean brightness (its largest channel) or
#: brighter, and shrink with a dimmer one's, whose differences are all smaller
BRIGHT_LEVELS = 128.0


def _readings(p1: np.ndarray, p2: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """The other ways a pairs file's numbers are often meant, each as the points it gives in
    the first and the second image and what it says was wrong."""
    return [
        (p2, p1, "the columns look swapped: with x2,y2 taken as the first image's points and x1,y1 as the second's"),
        (p1[:, ::-1], p2[:, ::-1], "x and y look swapped in both images (row, column order, as a matrix is indexed): "
         "with each point's x and y exchanged"),  # fmt: skip
        (2.0 * p1, 2.0 * p2, "the points look clicked on a copy half the photographs' size (a preview, or a screen "
         "that counts two pixels as one): with every coordinate doubled"),  # fmt: skip
    ]


def _inside(p: np.ndarray, shape) -> bool:
    h, w = shape[:2]
    return bool(np.all((p >= -0.5) & (p <= [w - 0.5, h - 0.5])))


def check_pair_reading(path: Path, img1: np.ndarray, img2: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> None:
    """Refuse a clicked pairs file whose numbers look meant another way: the second image's
    points in ``x1, y1``, each point's ``x`` and ``y`` exchanged (a matrix's row and column),
    or every coordinate half the photographs' pixels (clicked on a preview; points clicked on
    a copy twice the size mostly lie outside the photograph, which the reading refuses). The
    homography fitted to the numbers as given and the one fitted to each other reading (whose
    points lie in the images) each warp the first image onto the second, and one of the others
    lays it there far better, and well, over a comparable part of it
    (:func:`~pipeline.vision.alignment.alignment`, at 320 wide, :data:`SWAPPED_RATIO`,
    :data:`SWAPPED_MIN_LEVELS`, :data:`OTHER_MAX_LEVELS`, :data:`OTHER_MIN_SHARE`, the levels
    scaled down for a dim photograph by :data:`BRIGHT_LEVELS`). Mistakes no check of the points
    alone can see: each reading fits a homography exactly as well."""
    from pipeline.errors import InputFileError
    from pipeline.vision.alignment import alignment
    from pipeline.vision.geometry import estimate_homography

    given = estimate_homography(p1, p2)
    if not given:
        return  # the fit that follows says why
    as_given, given_share, bright = alignment(img2, img1, given.H)
    scale = min(1.0, bright / BRIGHT_LEVELS)
    if not as_given > SWAPPED_MIN_LEVELS * scale:
        return
    best = None
    for q1, q2, what in _readings(p1, p2):
        if not (_inside(q1, img1.shape) and _inside(q2, img2.shape)):
            continue
        other = estimate_homography(q1, q2)
        if not other:
            continue
        diff, share, _ = alignment(img2, img1, other.H)
        if share < max(OTHER_MIN_SHARE, 0.5 * given_share):
            continue
        if diff * SWAPPED_RATIO < as_given and diff <= OTHER_MAX_LEVELS * scale and (best is None or diff < best[0]):
            best = (diff, what)
    if best is not None:
        raise InputFileError(
            f"{path}: {best[1]}, the homography lays the first image on the second with a median difference of "
            f"{best[0]:.1f} levels, against {as_given:.1f} as written; x1,y1 must be the points in the first image of the "
            "pair and x2,y2 in the second, each x the column (from the left) and y the row (from the top) in the "
            "photograph's own pixels"
        )


#: two images are one photograph (a copy, or one re-saved) where this share of their pixels or
#: more differ by at most :data:`SAME_PHOTOGRAPH_LEVELS` in every channel, unwarped and at their
#: full size: two photographs differ by their sensor noise alone on most pixels
SAME_PHOTOGRAPH_SHARE = 0.99
SAME_PHOTOGRAPH_LEVELS = 2


def check_two_photographs(img1: np.ndarray, img2: np.ndarray, name1, name2, why: str) -> None:
    """Refuse two images of a pair that are one photograph (a file copied over the other, or
    re-saved), before anything is fitted to them, saying ``why`` the stage needs two: floor6
    and floor7 (clicked pairs from a real pair of views would give a floor homography that
    moves the view, and the difference would read the floor itself as objects), or the
    mosaic's two shots (a "panorama" of one photograph). (Two shots of floor6 and floor7 from
    one position are :func:`pipeline.stages.objects.check_two_positions`'.)"""
    import cv2

    from pipeline.errors import InputFileError
    from pipeline.vision.detection import channel_max

    if img1.shape != img2.shape:
        return
    diff = cv2.absdiff(img1, img2)
    largest = channel_max(diff) if diff.ndim == 3 else diff
    share = float(np.count_nonzero(largest <= SAME_PHOTOGRAPH_LEVELS)) / largest.size
    if share >= SAME_PHOTOGRAPH_SHARE:
        raise InputFileError(
            f"{name2} is the same photograph as {name1}: {100 * share:.1f}% of their pixels differ by at most "
            f"{SAME_PHOTOGRAPH_LEVELS} levels without any warp; {why}"
        )


def load_image_to_plane(path: Path, columns: tuple[str, ...], shape, cfg, plane: str):
    """Rows of image ``x, y`` and plane coordinates (the last two ``columns``), both validated."""
    table = io.read_csv_table(path, columns)
    check_point_set(
        table[:, :2],
        source=str(path),
        what="image",
        image_shape=shape,
        collinearity_tol=cfg.collinearity_tol,
        outside_tolerance_px=cfg.outside_tolerance_px,
    )
    check_point_set(table[:, 2:], source=str(path), what=plane, collinearity_tol=cfg.collinearity_tol)
    check_floor_handedness(path, table[:, :2], table[:, 2:], columns[-2:])
    return table[:, :2].copy(), table[:, 2:].copy()


def check_floor_handedness(path: Path, xy: np.ndarray, floor: np.ndarray, columns: tuple[str, ...]) -> None:
    """Refuse floor coordinates that are mirrored as the camera sees them.

    The world has ``z`` up (README, Conventions), so the floor is seen from above: there ``+Y``
    is ``+X`` turned a quarter turn counter-clockwise. A camera looking down on it sees that
    turn clockwise in the image, whose ``y`` runs down: a perspective view of the floor, in
    front of the camera, reverses the orientation of every triangle of floor points. Swapping
    the two floor columns, or negating one, mirrors the floor, and the triangles keep theirs.
    Everything fitted from such a frame would come out mirrored too: the top view, the world
    map, and the heights above a floor whose ``z`` points down.

    The triangles of the points vote, each by the product of its signed areas in the image and
    on the floor, so that the large ones decide: clicks a few pixels off can only turn
    triangles of a few pixels, near the horizon or of points almost on one line. No fit is
    needed, so a fit that noise near the horizon makes poor cannot turn the answer. The file is
    refused where the mirrored triangles outweigh the others three times over, not on a near
    tie (points all in a band a few pixels high by the horizon, where clicks decide nothing).
    """
    from itertools import combinations

    from pipeline.errors import InputFileError

    xy, floor = np.asarray(xy, float), np.asarray(floor, float)
    keep = np.linspace(0, len(xy) - 1, min(len(xy), 40)).round().astype(int)  # 9880 triangles at most
    tri = np.array(list(combinations(np.unique(keep), 3)))
    if not len(tri):
        return

    def areas(p):
        a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    votes = areas(xy) * areas(floor)
    if votes[votes > 0].sum() > -3.0 * votes[votes < 0].sum():  # clearly mirrored, not a near tie of noise
        a, b = columns
        raise InputFileError(
            f"{path}: the {a}, {b} coordinates are mirrored as the image shows the floor: seen from above, +{b} must be "
            f"+{a} turned a quarter turn counter-clockwise (the world has z up, README: Conventions), which a camera "
            f"looking down shows as clockwise; in this image it is counter-clockwise. Are the {a} and {b} columns swapped, "
            f"or one of them negated? Swap them (or negate one) and run again. (A photograph that is itself mirrored, as "
            "a front camera's can be, is refused too: no camera takes one; turn it back)"
        )


def load_tile_corners(path: Path, shape, cfg) -> tuple[np.ndarray, np.ndarray]:
    """``x,y,i,j`` rows of clicked tile corners: pixels ``(N, 2)`` and integer indices ``(N, 2)``."""
    xy, ij = load_image_to_plane(path, TILE_COLUMNS, shape, cfg, "tile-index")
    off = np.abs(ij - np.round(ij)) > 1e-9
    if np.any(off):
        bad = int(np.argmax(np.any(off, axis=1)))
        raise ValueError(f"{path}: line {bad + 2}: tile-corner indices i, j must be integers, got {ij[bad].tolist()}")
    return xy, np.round(ij).astype(int)


def same_position(floor6_path, img6, ext_path, max_px_640: float, key: str) -> float | None:
    """The RMS distance (px) of the homography between floor6 and check_ext (SIFT matches of
    their floor) from the identity; refused above ``max_px_640`` (the setting ``key``, stated
    at 640 px wide and grown with floor6's width), ``None`` (logged) where the views share too
    little texture to tell. check_ext's board places floor6's camera (the heights) or floor6's
    floor (objects.world: board) only if both were taken from one camera position."""
    from pipeline.common.camera import px_scale
    from pipeline.errors import DegenerateGeometryError, InputFileError
    from pipeline.vision.detection import score_floor_homography
    from pipeline.vision.matching import MatchingError, match_plane

    ext = io.read_image(ext_path)
    if ext.shape != img6.shape:
        raise InputFileError(f"{ext_path}: {ext.shape[1]} x {ext.shape[0]} px, but {floor6_path.name} is {img6.shape[1]} x {img6.shape[0]} px")
    # one of the two blurred (out of focus, shaken) shifts SIFT's keypoints and thins its
    # matches: floor6 blurred by 2 px put the default world's floor 1.1 px from check_ext's, by
    # 3 px no homography was found. Two views from one position line up pixel for pixel, so the
    # sharper is blurred to match the other first (0.07-0.12 px for floor6 blurred by 1-4 px)
    from pipeline.vision.alignment import fit_sharpness

    whole = np.ones(img6.shape[:2], bool)
    match = fit_sharpness(img6, ext, whole, max_sigma_px=6.0 * px_scale(img6.shape[1]), cap=30.0)
    a6, a_ext = match.apply(img6, ext, whole)
    if match.blurred is not None:
        log.info("%s matched to %s's sharpness for the position check: %s blurred by a Gaussian of %.2f px (its own pixels)", ext_path.name,
                 floor6_path.name, floor6_path.name if match.blurred == "reference" else ext_path.name, match.sigma_px)  # fmt: skip
    try:
        H, _ = match_plane(a6, a_ext, detector="sift", ratio=0.8, contrast_threshold=0.01, max_pixels=1_000_000,
                           method="usac_magsac", threshold_px=1.5, min_matches=30, min_inliers=20, section=None)  # fmt: skip
    except (MatchingError, DegenerateGeometryError) as e:
        log.warning(
            "whether %s was taken from %s's position could not be checked (%s): if the camera moved between them, "
            "the board places neither floor6's camera nor its floor", ext_path.name, floor6_path.name, e,
        )  # fmt: skip
        return None
    shift = score_floor_homography(H, np.eye(3), img6.shape)
    max_px = max_px_640 * px_scale(img6.shape[1])
    if shift > max_px:
        raise DegenerateGeometryError(
            f"{ext_path}: the floor is {shift:.1f} px (RMS) away from where {floor6_path.name} shows it, more than "
            f"{key} = {max_px:g}: check_ext was not taken from floor6's camera position, so its "
            "board does not place floor6's camera or floor (the robot moved, or the camera was turned)"
        )
    log.info("%s taken from %s's position: the floor within %.2f px", ext_path.name, floor6_path.name, shift)
    return shift


#: a clicked point further than this many times the RMS limit off the homography of all the
#: clicks is a mis-click, however many right ones dilute its share of the RMS (its own
#: residual, which the fit pulls toward it, and not its distance from the homography of the
#: others, which grows wherever that one extrapolates: a near tile corner among far ones)
STRAY_FACTOR = 4.0


def refuse_loose_clicks(pts1, pts2, residuals_px, width: int, max_rms: float, key: str, source, noun: str, describe) -> None:
    """Refuse clicks (``pts1`` -> ``pts2``, the second in px of an image ``width`` px wide)
    whose homography leaves ``residuals_px``: where they are further off than ``max_rms`` px at
    640 wide (the setting ``key``; :func:`~pipeline.vision.geometry.click_error_px`), or where
    the one without which the others agree best (the deletion diagnostic
    :func:`~pipeline.vision.geometry.most_discordant`) is more than :data:`STRAY_FACTOR` times
    that off their homography. ``describe(k)`` names click ``k`` for the message (``noun``:
    what the clicks are)."""
    from pipeline.common.camera import px_scale
    from pipeline.errors import InputFileError
    from pipeline.vision.geometry import click_error_px, most_discordant

    scale = px_scale(width)
    unit = "px" if scale == 1.0 else f"px at 640 wide ({width} px: x {scale:.2f})"
    error = click_error_px(residuals_px)
    worst = most_discordant(pts1, pts2)
    loose = error is not None and error / scale > max_rms
    residuals = np.asarray(residuals_px, np.float64)
    stray = worst is not None and residuals[worst[0]] / scale > STRAY_FACTOR * max_rms
    if not (loose or stray):
        return
    n = len(pts1)
    if loose:
        text = (f"the clicked {noun} are {error / scale:.2f} {unit} off (the RMS their homography leaves, for its 8 "
                f"parameters), more than {key} = {max_rms:g}")  # fmt: skip
        if worst is not None:
            text += f"; without {describe(worst[0])} the other {n - 1} agree to {worst[1] / scale:.2f} {unit} RMS"
    else:
        k, others, _ = worst
        text = (f"{describe(k)} is {residuals[k] / scale:.1f} {unit} off the homography of all {n} (without it the other "
                f"{n - 1} agree to {others / scale:.2f} {unit} RMS), more than {STRAY_FACTOR:g} x {key} = "
                f"{STRAY_FACTOR * max_rms:g}")  # fmt: skip
    raise InputFileError(f"{source}: {text}")
