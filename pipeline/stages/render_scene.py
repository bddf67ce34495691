"""Stages: render a synthetic scene into the scene-folder layout, with its truth.

``render_floore`` writes Floor-E's floor views (JPEG), the board lying among floor6's objects
(``check_ext.jpg``, rendered over floor6), the simulated clicks (CSV) and ``truth/floore.json``
with the object masks; ``render_checks`` the held calibration views and every board's pose;
``render_panorama`` the skyline pair and its ideal panorama; ``render_worksheet`` the seed-001
webcam photograph. Each also writes a recording of what it rendered.
"""

from __future__ import annotations

import logging

from typing import Literal

from pydantic import Field, field_validator

from pipeline import layout
from pipeline.config import JpegQuality, Section
from pipeline.workflow.declare import Memory, Stage, Work, recording, scene_output

log = logging.getLogger("pipeline")

def _scaled_focal_px(focal_px: float, width: int) -> float:
    """The focal length at ``width`` pixels of one given for a 640-pixel-wide image (the same
    field of view)."""
    return focal_px * width / 640.0


class RenderConfig(Section):
    """The embedded world's room, camera and sensor (synthetic scenes only)."""

    #: reference: the seed 000 room of the default deliverables; generated: a room drawn from
    #: the scene's seed (objects, floor colours, camera poses, boards, the panorama's turn;
    #: pipeline/render/world.py)
    world: Literal["reference", "generated"] = "reference"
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

    @field_validator("distortion")
    @classmethod
    def _invertible(cls, dist, info):
        """The renderer inverts the lens at every sample: the model must not fold back within
        the image (a strong barrel at a wide field of view does)."""
        import numpy as np

        from pipeline.common.camera import LENS_ROUND_TRIP_TOL_PX, PinholeCamera, lens_round_trip_px
        from pipeline.render.world import floore_intrinsics

        w, h, f = (info.data.get(k) for k in ("image_width", "image_height", "focal_px"))
        if None in (w, h, f) or not any(dist):
            return dist
        K = floore_intrinsics(w, h, _scaled_focal_px(f, w))
        err = lens_round_trip_px(PinholeCamera(K=K, R=np.eye(3), t=np.zeros(3), width=w, height=h, dist=dist))
        if not err <= LENS_ROUND_TRIP_TOL_PX:
            raise ValueError(
                f"the lens model cannot be inverted over the {w} x {h} image at focal_px {f:g} (a pixel undistorted "
                f"and distorted again lands {err:.3g} px from itself): use smaller coefficients"
            )
        return dist


class RenderWorksheetConfig(Section):
    """The webcam photograph of the worksheet (synthetic worksheet scenes only). Its geometry is
    fixed by the seed's nine printed pixel / ruler pairs (a 1280 x 720 image)."""

    supersample: int = Field(2, ge=1, le=8)
    #: a laptop webcam is noisier than the robot's camera
    noise_sigma: float = Field(2.0, ge=0.0, le=50.0)
    vignetting: float = Field(0.15, ge=0.0, le=0.9)
    jpeg_quality: JpegQuality = 90



#: the renderer traces every sample: its memory grows with the supersampled pixel count
RENDER_MEMORY = Memory(600, 250, of_render=True)
SYNTHETIC = ("synthetic",)


def _outputs(names) -> dict:
    return {name.replace("/", "_").replace(".", "_"): scene_output(name) for name in names}


STAGES = (
    Stage(
        name="render_floore",
        run="pipeline.stages.render_scene:run_floore",
        config={"render": RenderConfig},
        sources=SYNTHETIC,
        scene_fields=("seed", "tile_size_m"),
        outputs={**_outputs(layout.RENDERED_FLOORE), "rrd": recording("scene.rrd")},
        memory=RENDER_MEMORY,
        work=Work(0.0, 6.1, of_render=True),  # 7.5 s for the default 1.2 million samples (benchmarks/README.md)
    ),
    Stage(
        name="render_checks",
        run="pipeline.stages.render_scene:run_checks",
        config={"render": RenderConfig},
        sources=SYNTHETIC,
        scene_fields=("seed", "tile_size_m"),
        outputs={**_outputs(layout.RENDERED_CHECKS), "rrd": recording("scene_checks.rrd")},
        memory=RENDER_MEMORY,
        work=Work(0.0, 5.5, of_render=True),  # 6.8 s for the default 1.2 million samples (benchmarks/README.md)
    ),
    Stage(
        name="render_panorama",
        run="pipeline.stages.render_scene:run_panorama",
        config={"render": RenderConfig},
        sources=SYNTHETIC,
        scene_fields=("seed",),
        outputs={**_outputs(layout.RENDERED_PANORAMA), "rrd": recording("scene_panorama.rrd")},
        memory=RENDER_MEMORY,
        work=Work(0.0, 3.0, of_render=True),  # 3.7 s for the default 1.2 million samples (benchmarks/README.md)
    ),
    Stage(
        name="render_worksheet",
        run="pipeline.stages.render_scene:run_worksheet",
        config={"render_worksheet": RenderWorksheetConfig},
        kinds=("worksheet",),
        sources=SYNTHETIC,
        scene_fields=("seed",),
        outputs={**_outputs(layout.RENDERED_WORKSHEET), "rrd": recording("scene.rrd")},
        memory=RENDER_MEMORY,
        work=Work(0.0, 0.33, of_render=True),  # 1.2 s for its 3.7 million samples (benchmarks/README.md)
    ),
)


