"""Configuration: one pydantic model per stage, and the canonical per-stage slices.

``config.yaml`` is validated as a whole by :class:`PipelineConfig` before any job runs. Each
Snakemake rule then receives only its own slice, as a canonical JSON string
(:func:`stage_params`): keys sorted, numbers in the model's types, defaults spelled out. So
re-ordering keys, writing ``3`` for ``3.0`` or spelling out a default changes no rule's params
and reruns nothing, while a real change reruns exactly the stages that read it.

Every model forbids unknown keys and is frozen; bounds and the reason for each default sit next
to the field.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from pipeline.errors import ConfigError


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
#: JPEG quality of a stage's images (OpenCV's IMWRITE_JPEG_QUALITY)
JpegQuality = Annotated[int, Field(ge=10, le=100)]
#: the largest output raster a stage may allocate (a guard against runaway canvases)
MaxOutputPixels = Annotated[int, Field(ge=1000, le=2_000_000_000)]


def _check_homography(H: Matrix3) -> Matrix3:
    arr = np.asarray(H, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError("must hold finite numbers only")
    if abs(np.linalg.det(arr)) < 1e-12 * np.linalg.norm(arr) ** 3:
        raise ValueError(f"is singular (det {np.linalg.det(arr):.3g}); a homography must be invertible")
    return H


# ---------------------------------------------------------------------------------------- scenes

SCENE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
SceneKind = Literal["floore", "worksheet"]


class SyntheticScene(_Model):
    """A scene rendered from the embedded world."""

    source: Literal["synthetic"]
    kind: SceneKind = "floore"
    #: seed of the renderer (textures, sensor noise, simulated clicks)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    #: side of a floor tile; the seed's floor has 0.31 m tiles
    tile_size_m: float = Field(0.31, gt=0.01, le=5.0)


class FolderScene(_Model):
    """A user's own folder in the scene-folder layout (see README, "Your own scene").
    ``kind: calibration`` is a folder of checkerboard photographs alone (intrinsics only);
    ``kind: panorama`` a folder holding one pair to mosaic."""

    source: Literal["folder"]
    kind: Literal["floore", "worksheet", "calibration", "panorama"] = "floore"
    path: Path
    tile_size_m: float = Field(0.31, gt=0.01, le=5.0)

    @field_validator("path")
    @classmethod
    def _path_is_dir(cls, p: Path) -> Path:
        if not p.exists():
            raise ValueError(f"folder {str(p)!r} does not exist")
        if not p.is_dir():
            raise ValueError(f"{str(p)!r} is a file; expected a scene folder")
        return p.resolve()


Scene = Annotated[Union[SyntheticScene, FolderScene], Field(discriminator="source")]


# ---------------------------------------------------------------------------------------- stages


class RenderConfig(_Model):
    """The embedded world's camera and sensor (synthetic scenes only)."""

    image_width: int = Field(640, ge=64, le=8192)
    image_height: int = Field(480, ge=48, le=8192)
    #: focal length for a 640-pixel-wide image (70 degrees horizontal field of view);
    #: scaled with ``image_width``
    focal_px: float = Field(460.0, gt=10.0, le=20000.0)
    #: samples per pixel per axis; 2 x 2 removes visible aliasing of the grout lines
    supersample: int = Field(2, ge=1, le=8)
    #: additive sensor noise, 8-bit digital numbers (a webcam in room light: 1 to 3)
    noise_sigma: float = Field(1.5, ge=0.0, le=50.0)
    #: relative brightness loss at the image corners
    vignetting: float = Field(0.10, ge=0.0, le=0.9)
    #: quality of the scene's JPEG photographs
    jpeg_quality: JpegQuality = 92
    #: Floor-E's lens distortion (OpenCV k1, k2, p1, p2, k3): a mild barrel, about 4 px at
    #: the image corners at 640 x 480
    distortion: tuple[float, float, float, float, float] = (-0.015, 0.003, 0.0004, -0.0003, 0.0)
    #: simulated manual clicks per correspondence file (more than the 4 of a minimal fit)
    n_clicks: int = Field(12, ge=4, le=200)
    #: click noise per coordinate, pixels (a careful person with cpselect: about 0.5 px)
    click_noise_px: float = Field(0.5, ge=0.0, le=20.0)
    #: clicked points keep at least this distance from the image border
    click_margin_px: float = Field(12.0, ge=0.0, le=200.0)


