"""Stage: objects that stick out of the floor, and the robot's world map (seed 000 §3).

Deliverables: ``floor6_to_7.jpg`` and ``floor7_to_6.jpg`` (each view warped into the other by
the floor homography), ``diffImage.jpg`` (§3.1, in floor6's frame), ``binaryDiffImage.jpg``
(§3.2), ``worldmap.jpg`` (§3.3: floor6 with one label per object: its centroid's and its
ground-contact point's world positions), ``sec3_3.mat`` (``imgpts``, ``worldpts``, ``H``,
``stats``, one column per object), ``topdown_map.jpg`` (the objects on the floor's tiles in
world metres) and ``parallax.png`` (§2.1.1: where the floor homography fails on the solids, and
by how many pixels; shown in sec2_1.pdf).
"""

from __future__ import annotations

import logging
from typing import Literal

from pydantic import Field, field_validator

from pipeline import layout
from pipeline.config import JpegQuality, MaxOutputPixels, Section
from pipeline.stages.correspondences import CorrespondencesConfig, clicked_file
from pipeline.workflow.declare import (
    Input,
    Memory,
    Stage,
    Work,
    deliverable,
    inputs_from,
    metrics,
    recording,
    scene_file,
    truth,
    work,
)

log = logging.getLogger("pipeline")