def _scene_dir(job):
    """The scene folder the renderer writes (the folder of its truth file)."""
    return job.outputs.rrd.parent.parent / "scene"


def _camera_settings(cfg: RenderConfig):
    """Floor-E's focal length at the configured width, and its sensor."""
    from pipeline.render.raycast import SensorModel

    sensor = SensorModel(vignetting=cfg.vignetting, noise_sigma=cfg.noise_sigma, supersample=cfg.supersample)
    return _scaled_focal_px(cfg.focal_px, cfg.image_width), sensor


def _world(job, cfg: RenderConfig):
    """The room render_floore and render_checks draw (both draw the same one from the seed,
    the tile size and the camera)."""
    from pipeline.render.world import make_world

    seed = job.scene_fields["seed"]
    world = make_world(
        cfg.world, seed, cfg.image_width, cfg.image_height, _scaled_focal_px(cfg.focal_px, cfg.image_width), cfg.distortion,
        tile_size_m=job.scene_fields.get("tile_size_m", 0.31),
    )  # fmt: skip
    if world.kind == "generated":
        log.info("generated room of seed %d: %d objects", seed, len(world.clutter))
    return world


def run_floore(job) -> None:
    from pipeline import io
    from pipeline.render.floore import build_floore

    cfg: RenderConfig = job.config["render"]
    seed, tile = job.scene_fields["seed"], job.scene_fields["tile_size_m"]
    out = _scene_dir(job)
    focal, sensor = _camera_settings(cfg)
    log.info("rendering Floor-E's floor views at %d x %d, %d samples per pixel", cfg.image_width, cfg.image_height, cfg.supersample**2)
    rendered = build_floore(
        seed=seed, width=cfg.image_width, height=cfg.image_height, focal_px=focal, tile_size_m=tile, sensor=sensor,
        n_points=cfg.n_clicks, click_noise_px=cfg.click_noise_px, margin_px=cfg.click_margin_px, dist=cfg.distortion,
        world=_world(job, cfg),
    )  # fmt: skip
    for name, image in rendered.images.items():
        io.write_image(out / f"{name}.jpg", image, jpeg_quality=cfg.jpeg_quality)
        log.info("wrote %s.jpg", name)
    for name, clicks in rendered.clicks.items():
        io.write_csv(out / "correspondences" / f"{name}.csv", clicks.columns, clicks.rows)
    io.write_image(out / layout.FLOOR6_WORLD, world_frame_image(rendered, tile), jpeg_quality=cfg.jpeg_quality)
    io.write_json(out / layout.TRUTH_FLOORE, rendered.truth)
    io.write_masks(out / layout.TRUTH_MASKS, {f"{v}/{o}": m for v, ms in rendered.masks.items() for o, m in ms.items()})
    _record_floore(job, rendered, seed, tile)


def _record_floore(job, rendered, seed, tile) -> None:
    from pipeline import record
    from pipeline.common.camera import PinholeCamera

    blueprint = record.image_views("world", [], with_world=True)
    with record.recording(job.outputs.rrd, scene=job.scene, stage="scene", blueprint=blueprint) as rec:
        record.log_floor_grid(rec, "/world/floor", tile, (-1, 10), (-2, 10))
        for name, cam in rendered.truth["views"].items():
            record.log_camera(rec, f"/world/camera/{name}", PinholeCamera.from_dict(cam), rendered.images[name])
        # the board lying among floor6's objects, seen from floor6's camera
        floor6 = PinholeCamera.from_dict(rendered.truth["views"]["floor6"])
        record.log_camera(rec, "/world/camera/check_ext", floor6, rendered.images["check_ext"])
        clicks = rendered.clicks["floor2_floor3"].rows
        record.log_points(rec, "/world/camera/floor2/image/clicks", clicks[:, :2])
        record.log_points(rec, "/world/camera/floor3/image/clicks", clicks[:, 2:])
        text = f"Seed {seed}; views: {', '.join(rendered.images)}; {len(clicks)} clicks per pair."
        record.log_text(rec, "/scene/summary", text)


def world_frame_image(rendered, tile_size_m: float):
    """floor6.jpg with the world origin and axes (two tiles long) drawn on the floor."""
    import numpy as np

    from pipeline.common import draw
    from pipeline.common.camera import PinholeCamera, project_points

    cam = PinholeCamera.from_dict(rendered.truth["views"]["floor6"])
    o = np.asarray(rendered.truth["world_frame"]["origin_floor_m"])
    pts = np.array([[o[0], o[1], 0], [o[0] + 2 * tile_size_m, o[1], 0], [o[0], o[1] + 2 * tile_size_m, 0]])
    px = project_points(cam, pts)
    return draw.draw_axes(rendered.images["floor6"], px[0], px[1], px[2])