class CorrespondencesConfig(_Model):
    """Loading and validating the correspondence CSV files."""

    #: point sets whose smaller/larger principal spread is below this are refused as collinear
    collinearity_tol: float = Field(1e-3, gt=0.0, lt=1.0)
    #: refuse clicked points more than this many pixels outside their image
    outside_tolerance_px: float = Field(0.5, ge=0.0, le=1000.0)


class HomographyConfig(_Model):
    """Fit of ``floor2 -> floor3`` (seed §2.3)."""

    #: maximum-likelihood (gold standard) refinement after the normalised DLT
    refine: bool = True
    #: spacing of the floor2 pixel grid on which the fit is scored against the truth
    grid_step_px: int = Field(8, ge=1, le=256)
    collinearity_tol: float = Field(1e-3, gt=0.0, lt=1.0)
    jpeg_quality: JpegQuality = 95
    max_output_pixels: MaxOutputPixels = 40_000_000


class WarpsConfig(_Model):
    """The three demonstration warps of ``floor1.jpg`` (seed §2.2). The seed's matrices were
    lost in extraction; the defaults do what its text says of them."""

    #: stretches the image vertically by a factor of 2
    h1: Matrix3 = ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 1.0))
    #: shifts the image 120 px right and 60 px down
    h2: Matrix3 = ((1.0, 0.0, 120.0), (0.0, 1.0, 60.0), (0.0, 0.0, 1.0))
    #: an odd projective warp with a shift
    h3: Matrix3 = ((0.9, 0.25, 40.0), (-0.1, 1.1, 30.0), (0.0006, 0.0004, 1.0))
    #: output canvases larger than this are refused instead of exhausting memory
    max_output_pixels: MaxOutputPixels = 40_000_000
    #: also cover the input frame, so that a shift shows as a shift
    keep_frame: bool = True
    interpolation: Literal["nearest", "linear", "cubic"] = "linear"
    jpeg_quality: JpegQuality = 95

    @field_validator("h1", "h2", "h3")
    @classmethod
    def _invertible(cls, H: Matrix3) -> Matrix3:
        return _check_homography(H)


class OverheadConfig(_Model):
    """Top-down view of ``floor2.jpg`` from its square tiles (seed §2.3.1)."""

    #: resolution of the top view
    px_per_m: float = Field(400.0, gt=1.0, le=10000.0)
    #: floor margin shown around the clicked tile corners
    margin_m: float = Field(0.31, ge=0.0, le=20.0)
    refine: bool = True
    max_output_pixels: MaxOutputPixels = 40_000_000
    jpeg_quality: JpegQuality = 95


class ObjectsConfig(_Model):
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
    #: how far (px) below a blob's bottom the grown region may reach
    contact_max_extend_px: int = Field(40, ge=0, le=1000)
    #: the two views must overlap on at least this fraction of floor6 under the homography
    min_overlap_fraction: float = Field(0.05, gt=0.0, le=1.0)
    max_output_pixels: MaxOutputPixels = 40_000_000
    jpeg_quality: JpegQuality = 95