class ObjectsConfig(Section):
    """Non-planar object detection and the world map (seed 000 §3)."""

    refine: bool = True
    #: misalignment (px) the difference forgives before clean-up (0 = the plain difference);
    #: a homography from a dozen clicks is off by a pixel or two
    align_tolerance_px: int = Field(1, ge=0, le=10)
    #: difference (8-bit, largest channel) above which a pixel is "not floor"
    threshold: float = Field(30.0, gt=0.0, lt=255.0)
    #: median filter aperture (odd; 1 = off) against sensor and JPEG noise
    median_ksize: int = Field(3, ge=1, le=31)

    @field_validator("median_ksize")
    @classmethod
    def _odd(cls, k: int) -> int:
        if k % 2 == 0:
            raise ValueError(f"must be odd (a median filter needs a centre pixel), got {k}")
        return k

    #: opening radius: removes residue thinner than about 2 r + 1 px
    open_radius: int = Field(1, ge=0, le=50)
    #: closing radius: joins the pieces of one object
    close_radius: int = Field(9, ge=0, le=100)
    #: regions smaller than this are noise
    min_area_px: int = Field(150, ge=1, le=10**7)
    #: cleared band along the edge of the overlap, where interpolation mixes in the outside
    border_px: int = Field(4, ge=0, le=100)
    #: rows above the bottom of a blob averaged for its ground-contact point
    contact_band_px: int = Field(2, ge=0, le=50)
    #: ``colour``: the contact point is the lowest point of the blob grown by the pixels of
    #: floor6 whose colour is not the floor's (where an object meets the floor both views see
    #: the object, so the difference, and the blob, stops short of the base);
    #: ``blob_bottom``: the lowest point of the blob itself
    contact_method: Literal["colour", "blob_bottom"] = "colour"
    #: chroma distance (CIELAB a*b*) from the floor's median chroma that counts as object
    #: colour; at least four robust spreads of the floor's own chroma are always required
    contact_colour_tol: float = Field(6.0, gt=0.0, le=100.0)
    #: how far (px) an object's colour region may reach beyond its blob's box (the base the
    #: difference misses is a few rows to tens of rows below the blob at 640 x 480)
    contact_max_extend_px: int = Field(40, ge=0, le=1000)
    #: object-coloured pixels a blob needs to have a colour of its own (fewer: the object has
    #: the floor's colour and keeps its blob, or the blob is a ghost); 20 px is a 4 x 5 patch,
    #: above JPEG speckle
    min_seed_px: int = Field(20, ge=1, le=10**6)
    #: chroma (CIELAB |a*b*|) below which a pixel's hue is too noisy to say which object it is
    #: (sensor noise of 2 units in a* and b* turns a hue by up to ~8 degrees at 15)
    min_chroma: float = Field(15.0, ge=0.0, le=150.0)
    #: hue (degrees) around a blob's colour that grows its region into the connected
    #: object-coloured pixels (the parts of the object the difference misses): one object's
    #: lit and shaded parts were measured at most 8.6 degrees apart (README "One entry per object")
    hue_tol_deg: float = Field(15.0, gt=0.0, le=90.0)
    #: a blob without object colour whose band-passed grey correlates with floor7's (warped in
    #: by the floor homography) at least this much is the floor under another light, a shadow
    #: or a change of light between the shots: what still differs once the light's change is
    #: taken out (by more than half ``threshold``, over ``min_area_px``) is an object under it,
    #: and the rest is dropped. A person's soft shadow in floor6, a lighter one in floor7 and a
    #: light gradient over floor7 gave 0.93-0.96; the default world's objects 0.17-0.42; other
    #: shadows, beside objects, 0.69-0.84, which stay objects
    shadow_texture_ncc: float = Field(0.85, gt=0.0, le=1.0)
    #: colour parts of blobs whose hues are within this and whose regions touch are one object;
    #: different objects that touch in the image were measured 50 degrees apart or more
    merge_hue_deg: float = Field(15.0, gt=0.0, le=90.0)
    #: "touch": the regions come within this many pixels of each other
    merge_gap_px: int = Field(3, ge=0, le=100)
    #: larger views are shrunk to this width for the clean-up, the blobs and the colour regions;
    #: the warps, the difference and every position stay at the photographs' own size. Every
    #: pixel size above (``*_px``, ``open_radius``, ``close_radius``, ``median_ksize``) is
    #: stated for a 640-pixel-wide view and grows with the working width (a 1024-px view
    #: takes them 1.6 times, areas 2.56 times); narrower views are enlarged to 640 for them
    #: (bilinear), so that a size covers the same part of the scene in every view
    max_width_px: int = Field(1280, ge=640, le=20000)
    #: spacing (m) of the samples on a solid's true surface for the parallax figure (truth only)
    parallax_step_m: float = Field(0.005, gt=0.0, le=0.1)
    #: the two views must overlap on at least this fraction of floor6 under the homography
    min_overlap_fraction: float = Field(0.05, gt=0.0, le=1.0)
    #: clicked floor6 -> floor7 pairs further off than this (px at 640 wide: the RMS their
    #: homography leaves, times sqrt(2n / (2n - 8)) for its 8 parameters) are too loose for the
    #: difference of the views: the homography is then refined by the views' own features
    #: (correspondences.auto's detector and thresholds), matched near where the clicks put the
    #: floor, and the pairs are refused where that fails. The default world's 12 clicks: as
    #: rendered 1.0 px; moved by 1 px of noise, 1.7-2.3 px, and its 5 objects found; by 2 px,
    #: 3.5-4.4 px and 7 objects in one of three; by 3 px, 5.3-6.5 px and 7 or 8 in two of three.
    #: Refined, the homography is about 0.5 px from the true one in all six (README "Loose clicks")
    max_click_rms_px: float = Field(2.5, gt=0.0, le=100.0)
    #: floor7 must be taken from another position than floor6: the floor homography must move
    #: some corner of the view by at least this (at 640 wide); less is one position (no parallax)
    min_view_shift_px: float = Field(2.0, ge=0.0, le=1000.0)
    #: match floor7's exposure to floor6's before the difference: each channel's gain and
    #: black level, fitted on the floor they share (objects and ghosts left out). A phone's
    #: automatic exposure and white balance change a whole floor by 10-30 % between two shots,
    #: which the threshold would read as one object or as many
    match_exposure: bool = True
    #: refuse a pair one of which is more than this many times as bright as the other on
    #: their common floor (a channel's gain, either way): the light or the exposure changed
    max_exposure_ratio: float = Field(2.0, ge=1.0, le=10.0)
    #: refuse a pair where more than this share of their common floor is clipped (black or
    #: white) in one view and not the other: an over-exposed photograph's lost floor reads as
    #: objects (floor7 at 1.3 times the default world's brightness clips 10 % and builds; at
    #: 1.4 times, 45 %, and it found a sixth object)
    max_clipped_fraction: float = Field(0.2, ge=0.0, le=1.0)
    #: a noisy view's chroma (CIELAB a*, b*) is smoothed by a Gaussian of this (px at 640 wide;
    #: 0: never) before the object colours are read: a sensor's noise is strongest there ...
    chroma_smooth_px: float = Field(1.0, ge=0.0, le=20.0)
    #: ... "noisy": the floor's own chroma spreads by more than this (CIELAB units; a clean
    #: photograph's: 1.5-3.3, with noise of 4 levels 5.4, of 8 levels 10; README "Noisy photographs")
    chroma_noisy_spread: float = Field(4.5, ge=0.0, le=100.0)
    #: blur the sharper of floor6 and floor7 (warped) to the other's sharpness before the
    #: difference: a Gaussian, fitted on the floor they share. A photograph out of focus or
    #: shaken spreads every edge of the floor, which the difference with a sharp view reads as
    #: objects (the default world's floor7 blurred by 1.5 px: 6 objects for 5; by 3 px: 9)
    match_sharpness: bool = True
    #: refuse a pair whose sharpness match needs a blur wider than this (px at 640 wide): the
    #: small objects' differences are blurred away (README "Blurred photographs")
    max_blur_px: float = Field(4.0, ge=0.5, le=50.0)
    #: the world frame of §3.3. ``clicks``: the tile frame of correspondences/floor6_world.csv
    #: (clicked floor points and their world coordinates); ``board``: the frame of the board
    #: lying on the floor in check_ext.jpg, taken from floor6's camera position, found by its
    #: corners (the board of the calibration section: metres along its X and Y from corner 1),
    #: so no file is clicked
    world: Literal["clicks", "board"] = "clicks"
    #: with ``world: board``, take the floor's perspective from floor6's own tile lattice
    #: (``correspondences.lattice``) and only the frame (a similarity) from the board, where a
    #: lattice is found: the board covers a small patch near the camera, and its homography
    #: extrapolated across floor6 errs by 2.0 cm RMS (8.9 cm at worst) on the default world,
    #: the lattice's by 0.3 cm (1.0 cm). Without a lattice, the board's corners alone
    board_lattice: bool = True
    #: the similarity must put the board's corners within this RMS (m) of their board positions
    #: (the default world: 0.3 mm); farther, the lattice is not the floor the board lies on
    board_lattice_tol_m: float = Field(0.005, gt=0.0, le=1.0)
    #: with ``world: board`` and a tile lattice, the tiles' size measured by the board's squares
    #: (``calibration.square_mm``) must be the scene's ``tile_size_m`` within this fraction
    #: (the default world: 0.03 %), where the scene gives one (a rendered scene, or a folder
    #: scene's entry): farther, one of the two is wrong
    tile_scale_tol: float = Field(0.03, gt=0.0, le=1.0)
    #: with ``world: board``, check_ext must show the floor where floor6 does, within this RMS
    #: (px at 640 wide), as for the heights (heights.max_position_shift_px): else its board does
    #: not lie where floor6 sees the floor
    max_position_shift_px: float = Field(1.5, gt=0.0, le=100.0)
    #: floor6 may be turned from upright by at most this (degrees; read from the floor's horizon
    #: in the world frame's homography): an object's contact, and the heights stage's base, are
    #: its lowest image rows, which are the floor nearest the camera only in an upright view
    max_roll_deg: float = Field(30.0, gt=0.0, le=180.0)

    def detection_settings(self) -> dict:
        """The keyword arguments of :func:`pipeline.vision.detection.detect_objects`."""
        return self.model_dump(exclude={"refine", "max_output_pixels", "jpeg_quality", "parallax_step_m", "world",
                                        "board_lattice", "board_lattice_tol_m", "tile_scale_tol",
                                        "max_position_shift_px", "max_roll_deg", "min_view_shift_px", "max_click_rms_px"})  # fmt: skip
    max_output_pixels: MaxOutputPixels = 40_000_000
    jpeg_quality: JpegQuality = 95



#: the calibration settings that describe the board (objects.world: board finds it with them)
BOARD_KEYS = ("squares_x", "squares_y", "square_mm", "winx", "winy", "detector", "corner_order", "max_width_px")