def _panorama_world(job, cfg: RenderConfig):
    """The room of the panorama pair: only its turn, pitch and exposures matter, and for a
    generated room they depend on the seed alone."""
    from dataclasses import replace

    from pipeline.render.world import REFERENCE, generated_panorama

    return REFERENCE if cfg.world == "reference" else replace(REFERENCE, **generated_panorama(job.scene_fields["seed"]))


def run_worksheet(job) -> None:
    import numpy as np

    from pipeline import io, record
    from pipeline.common.projective import apply_homography
    from pipeline.render.raycast import SensorModel
    from pipeline.render.worksheet import build_worksheet

    cfg: RenderWorksheetConfig = job.config["render_worksheet"]
    sensor = SensorModel(vignetting=cfg.vignetting, noise_sigma=cfg.noise_sigma, supersample=cfg.supersample)
    log.info("rendering the worksheet photograph, %d samples per pixel", cfg.supersample**2)
    rendered = build_worksheet(seed=job.scene_fields["seed"], sensor=sensor)
    out = _scene_dir(job)
    io.write_image(out / layout.SHEET, rendered.images["sheet"], jpeg_quality=cfg.jpeg_quality)
    io.write_json(out / layout.TRUTH_WORKSHEET, rendered.truth)
    with record.recording(job.outputs.rrd, scene=job.scene, stage="scene", blueprint=record.image_views("scene", ["sheet"])) as rec:
        record.log_image(rec, "/scene/sheet/image", rendered.images["sheet"])
        H_px = np.asarray(rendered.truth["H_px_from_sheet"])
        centres = np.array([s["center_cm"] for s in rendered.truth["shapes"]])
        names = [s["name"] for s in rendered.truth["shapes"]]
        record.log_points(rec, "/scene/sheet/image/truth", apply_homography(H_px, centres), color=record.COLORS["truth"], labels=names)


def run_checks(job) -> None:
    from pipeline import io, record
    from pipeline.render.checks import build_checks
    from pipeline.render.floore import floor_camera

    cfg: RenderConfig = job.config["render"]
    focal, sensor = _camera_settings(cfg)
    tile = job.scene_fields["tile_size_m"]
    world = _world(job, cfg)
    camera = floor_camera("floor6", cfg.image_width, cfg.image_height, focal, cfg.distortion, world)
    log.info("rendering the calibration views with floor6's camera")
    rendered = build_checks(seed=job.scene_fields["seed"], camera=camera, tile_size_m=tile, sensor=sensor, world=world)
    out = _scene_dir(job)
    for name, image in rendered.images.items():
        io.write_image(out / f"{name}.jpg", image, jpeg_quality=cfg.jpeg_quality)
        log.info("wrote %s.jpg", name)
    io.write_json(out / layout.TRUTH_CALIBRATION, rendered.truth)
    blueprint = record.image_views("world", [], with_world=True)
    with record.recording(job.outputs.rrd, scene=job.scene, stage="scene", blueprint=blueprint) as rec:
        record.log_camera(rec, "/world/camera/floore", camera, rendered.images["check1"])
        record.log_floor_grid(rec, "/world/floor", tile, (-1, 10), (-2, 10))


def run_panorama(job) -> None:
    from pipeline import io, record
    from pipeline.render.skyline import build_panorama

    cfg: RenderConfig = job.config["render"]
    focal, sensor = _camera_settings(cfg)
    log.info("rendering the skyline pair and the ideal panorama")
    rendered = build_panorama(
        seed=job.scene_fields["seed"], width=cfg.image_width, height=cfg.image_height, focal_px=focal, sensor=sensor,
        n_points=cfg.n_clicks, click_noise_px=cfg.click_noise_px, margin_px=cfg.click_margin_px,
        world=_panorama_world(job, cfg),
    )  # fmt: skip
    out = _scene_dir(job)
    io.write_image(out / layout.LEFT, rendered.images["left"], jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / layout.RIGHT, rendered.images["right"], jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / layout.TRUTH_PANORAMA_IDEAL, rendered.images["panorama_ideal"])
    clicks = rendered.clicks["left_right"]
    io.write_csv(out / layout.LEFT_RIGHT, clicks.columns, clicks.rows)
    io.write_json(out / layout.TRUTH_PANORAMA, rendered.truth)
    views = ["left", "right", "ideal"]
    with record.recording(job.outputs.rrd, scene=job.scene, stage="scene", blueprint=record.image_views("scene", views)) as rec:
        record.log_image(rec, "/scene/left/image", rendered.images["left"])
        record.log_image(rec, "/scene/right/image", rendered.images["right"])
        record.log_image(rec, "/scene/ideal/image", rendered.images["panorama_ideal"])