class MosaicConfig(_Model):
    """The two-image mosaic (seed 000 §2.4)."""

    #: the pair in the scene folder (the seed's left.jpg and right.jpg)
    left: str = "left.jpg"
    right: str = "right.jpg"
    #: ``manual``: correspondences/left_right.csv; ``auto``: SIFT matches (AutoStitch's way)
    correspondences: Literal["manual", "auto"] = "manual"
    blending: Literal["none", "feather", "multiband"] = "feather"
    #: ``homography``: a general plane-to-plane map (the seed's computeHomography);
    #: ``rotation``: a camera turned about its centre, H = K R K^-1 (4 parameters), for a
    #: panorama shot on the spot; not for a plane seen from two places
    model: Literal["homography", "rotation"] = "homography"
    #: match the right shot's exposure to the left's over the overlap (a gain in linear RGB)
    gain_compensation: bool = True
    #: Lowe's ratio test
    ratio: float = Field(0.8, gt=0.0, le=1.0)
    robust_method: Literal["usac_magsac", "ransac"] = "usac_magsac"
    ransac_threshold_px: float = Field(3.0, gt=0.0, le=100.0)
    min_matches: int = Field(20, ge=4, le=100000)
    min_inliers: int = Field(12, ge=4, le=100000)
    refine: bool = True
    multiband_bands: int = Field(5, ge=1, le=10)
    max_output_pixels: MaxOutputPixels = 40_000_000
    jpeg_quality: JpegQuality = 95


class CalibrationConfig(_Model):
    """Checkerboard calibration, extrinsics and projection (seed 000 §4)."""

    #: the calibration photographs in the scene folder (the seed's check1..check8)
    images_glob: str = "check[0-9]*.jpg"
    #: squares of the printed board (the seed's 5 x 7 squares of 30 mm)
    squares_x: int = Field(5, ge=3, le=100)
    squares_y: int = Field(7, ge=3, le=100)
    square_mm: float = Field(30.0, gt=0.0, le=10000.0)
    #: the toolbox's sub-pixel window half-size (seed: winx = winy = 5)
    winx: int = Field(5, ge=1, le=50)
    winy: int = Field(5, ge=1, le=50)
    #: ``sb``: OpenCV's sector-based detector (sub-pixel from the start); ``classic``: the
    #: quad-based one, several pixels off on small or strongly tilted boards
    detector: Literal["sb", "classic"] = "sb"
    distortion_model: Literal["none", "k1k2", "k1k2p1p2", "k1k2p1p2k3"] = "k1k2p1p2k3"
    #: corner order of the extrinsics view: ``marker``: corner 1 is the grid corner beside the
    #: board's red dot (needed when the pattern is symmetric under a half turn); ``opencv``:
    #: OpenCV's order as it comes
    corner_order: Literal["marker", "opencv"] = "marker"
    min_views: int = Field(3, ge=3, le=1000)
    #: the hummingbird (board frame, mm): hovering 0.36 m above the floor in front of the blue can
    hummingbird_mm: tuple[float, float, float] = (288.5, 341.5, 355.0)
    #: M must map the board origin onto the detected corner 1 within this distance
    origin_check_tol_px: float = Field(1.0, gt=0.0, le=100.0)

    @model_validator(mode="after")
    def _board_has_corners(self):
        if (self.squares_x - 1) * (self.squares_y - 1) < 4:
            raise ValueError("the board needs at least 2 x 2 inner corners")
        return self


class RenderWorksheetConfig(_Model):
    """The webcam photograph of the worksheet (synthetic worksheet scenes only). Its geometry is
    fixed by the seed's nine printed pixel / ruler pairs (a 1280 x 720 image)."""

    supersample: int = Field(2, ge=1, le=8)
    #: a laptop webcam is noisier than the robot's camera
    noise_sigma: float = Field(2.0, ge=0.0, le=50.0)
    vignetting: float = Field(0.15, ge=0.0, le=0.9)
    jpeg_quality: JpegQuality = 90


Color = Literal["red", "green", "blue"]
Point2 = tuple[float, float]


class TargetConfig(_Model):
    """A shape the arm is sent to: the detected shape of this colour and kind nearest to
    ``ruler_cm`` (the position measured on the printed sheet)."""

    name: str = Field(pattern=r"^[A-Za-z0-9_]+$")
    color: Color
    kind: Literal["circle", "rectangle"]
    ruler_cm: Point2