def _world_is(kind: str):
    return lambda ctx: ctx.section("objects").world == kind


def _when(cond, name: str):
    return lambda ctx: [ctx.scene_path(name)] if cond(ctx) else []


def _board_params(ctx) -> dict:
    """The board's description from the calibration section, for objects.world: board only (so
    that other calibration settings do not rerun this stage), and the tiles' size to check the
    board's squares against: a rendered scene's, or a folder scene's where its entry gives
    ``tile_size_m`` (the default 0.31 m is no evidence of the user's tiles)."""
    if not _world_is("board")(ctx):
        return {}
    cal = ctx.section("calibration").model_dump(mode="json")
    given = ctx.synthetic or "tile_size_m" in ctx.scene.model_fields_set
    return {"board": {k: cal[k] for k in BOARD_KEYS}, "check_tile_size_m": ctx.scene.tile_size_m if given else None}


def _shown(name: str):
    return deliverable(name, caption="objects.rst", section="000 §3 objects")


STAGE = Stage(
    name="objects",
    run="pipeline.stages.objects:run",
    config={"objects": ObjectsConfig, "correspondences": CorrespondencesConfig},
    # the tile grid of the top-down map; with world: board, the size the board's squares measure
    # the tiles at must be this one
    scene_fields=("tile_size_m",),
    inputs={
        "floor6": scene_file(layout.FLOOR6),
        "floor7": scene_file(layout.FLOOR7),
        "pairs": clicked_file("floor6_floor7", layout.FLOOR6_FLOOR7),
        "world": inputs_from(
            _when(_world_is("clicks"), layout.FLOOR6_WORLD_CSV), many=False, scene=True, instead="objects.world: board"
        ),
        "board": inputs_from(_when(_world_is("board"), layout.CHECK_EXT), many=False, scene=True),
        "truth": truth(layout.TRUTH_FLOORE),
        # where the board gives the frame, the rendered board's pose scores it against the truth
        "truth_board": Input(_when(lambda ctx: ctx.synthetic and _world_is("board")(ctx), layout.TRUTH_CALIBRATION), optional=True),
        "masks": truth(layout.TRUTH_MASKS),
    },
    outputs={
        "warp_6_to_7": _shown("floor6_to_7.jpg"),
        "warp_7_to_6": _shown("floor7_to_6.jpg"),
        "diff": _shown("diffImage.jpg"),
        "binary": _shown("binaryDiffImage.jpg"),
        "worldmap": _shown("worldmap.jpg"),
        "topdown": deliverable("topdown_map.jpg", caption="objects_topdown.rst", section="000 §3 objects"),
        "parallax": deliverable("parallax.png", caption="objects_parallax.rst", section="000 §2.1"),
        "mat": deliverable("sec3_3.mat"),
        "labels": work("floor6_blobs.png"),
        # the floor points the floor homography was fitted from (clicked, or the automatic inliers)
        "floor_pairs": work("floor6_floor7_pairs.csv"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(400, 110),
    work=Work(1.0, 0.65),  # 1.0-1.1 s at 0.3 MP, 7.7-9.3 s at 11 MP (benchmarks/README.md)
    params=_board_params,
)


def load_views(i, corr: CorrespondencesConfig):
    """floor6 and floor7 (one camera, one size), the clicked floor pairs (``None`` with
    ``correspondences.floor6_floor7: auto``) and the clicked world points (``None`` with
    ``objects.world: board``)."""
    from pipeline import io
    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import check_two_photographs, load_image_to_plane, load_pairs
    from pipeline.vision.correspondences import WORLD_COLUMNS

    img6, img7 = io.read_image(i.floor6), io.read_image(i.floor7)
    if img6.shape != img7.shape:
        raise InputFileError(
            f"{i.floor7}: size {img7.shape[1]} x {img7.shape[0]} differs from "
            f"{i.floor6.name}'s {img6.shape[1]} x {img6.shape[0]}; the two views must come from one camera"
        )
    check_colour(img6, i.floor6)
    check_colour(img7, i.floor7)
    check_two_photographs(
        img6, img7, i.floor6, i.floor7,
        "the objects stand out of the floor only between two views from two positions, so take floor7 from another place",
    )  # fmt: skip
    p6, p7 = load_pairs(i.pairs, img6, img7, corr) if i.pairs is not None else (None, None)
    world = load_image_to_plane(i.world, WORLD_COLUMNS, img6.shape, corr, "world") if i.world is not None else None
    return img6, img7, (p6, p7), world


def board_world_points(path, board: dict, shape):
    """objects.world: board. The inner corners of the board lying on the floor in ``path``
    (check_ext.jpg, from floor6's camera position, so of floor6's size), corner 1 first by the
    red marker, and their board coordinates in metres: the world points of the §3.3 fit.
    ``board`` holds the calibration section's :data:`BOARD_KEYS`."""
    import numpy as np

    from pipeline import io
    from pipeline.common.board import board_points
    from pipeline.errors import InputFileError
    from pipeline.vision.calibration import board_corners

    if board["corner_order"] != "marker":
        raise InputFileError(
            f"{path}: objects.world: board needs calibration.corner_order: marker (got {board['corner_order']!r}): "
            "without the red dot beside corner 1 the board's frame may be half-turned"
        )
    img = io.read_image(path)
    if img.shape[:2] != tuple(shape[:2]):
        raise InputFileError(
            f"{path}: {img.shape[1]} x {img.shape[0]} px, but floor6 is {shape[1]} x {shape[0]} px; objects.world: board "
            "needs check_ext taken by floor6's camera from floor6's position"
        )
    inner = (board["squares_x"] - 1, board["squares_y"] - 1)
    corners = board_corners(img, inner, (board["winx"], board["winy"]), board["detector"], marker_order=True, source=str(path),
                            max_width_px=board["max_width_px"])  # fmt: skip
    if corners is None:
        raise InputFileError(
            f"{path}: no board of {board['squares_x']} x {board['squares_y']} squares found (calibration.squares_x, "
            "squares_y); objects.world: board takes the world frame from it"
        )
    return corners, np.ascontiguousarray(board_points(inner, board["square_mm"] / 1000.0)[:, :2])


def world_from_board_truth(cal_truth: dict, truth: dict):
    """``T`` (3 x 3) taking board metres to the truth's world (tile) frame: where a rendered
    scene's board lies on its floor."""
    import numpy as np

    R = np.asarray(cal_truth["ext_board_R_floor_from_board"], dtype=np.float64)[:2, :2]
    shift = np.asarray(cal_truth["ext_board_origin_floor_m"][:2]) - np.asarray(truth["world_frame"]["origin_floor_m"])
    T = np.eye(3)
    T[:2, :2], T[:2, 2] = R, shift
    return T


def _board_on_lattice(img6, imgpts, worldpts, wfit, corr, tol_m: float, tile_size_m: float | None, scale_tol: float, source: str):
    """``(estimate, method)``: floor6 -> board frame as floor6's tile lattice followed by the
    similarity that puts the board's corners where the board says, where floor6 has a lattice
    and the similarity fits; otherwise the board corners' own fit (and why, logged). Refused
    where the tiles, measured by the board, are not ``tile_size_m`` within ``scale_tol``
    (``None``: the scene gives no tile size, nothing to check)."""
    from dataclasses import replace

    import numpy as np

    from pipeline.common.projective import apply_homography
    from pipeline.vision.geometry import transfer_errors
    from pipeline.vision.lattice import LatticeNotFoundError, find_tile_lattice, similarity_onto

    try:
        lat = find_tile_lattice(img6, corr.lattice.settings())
    except LatticeNotFoundError as e:
        log.info("floor6 has no tile lattice (%s): the world frame is the board corners' homography alone", e)
        return wfit, "board corners"
    S, res = similarity_onto(apply_homography(lat.H, imgpts), worldpts)
    if res > tol_m:
        log.info("floor6's tile lattice puts the board's corners %.4f m (RMS) off a similarity, more than objects.board_lattice_tol_m "
                 "= %g: the world frame is the board corners' homography alone", res, tol_m)  # fmt: skip
        return wfit, "board corners"
    H = S @ lat.H
    H = H / H[2, 2]
    tile = float(np.sqrt(abs(np.linalg.det(S[:2, :2]))))
    log.info("world frame: floor6's tile lattice (%d and %d lines) placed by the board's corners (RMS %.4f m); tiles of %.4f m",
             *lat.n_lines, res, tile)  # fmt: skip
    if tile_size_m is None:
        log.info("the scene gives no tile_size_m to check the board's squares (calibration.square_mm) against")
    else:
        check_tile_scale(tile, tile_size_m, scale_tol, source)
    return replace(wfit, H=H, residuals_px=transfer_errors(H, imgpts, worldpts), method="board+tile lattice"), "board + tile lattice"


#: the image's side nearest the camera, by the roll (sectors of 45 degrees from the bottom)
_SIDES = ("bottom", "bottom right", "right", "top right", "top", "top left", "left", "bottom left")


def check_upright(H_world_from_6, floor_xy, shape, max_roll_deg: float, floor6, world_source: str) -> float | None:
    """floor6's roll from upright (:func:`pipeline.vision.detection.floor_roll_deg`, from the
    world fit's homography and its floor points), logged; refused beyond ``max_roll_deg``."""
    from pipeline.errors import DegenerateGeometryError
    from pipeline.vision.detection import floor_roll_deg

    roll = floor_roll_deg(H_world_from_6, floor_xy, shape)
    if roll is None:
        log.info("%s looks almost straight down: no side of it is much nearer the camera", floor6.name)
        return None
    if abs(roll) > max_roll_deg:
        side = _SIDES[round((roll % 360.0) / 45.0) % 8]
        raise DegenerateGeometryError(
            f"{floor6}: the floor's horizon (from {world_source}) says this view is turned {roll:.0f} degrees from upright "
            f"(the floor nearest the camera is at the image's {side}), more than objects.max_roll_deg = {max_roll_deg:g}: "
            "an object's contact and base are taken at its lowest image rows, which is the floor nearest the camera only "
            "in an upright view; turn floor6 and floor7 upright (or keep the EXIF orientation the camera wrote)"
        )
    log.info("%s is turned %.1f degrees from upright (the floor's horizon)", floor6.name, roll)
    return roll


#: a view has colour where at least this share of its pixels (every fourth row and column)
#: have channels that differ by more than :data:`COLOUR_LEVELS`: a grey picture saved in three
#: channels (a phone's black-and-white filter) has none, JPEG's rounding included; the default
#: world's views 98 %, the Oxford pairs' photographs 57-94 %; a neutral grey floor with small
#: coloured objects keeps at least the objects' share
COLOUR_SHARE = 0.001
COLOUR_LEVELS = 8


def check_colour(img, path) -> None:
    """Refuse a view without colour: the objects are told from the floor, and from each other,
    by their colour (CIELAB chroma and hue, :mod:`pipeline.vision.detection`), which a grey
    picture in three equal channels does not have; its blobs would all be dropped as ghosts,
    with no object found and no error."""
    import numpy as np

    from pipeline.errors import InputFileError

    few = img[::4, ::4]
    spread = few.max(axis=2).astype(np.int16) - few.min(axis=2)
    share = float(np.count_nonzero(spread > COLOUR_LEVELS)) / spread.size
    if share < COLOUR_SHARE:
        raise InputFileError(
            f"{path}: a grey picture in colour channels: only {100 * share:.3g}% of its pixels have channels more than "
            f"{COLOUR_LEVELS} levels apart (a colour photograph: most); the objects are found by their colour, so use the "
            "camera's colour photograph (no black-and-white filter)"
        )


def check_two_positions(H_7_from_6, shape, min_shift_px: float, floor6, floor7) -> float:
    """Refuse floor6 and floor7 taken from one position: the objects stand out of the floor
    only where the two views see them from two places, and a floor homography that moves no
    corner of floor6 by more than ``min_shift_px`` (stated at 640 wide, grown with the width)
    says the camera did not move (the same photograph twice, or two shots from the tripod's
    one spot). The largest shift (px), logged."""
    import numpy as np

    from pipeline.common.camera import px_scale
    from pipeline.common.projective import apply_homography
    from pipeline.errors import InputFileError

    h, w = shape[:2]
    corners = np.array([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
    shift = float(np.max(np.linalg.norm(apply_homography(H_7_from_6, corners) - corners, axis=1)))
    limit = min_shift_px * px_scale(w)
    if shift < limit:
        raise InputFileError(
            f"{floor6} and {floor7} show the floor from one position: the floor homography moves no corner of the "
            f"view by more than {shift:.2f} px (objects.min_view_shift_px: {limit:.2f} px at this width); an object stands "
            "out of the floor only between views from two positions, so take floor7 from another place (a step aside)"
        )
    log.info("floor7 is not floor6's view again: the floor homography moves floor6's corners by up to %.0f px (a camera "
             "turned on the spot is told apart only by the heights stage, from the calibration)", shift)  # fmt: skip
    return shift


#: clicked world points (tile corners) whose nearest neighbours lie a median of more than this
#: (m) apart are in another unit than metres: a floor photograph shows a few metres, so
#: neighbouring clicked corners lie a few tiles apart (the default world's: 0.62 m; in
#: centimetres, 62)
MAX_NEIGHBOUR_M = 10.0


def check_world_units(worldpts, source: str) -> None:
    """Refuse clicked world points (``X, Y``, metres) whose nearest neighbours lie a median of
    more than :data:`MAX_NEIGHBOUR_M` apart: typed in centimetres or millimetres, they would
    scale the world map and ``sec3_3.mat`` a hundredfold."""
    import numpy as np

    from pipeline.errors import InputFileError

    p = np.asarray(worldpts, np.float64)
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    np.fill_diagonal(d, np.inf)
    gap = float(np.median(d.min(axis=1)))
    if gap > MAX_NEIGHBOUR_M:
        raise InputFileError(
            f"{source}: each point's nearest neighbour lies a median of {gap:g} away, more than {MAX_NEIGHBOUR_M:g} m "
            "across a photographed floor: X and Y are metres (are they centimetres or millimetres?)"
        )


def check_tile_scale(measured_m: float, tile_size_m: float, tol: float, source: str) -> None:
    """Refuse a board whose squares and the scene's tiles disagree in size: ``measured_m``, the
    tiles' size in the board's units (its squares of ``calibration.square_mm``), against the
    scene's ``tile_size_m``. Either may be the wrong one: ``square_mm`` scales every position
    and height of the board frame, ``tile_size_m`` the overhead view."""
    from pipeline.errors import DegenerateGeometryError

    off = measured_m / tile_size_m - 1.0
    if abs(off) > tol:
        raise DegenerateGeometryError(
            f"{source}: measured by the board's squares (calibration.square_mm), floor6's tiles are {measured_m:.4f} m, "
            f"but the scene's tile_size_m is {tile_size_m:g} m ({100 * off:+.1f} %, more than objects.tile_scale_tol = "
            f"{100 * tol:g} %): one of the two is wrong (a wrong square_mm scales every position and height, a wrong "
            "tile_size_m the overhead view); measure the board's squares and the tiles' pitch, and set both"
        )


def _fit(p1, p2, source, refine: bool):
    from pipeline.errors import DegenerateGeometryError
    from pipeline.vision.geometry import estimate_homography

    est = estimate_homography(p1, p2, refine=refine)
    if not est:
        raise DegenerateGeometryError(f"{source}: {est.reason}")
    return est


def _floor_homography(i, img6, img7, p6, p7, corr: CorrespondencesConfig, refine: bool, max_click_rms_px: float):
    """The floor homography floor6 -> floor7 from the clicks (refined by features where they
    are loose or, 4 pairs, their error cannot be told, :func:`_refined_clicks`; refused where
    they cannot be), or from automatic matches (the objects' features are outliers); and what
    it was fitted from."""
    from pipeline.common.camera import px_scale
    from pipeline.errors import InputFileError
    from pipeline.stages.correspondences import matched_pairs, with_aligned_homography
    from pipeline.vision.geometry import click_error_px

    if p6 is not None:
        est = _fit(p6, p7, str(i.pairs), refine)
        error = click_error_px(est.residuals_px)
        loose = None if error is None else error / px_scale(img6.shape[1])
        clicked = {"source": "manual", "clicks_error_px": loose, "points": (p6, p7)}
        if loose is not None and loose <= max_click_rms_px:
            return est, clicked
        found, fits_clicks, why = _refined_clicks(i, img6, img7, p6, p7, est, loose, corr, refine, max_click_rms_px)
        if found is not None:
            return found
        more = " (at least 5 pairs, so that their fit can tell)" if loose is None else ""
        advice = ", or set correspondences.floor6_floor7: auto" if fits_clicks is False else ""
        raise InputFileError(f"{_loose(i, loose, max_click_rms_px, img6.shape[1])}, and {why}; click the points again{more}, "
                             f"zoomed in, on tile corners{advice}")  # fmt: skip
    H, p6, p7, stats = matched_pairs(img6, img7, corr, "floor6 -> floor7")
    est = _fit(p6, p7, f"automatic matches of {i.floor6.name} and {i.floor7.name}", refine)
    if stats["photometric_refined"]:
        est = with_aligned_homography(est, H, p6, p7)
    return est, {**stats, "points": (p6, p7)}


def _loose(i, loose, max_rms: float, width: int) -> str:
    """The start of a refusal of clicks too loose for the difference (``loose``: their error,
    ``None`` for 4 pairs), in the pixels the limit is compared in."""
    from pipeline.common.camera import px_scale

    scale = px_scale(width)
    unit = "px" if scale == 1.0 else f"px at 640 wide ({width} px: x {scale:.2f})"
    if loose is None:
        return (f"{i.pairs}: 4 clicked floor pairs fit any homography exactly, so nothing tells how far off they are "
                f"(objects.max_click_rms_px = {max_rms:g} {unit})")  # fmt: skip
    return (f"{i.pairs}: the clicked floor points are {loose:.2f} {unit} off (the RMS their floor homography leaves, for "
            f"its 8 parameters; objects.max_click_rms_px = {max_rms:g}), too loose for the difference of the two views")  # fmt: skip


def _refined_clicks(i, img6, img7, p6, p7, clicked, loose, corr: CorrespondencesConfig, refine: bool, max_rms: float):
    """The floor homography of clicks too loose for the difference (``clicked``, their fit; their
    error ``loose``, :func:`~pipeline.vision.geometry.click_error_px` in px at 640 wide, over
    ``max_rms``; ``None`` for 4 pairs, taken as ``max_rms``), refined by the views' features matched near where the clicks
    put the floor (:func:`~pipeline.vision.matching.refine_near`, within 3 times that error, at
    least 3 times correspondences.auto's guided radius), and refitted on those floor matches.
    Kept where the clicks still fit it (an RMS at most 1.5 times their error, plus a pixel: the
    same floor). Not for views less than 640 px wide: at 320 the refined homography was still
    1.5-3.3 px off on the rendered floor, little better than the clicks. Returns ``(found,
    fits_clicks, why)``: ``found`` the estimate and its stats, or ``None`` with ``why`` saying
    why not; ``fits_clicks`` ``False`` where the features' floor leaves the clicks too far off
    (``None`` where there was none)."""
    from pipeline.common.camera import REFERENCE_WIDTH_PX, px_scale
    from pipeline.common.projective import rms
    from pipeline.vision.geometry import transfer_errors
    from pipeline.vision.matching import refine_near

    a, scale = corr.auto, px_scale(img6.shape[1])
    error = max_rms if loose is None else loose
    if img6.shape[1] < REFERENCE_WIDTH_PX:
        return None, None, (f"at {img6.shape[1]} px wide the views are too small to refine it by their features "
                            f"(measured from {REFERENCE_WIDTH_PX} px up)")  # fmt: skip
    found = refine_near(
        img6, img7, clicked.H, detector=a.detector, contrast_threshold=a.contrast_threshold, max_pixels=a.max_match_pixels,
        method=a.robust_method, threshold_px=a.threshold_px, min_inliers=a.min_inliers, section="correspondences.auto",
        radius_px=max(3.0 * error, 3.0 * a.guided_radius_px) * scale,
    )  # fmt: skip
    if found is None:
        return None, None, "no features matched near the clicks line the views up better (too few, or chance matches)"
    _, fit = found
    src, dst = fit.src[fit.inliers], fit.dst[fit.inliers]
    refined = _fit(src, dst, f"features matched near the clicks of {i.pairs}", refine)
    clicks_rms = rms(transfer_errors(refined.H, p6, p7)) / scale
    limit = 1.5 * error + 1.0
    if clicks_rms > limit:
        return None, False, (f"the homography of the features matched near the clicks fits the clicks with an RMS of "
                             f"{clicks_rms:.2f} px (at most {limit:.2f} for the same floor)")  # fmt: skip
    log.info("%s: the clicks are %s px off (objects.max_click_rms_px = %g): the floor homography refined by %d %s floor "
             "matches near theirs, which the clicks fit with an RMS of %.2f px", i.pairs,
             "an unknown number of" if loose is None else f"{loose:.2f}", max_rms, len(src), a.detector.upper(),
             clicks_rms)  # fmt: skip
    stats = {"source": "manual, refined by features", "clicks_error_px": loose, "detector": a.detector,
             "n_matches": len(fit.src), "n_inliers": int(fit.n_inliers), "clicks_rms_refined_px": clicks_rms}  # fmt: skip
    return (refined, {**stats, "points": (src, dst)}), True, ""


def _points_on_objects(pts, truth, masks) -> int:
    """How many of ``pts`` (floor6 pixels) fall on a solid object's true silhouette."""
    import numpy as np

    on = np.zeros(next(iter(masks.values())).shape, bool)
    for obj in truth["objects"]:
        if obj["solid"]:
            on |= masks[f"floor6/{obj['name']}"]
    p = np.clip(np.round(pts).astype(int), 0, [on.shape[1] - 1, on.shape[0] - 1])
    return int(on[p[:, 1], p[:, 0]].sum())


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.common import draw
    from pipeline.common.projective import rms
    from pipeline.vision.detection import (
        detect_objects,
        score_floor_homography,
        score_objects,
    )
    from pipeline.vision.object_figures import parallax_figure
    from pipeline.vision.world_map import draw_world_map

    cfg: ObjectsConfig = job.config["objects"]
    i, o = job.inputs, job.outputs
    img6, img7, (p6, p7), world = load_views(i, job.config["correspondences"])
    imgpts, worldpts = world if world is not None else board_world_points(i.board, job.params["board"], img6.shape)
    world_source = str(i.world) if world is not None else f"the board's corners in {i.board}"
    if world is not None:
        check_world_units(worldpts, world_source)
    if world is None:  # the board's frame is floor6's floor only if check_ext was taken from floor6's position
        from pipeline.stages._inputs import same_position

        same_position(i.floor6, img6, i.board, cfg.max_position_shift_px, "objects.max_position_shift_px")
    est, pairs_stats = _floor_homography(i, img6, img7, p6, p7, job.config["correspondences"], cfg.refine, cfg.max_click_rms_px)
    p6, p7 = pairs_stats.pop("points")
    log.info("floor homography floor6 -> floor7 from %d floor points, transfer RMS %.3f px", est.n_points, rms(est.residuals_px))
    check_two_positions(est.H, img6.shape, cfg.min_view_shift_px, i.floor6, i.floor7)
    wfit = _fit(imgpts, worldpts, world_source, cfg.refine)
    world_method = "clicks" if world is not None else "board corners"
    if world is None and cfg.board_lattice:
        wfit, world_method = _board_on_lattice(img6, imgpts, worldpts, wfit, job.config["correspondences"], cfg.board_lattice_tol_m,
                                               job.params["check_tile_size_m"], cfg.tile_scale_tol, str(i.board))  # fmt: skip
    log.info("world frame from %s (%s): %d points, residual RMS %.4f m", world_source, world_method, wfit.n_points, rms(wfit.residuals_px))
    check_upright(wfit.H, imgpts, img6.shape, cfg.max_roll_deg, i.floor6, world_source)
    det = detect_objects(img6, img7, est.H, wfit.H, **cfg.detection_settings())
    if det.exposure is not None:
        e = det.exposure
        log.info("floor7's exposure matched to floor6's: gain %s, offset %s (8-bit) per channel, fitting %.0f%% of %d floor pixels; "
                 "%.1f%% clipped in one view only", " ".join(f"{g:.3f}" for g in e.gain), " ".join(f"{b:+.1f}" for b in e.offset),
                 100 * e.agreement, e.samples, 100 * e.clipped)  # fmt: skip
    sharpness = None
    if det.sharpness is not None:
        from pipeline.common.camera import px_scale

        sh = det.sharpness
        blurred = {"reference": "floor6", "view": "floor7 (warped)", None: None}[sh.blurred]
        grow = px_scale(int(round(img6.shape[1] * det.work_scale)))
        at_640 = sh.scaled(1 / grow)
        sharpness = {"sharper_view_blurred": blurred, "sigma_px": at_640.sigma_px, "applied_major_px": at_640.sigma_major_px,
                     "applied_minor_px": at_640.sigma_minor_px, "applied_angle_deg": sh.angle_deg if sh.sigma_major_px is not None else None,
                     "floor_difference_before": sh.before, "floor_difference_after": sh.after}  # fmt: skip
        if blurred is None:
            log.info("sharpness: neither view blurred (no blur lowers the floor's difference, %.2f levels, by a tenth)", sh.before)
        else:
            log.info("sharpness matched (px at 640 wide): %s blurred by %s; the floor's difference %.2f -> %.2f levels",
                     blurred, at_640.describe(), sh.before, sh.after)  # fmt: skip
    log.info(
        "%d blobs after clean-up, %d ghosts dropped, %d dropped as the floor under another light (a shadow, or light "
        "changed between the shots), %d objects", len(det.raw_blobs), len(det.ghosts), len(det.lit), len(det.blobs),
    )  # fmt: skip

    truth = io.read_json(i.truth) if i.truth else None
    masks = io.read_masks(i.masks) if i.masks else None
    metrics = {
        "floor_pairs": pairs_stats,
        "n_points": est.n_points,
        "residual_rms_px": rms(est.residuals_px),
        "H_7_from_6": est.H,
        "overlap_pct": 100.0 * float(det.overlap.mean()),
        "exposure_gain": list(det.exposure.gain) if det.exposure else None,
        "exposure_offset": list(det.exposure.offset) if det.exposure else None,
        "exposure_agreement": det.exposure.agreement if det.exposure else None,
        "exposure_clipped": det.exposure.clipped if det.exposure else None,
        "sharpness": sharpness,
        "world_fit_residual_rms_m": rms(wfit.residuals_px),
        "world_fit_method": world_method,
        "n_blobs": len(det.raw_blobs),
        "n_ghost_blobs": len(det.ghosts),
        "n_floor_blobs_under_other_light": len(det.lit),
        "n_objects": len(det.blobs),
        "contact_method": cfg.contact_method,
        "objects_found": [
            {
                "centroid_px": b.centroid,
                "contact_px": b.contact,
                "area_px": b.area_px,
                "merged_blobs": len(det.groups[k]),
                "centroid_world_m": det.stats[2:, k].tolist(),
                "contact_world_m": det.contacts_world[k].tolist(),
            }
            for k, b in enumerate(det.blobs)
        ],
    }
    metrics["world_frame"] = cfg.world
    # the truth's world is the tile frame: a board-frame fit is scored through the board's true pose
    T_truth = world_from_board_truth(io.read_json(i.truth_board), truth) if truth is not None and i.truth_board else np.eye(3)
    if truth is not None:
        metrics.update(score_objects(det.blobs, det.labels, T_truth @ wfit.H, truth, masks))
        metrics["h_transfer_rms_px"] = score_floor_homography(est.H, np.asarray(truth["homographies"]["floor7_from_floor6"]), img6.shape)
        metrics["floor_pairs"]["on_objects"] = _points_on_objects(p6, truth, masks)
    samples, overlay, source = _parallax(img6, det, truth, masks, cfg)
    metrics["parallax"] = {
        "source": source,
        "objects": {s["name"]: {"max_px": float(np.max(s["parallax_px"])), "median_px": float(np.median(s["parallax_px"]))}
                    for s in samples if len(s["parallax_px"])},
    }  # fmt: skip
    worldmap = draw_world_map(img6, det.stats[:2].T, det.contacts, det.stats[2:].T, det.contacts_world, det.labels)
    if not det.blobs:
        worldmap = draw.caption(worldmap, "no objects detected")
    topdown = _topdown(img6, det, est.H, wfit.H, truth, float(job.scene_fields.get("tile_size_m", 0.31)), T_truth, cfg.world)

    q = cfg.jpeg_quality
    io.write_image(o.warp_6_to_7, det.warp_6_to_7, jpeg_quality=q)
    io.write_image(o.warp_7_to_6, det.warp_7_to_6, jpeg_quality=q)
    io.write_image(o.diff, det.diff, jpeg_quality=q)
    io.write_image(o.binary, (det.binary * 255).astype(np.uint8), jpeg_quality=q)
    io.write_image(o.worldmap, worldmap, jpeg_quality=q)
    io.write_image(o.topdown, topdown, jpeg_quality=q)
    io.write_image(o.parallax, parallax_figure(img6, samples, source=source, overlay=overlay))
    io.write_mat(o.mat, {"imgpts": imgpts, "worldpts": worldpts, "H": wfit.H, "stats": det.stats})
    io.write_labels(o.labels, det.labels)
    io.write_csv(o.floor_pairs, ("x1", "y1", "x2", "y2"), np.hstack([p6, p7]))
    io.write_json(o.metrics, metrics)
    _record(job, img6, img7, p6, p7, det, worldmap, truth, T_truth, cfg.world)


def _parallax(img6, det, truth, masks, cfg):
    """Per object, where floor6 sees it and its residual parallax after the floor homography:
    from the true cameras and surfaces where the scene has truth, otherwise the displacement
    measured between floor6 and floor7 warped into it, inside each object's region."""
    import numpy as np

    from pipeline.common.camera import PinholeCamera
    from pipeline.vision.detection import label_pixels, measured_displacement
    from pipeline.vision.plane_homography import solid_parallax

    if truth is not None:
        cam6, cam7 = (PinholeCamera.from_dict(truth["views"][v]) for v in ("floor6", "floor7"))
        H = np.asarray(truth["homographies"]["floor7_from_floor6"])
        samples = [
            {"name": o["name"], **solid_parallax(cam6, cam7, H, o["kind"], o["footprint_floor_m"], o["height_m"],
                                                 cfg.parallax_step_m, masks[f"floor6/{o['name']}"])}
            for o in truth["objects"] if o["solid"]
        ]  # fmt: skip
        return samples, None, "truth"
    mag = measured_displacement(img6, det.warp_7_to_6, det.overlap, max_width_px=cfg.max_width_px)
    overlay = np.where(det.labels > 0, mag, 0.0)
    samples = []
    for k, (rows, cols) in enumerate(label_pixels(det.labels, len(det.blobs))):
        samples.append({"name": f"object {k + 1}", "pixels": np.column_stack([cols, rows]).astype(float), "parallax_px": mag[rows, cols]})
    return samples, overlay, "measured"


def _topdown(img6, det, H_7_from_6, H_world_from_6, truth, tile_size_m, T_truth, world_kind):
    """The top-down map: the floor each view sees, the objects' base edges and contact points,
    and (rendered scenes) the true footprints and camera positions, moved from the truth's
    tile frame into the map's frame by ``T_truth^-1`` (the identity for the clicked frame). In
    the board's frame the tiles are not drawn: its axes need not follow them."""
    import numpy as np

    from pipeline.common.projective import apply_homography
    from pipeline.vision.detection import label_pixels
    from pipeline.vision.object_figures import topdown_map
    from pipeline.vision.world_map import front_edge, image_footprint

    H_world_from_7 = H_world_from_6 @ np.linalg.inv(H_7_from_6)
    views = {"floor6": image_footprint(H_world_from_6, img6.shape), "floor7": image_footprint(H_world_from_7, img6.shape)}
    objects = [
        {"contact": det.contacts_world[k], "centroid": det.stats[2:, k], "front_edge": front_edge((rows, cols), H_world_from_6, upsampled=1 / det.work_scale),
         "rgb": np.median(img6[rows, cols], axis=0)}
        for k, (rows, cols) in enumerate(label_pixels(det.labels, len(det.blobs)))
    ]  # fmt: skip
    cameras = footprints = None
    if truth is not None:
        to_map = np.linalg.inv(T_truth)
        origin = np.asarray(truth["world_frame"]["origin_floor_m"])
        cameras = {}
        for v in ("floor6", "floor7"):
            R, t = np.asarray(truth["views"][v]["R"]), np.asarray(truth["views"][v]["t"])
            cameras[f"{v} (truth)"] = apply_homography(to_map, [(-R.T @ t)[:2] - origin])[0]
        footprints = [(o["name"], *_footprint_in(o["kind"], o["footprint_world_m"], to_map)) for o in truth["objects"]]
        note = "Camera positions and dashed footprints: the rendered scene's truth."
    else:
        note = ("Camera positions are not known to this stage (the calibration runs after it); the shaded "
                "areas are the floor each view sees, from the floor homographies.")  # fmt: skip
    board = world_kind == "board"
    return topdown_map(
        objects, views, None if board else tile_size_m, cameras=cameras, truth_footprints=footprints, note=note,
        frame="board frame of check_ext.jpg" if board else "world frame of floor6_world.jpg",
    )  # fmt: skip


def _footprint_in(kind: str, fp, T):
    """A truth footprint (tile frame) in the frame ``T`` maps to: a circle stays a circle; a
    rectangle stays one where ``T`` keeps the axes, and is a polygon otherwise."""
    import numpy as np

    from pipeline.common.projective import apply_homography

    if kind == "cylinder":
        return kind, (*apply_homography(T, [fp[:2]])[0], fp[2])
    x0, x1, y0, y1 = fp
    corners = apply_homography(T, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    if np.allclose(T[:2, :2], np.eye(2)):
        return kind, (corners[:, 0].min(), corners[:, 0].max(), corners[:, 1].min(), corners[:, 1].max())
    return ("flat_polygon" if kind == "flat" else "polygon"), tuple(corners.ravel())


def _record(job, img6, img7, p6, p7, det, worldmap, truth, T_truth, world_kind) -> None:
    """The stage's recording. Its 3-D world map is in the truth's tile frame where the scene
    has truth (board-frame positions moved by ``T_truth``); a board frame without truth is
    drawn without the tile grid, whose lines it need not follow."""
    from pipeline import record
    from pipeline.common.projective import apply_homography
    from pipeline.vision.detection import channel_max

    stage = job.stage
    views = ["floor6", "floor7", "floor7_to_6", "diff", "binary", "worldmap"]
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, views)) as rec:
        record.log_image(rec, f"/{stage}/floor6/image", img6)
        record.log_points(rec, f"/{stage}/floor6/image/floor_points", p6)
        record.log_image(rec, f"/{stage}/floor7/image", img7)
        record.log_points(rec, f"/{stage}/floor7/image/floor_points", p7)
        record.log_image(rec, f"/{stage}/floor7_to_6/image", det.warp_7_to_6)
        record.log_heatmap(rec, f"/{stage}/diff/image", channel_max(det.diff))
        record.log_segmentation(rec, f"/{stage}/binary/image", det.labels)
        labels = [f"{k + 1}" for k in range(len(det.blobs))]
        record.log_points(rec, f"/{stage}/binary/image/centroids", det.stats[:2].T, labels=labels)
        record.log_points(rec, f"/{stage}/binary/image/contacts", det.contacts, color=record.COLORS["predicted"])
        record.log_image(rec, f"/{stage}/worldmap/image", worldmap)
        contacts, centroids = (apply_homography(T_truth, p) if len(p) else p for p in (det.contacts_world, det.stats[2:].T))
        tiles = truth is not None or world_kind != "board"
        record.log_world_map(rec, "/world/map", contacts, centroids, truth=truth, tiles=tiles)