class ColorThresholds(_Model):
    """Chromaticity thresholds of the seed's ``getColor`` (it uses 0.45 for every colour)."""

    red: float = Field(0.45, gt=1 / 3, lt=1.0)
    green: float = Field(0.45, gt=1 / 3, lt=1.0)
    blue: float = Field(0.45, gt=1 / 3, lt=1.0)


SEED_TARGETS = (
    TargetConfig(name="red_rectangle", color="red", kind="rectangle", ruler_cm=(20.1, 15.6)),
    TargetConfig(name="green_rectangle", color="green", kind="rectangle", ruler_cm=(6.8, 14.6)),
    TargetConfig(name="red_circle", color="red", kind="circle", ruler_cm=(7.4, 19.0)),
)


class WorksheetConfig(_Model):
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
    #: regions smaller than this are noise, not shapes (a 1.6 cm circle covers ~1800 px)
    min_area_px: int = Field(150, ge=1, le=10**7)
    #: ``4 pi A / P^2`` at or above this is a circle (disc 1.0, square 0.785, 3 x 2 rectangle 0.75)
    circularity_min: float = Field(0.86, gt=0.0, le=1.0)
    #: image directions of the sheet's +x and +y axes (the seed's webcam: right and up)
    x_dir_px: Point2 = (1.0, 0.0)
    y_dir_px: Point2 = (0.0, -1.0)
    #: a reference circle further than this from the fitted homography stops the stage
    max_reference_residual_cm: float = Field(0.6, gt=0.0, le=10.0)
    #: a target's detected shape must lie within this of its ruler position
    max_target_offset_cm: float = Field(2.0, gt=0.0, le=50.0)
    targets: tuple[TargetConfig, ...] = SEED_TARGETS
    jpeg_quality: JpegQuality = 95

    @field_validator("targets")
    @classmethod
    def _unique_names(cls, targets):
        names = [t.name for t in targets]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"target names must be unique; repeated: {sorted(dup)}")
        return targets


class ArmConfig(_Model):
    """The two-link arm of seed 001 (lengths in cm, its unit)."""

    L1_cm: float = Field(15.0, gt=0.0, le=1000.0)
    L2_cm: float = Field(15.0, gt=0.0, le=1000.0)
    #: ``plus``: sin(theta2) >= 0, the seed's formula; ``minus``: the other elbow
    elbow: Literal["plus", "minus"] = "plus"
    #: targets this close to the rim of the reachable annulus are refused (elbow singularity)
    rim_tol_cm: float = Field(1e-3, ge=0.0, le=10.0)


class GainsConfig(_Model):
    """PD gains per joint (current per radian, current per radian per second)."""

    Kp: tuple[float, float] = Field((80.0, 80.0))
    Kd: tuple[float, float] = Field((5.0, 5.0))

    @field_validator("Kp")
    @classmethod
    def _kp_positive(cls, v):
        if any(not (k > 0) for k in v):
            raise ValueError(
                f"Kp must be > 0 on both joints (a zero or negative gain does not stabilise), got {list(v)}"
            )
        return v

    @field_validator("Kd")
    @classmethod
    def _kd_nonnegative(cls, v):
        if any(not (k >= 0) for k in v):
            raise ValueError(f"Kd must be >= 0 on both joints (negative damping is unstable), got {list(v)}")
        return v


class ControlConfig(_Model):
    """Arm dynamics and independent-joint PD control (seed 001, part 7)."""

    #: ``seed``: its numbers (cm with g = 9.8), reproducing what it reports; ``si``: metres, g = 9.81
    units: Literal["seed", "si"] = "seed"
    M1_kg: float = Field(1.0, gt=0.0, le=1e4)
    M2_kg: float = Field(0.5, gt=0.0, le=1e4)
    #: motor rotor inertia, friction and torque constant, gear ratio (the seed's values)
    Jm: float = Field(0.01, gt=0.0, le=1e4)
    cm: float = Field(0.1, ge=0.0, le=1e4)
    kt: float = Field(10.0, gt=0.0, le=1e4)
    N: float = Field(1.0, gt=0.0, le=1e4)
    #: the seed's gains before tuning
    untuned: GainsConfig = GainsConfig()
    #: design specs on the linear joint loop; 0 % overshoot gives critical damping, which leaves
    #: room for the coupling between the joints in the nonlinear arm
    design_overshoot_pct: float = Field(0.0, ge=0.0, lt=100.0)
    design_settling_time_s: float = Field(0.5, gt=0.0, le=100.0)
    gravity_compensation: bool = True
    #: motor current limit of the designed loops (None: unlimited)
    current_limit_A: float | None = Field(None, gt=0.0)
    #: the seed's case: from q = (0, 0) to (xd, yd)
    seed_target_cm: Point2 = (10.0, 20.0)
    start_q_deg: Point2 = (0.0, 0.0)
    duration_s: float = Field(4.0, gt=0.0, le=600.0)
    dt_s: float = Field(0.002, gt=0.0, le=1.0)
    #: a joint faster than this means the simulation diverged
    speed_limit_rad_s: float = Field(1000.0, gt=0.0)


class PipelineConfig(_Model):
    """The whole of ``config.yaml``."""

    scenes: dict[str, Scene] = Field(min_length=1)
    render: RenderConfig = RenderConfig()
    correspondences: CorrespondencesConfig = CorrespondencesConfig()
    homography: HomographyConfig = HomographyConfig()
    warps: WarpsConfig = WarpsConfig()
    overhead: OverheadConfig = OverheadConfig()
    mosaic: MosaicConfig = MosaicConfig()
    objects: ObjectsConfig = ObjectsConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    render_worksheet: RenderWorksheetConfig = RenderWorksheetConfig()
    worksheet: WorksheetConfig = WorksheetConfig()
    arm: ArmConfig = ArmConfig()
    control: ControlConfig = ControlConfig()

    @field_validator("scenes")
    @classmethod
    def _scene_names(cls, scenes):
        for name in scenes:
            if not SCENE_NAME.match(name):
                raise ValueError(
                    f"scene name {name!r} must start with a letter or digit and hold only letters, digits, '_' and '-'"
                )
        return scenes


#: Stage name -> attribute of :class:`PipelineConfig` holding its slice.
STAGES = (
    "render",
    "correspondences",
    "homography",
    "warps",
    "overhead",
    "mosaic",
    "objects",
    "calibration",
    "render_worksheet",
    "worksheet",
    "arm",
    "control",
)


def _format_errors(err: ValidationError, source: str) -> str:
    lines = [f"{source}: {err.error_count()} invalid value(s):"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if p not in ("synthetic", "folder"))
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check its spelling; see config.yaml for the allowed keys)"
        got = e.get("input")
        shown = "" if e["type"] in ("missing", "extra_forbidden") else f" (got {got!r})"
        lines.append(f"  {loc or '<top level>'}: {msg}{shown}")
    return "\n".join(lines)


def load_config(data: dict, source: str = "config") -> PipelineConfig:
    """Validate a parsed config mapping.

    Raises
    ------
    ConfigError
        Naming every offending key path, the bad value and what is allowed.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {type(data).__name__}")
    try:
        return PipelineConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_errors(err, source)) from None


def canonical_json(value) -> str:
    """Canonical JSON text: sorted keys, no whitespace variation."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def stage_params(cfg: PipelineConfig, stage: str) -> str:
    """The canonical JSON slice of ``stage`` for a rule's ``params``."""
    if stage not in STAGES:
        raise KeyError(f"unknown stage {stage!r}; expected one of {STAGES}")
    return canonical_json(getattr(cfg, stage).model_dump(mode="json"))


def scene_params(cfg: PipelineConfig, scene: str) -> str:
    """The canonical JSON of one scene's entry."""
    return canonical_json(cfg.scenes[scene].model_dump(mode="json"))


def parse_slice(model: type[_Model], text: str, what: str) -> _Model:
    """Parse a slice handed to a stage entry point back into its model."""
    try:
        return model.model_validate_json(text)
    except ValidationError as err:
        raise ConfigError(_format_errors(err, what)) from None
