"""Stage: render a synthetic scene into the scene-folder layout, with its truth.

Writes the photographs (JPEG), the simulated clicks (CSV) and ``truth/*.json`` into
``--out-dir``, and a recording of the cameras above the floor.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import draw, io, layout, record
from pipeline.camera import PinholeCamera, project_points
from pipeline.config import (
    RenderConfig,
    RenderWorksheetConfig,
    SyntheticScene,
    parse_slice,
)
from pipeline.geometry import apply_homography
from pipeline.render.checks import build_checks
from pipeline.render.floore import build_floore, floor_camera
from pipeline.render.raycast import SensorModel
from pipeline.render.skyline import build_panorama
from pipeline.render.worksheet import build_worksheet
from pipeline.stages._cli import log, parser, run

STAGE = "scene"


def floore_camera_settings(args) -> tuple[RenderConfig, float, SensorModel]:
    """The render slice, Floor-E's focal length at the configured width, and its sensor."""
    cfg: RenderConfig = parse_slice(RenderConfig, args.params, "render")
    sensor = SensorModel(vignetting=cfg.vignetting, noise_sigma=cfg.noise_sigma, supersample=cfg.supersample)
    return cfg, cfg.focal_px * cfg.image_width / 640.0, sensor


def render_floore(args, scene: SyntheticScene, out: Path) -> None:
    cfg, focal, sensor = floore_camera_settings(args)
    log.info(
        "rendering Floor-E's floor views at %d x %d, %d samples per pixel",
        cfg.image_width,
        cfg.image_height,
        cfg.supersample**2,
    )
    rendered = build_floore(
        seed=scene.seed,
        width=cfg.image_width,
        height=cfg.image_height,
        focal_px=focal,
        tile_size_m=scene.tile_size_m,
        sensor=sensor,
        n_points=cfg.n_clicks,
        click_noise_px=cfg.click_noise_px,
        margin_px=cfg.click_margin_px,
        dist=cfg.distortion,
    )
    for name, image in rendered.images.items():
        io.write_image(out / f"{name}.jpg", image, jpeg_quality=cfg.jpeg_quality)
        log.info("wrote %s.jpg", name)
    for name, clicks in rendered.clicks.items():
        io.write_csv(out / "correspondences" / f"{name}.csv", clicks.columns, clicks.rows)
    io.write_image(
        out / layout.FLOOR6_WORLD, world_frame_image(rendered, scene.tile_size_m), jpeg_quality=cfg.jpeg_quality
    )
    io.write_json(out / layout.TRUTH_FLOORE, rendered.truth)
    io.write_masks(out / layout.TRUTH_MASKS, {f"{v}/{o}": m for v, ms in rendered.masks.items() for o, m in ms.items()})

    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views("world", [], with_world=True)
    ) as rec:
        record.log_floor_grid(rec, "/world/floor", scene.tile_size_m, (-1, 10), (-2, 10))
        for name, cam in rendered.truth["views"].items():
            record.log_camera(rec, f"/world/camera/{name}", PinholeCamera.from_dict(cam), rendered.images[name])
        clicks = rendered.clicks["floor2_floor3"].rows
        record.log_points(rec, "/world/camera/floor2/image/clicks", clicks[:, :2])
        record.log_points(rec, "/world/camera/floor3/image/clicks", clicks[:, 2:])
        record.log_text(
            rec,
            "/scene/summary",
            f"Seed {scene.seed}; views: {', '.join(rendered.images)}; {len(clicks)} clicks per pair.",
        )


def world_frame_image(rendered, tile_size_m: float) -> np.ndarray:
    """floor6.jpg with the world origin and axes (two tiles long) drawn on the floor."""
    cam = PinholeCamera.from_dict(rendered.truth["views"]["floor6"])
    o = np.asarray(rendered.truth["world_frame"]["origin_floor_m"])
    pts = np.array([[o[0], o[1], 0], [o[0] + 2 * tile_size_m, o[1], 0], [o[0], o[1] + 2 * tile_size_m, 0]])
    px = project_points(cam, pts)
    return draw.draw_axes(rendered.images["floor6"], px[0], px[1], px[2])


def render_sheet(args, scene: SyntheticScene, out: Path) -> None:
    cfg: RenderWorksheetConfig = parse_slice(RenderWorksheetConfig, args.params, "render_worksheet")
    sensor = SensorModel(vignetting=cfg.vignetting, noise_sigma=cfg.noise_sigma, supersample=cfg.supersample)
    log.info("rendering the worksheet photograph, %d samples per pixel", cfg.supersample**2)
    rendered = build_worksheet(seed=scene.seed, sensor=sensor)
    io.write_image(out / layout.SHEET, rendered.images["sheet"], jpeg_quality=cfg.jpeg_quality)
    io.write_json(out / layout.TRUTH_WORKSHEET, rendered.truth)
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views(STAGE, ["sheet"])
    ) as rec:
        record.log_image(rec, f"/{STAGE}/sheet/image", rendered.images["sheet"])
        H_px = np.asarray(rendered.truth["H_px_from_sheet"])
        centres = np.array([s["center_cm"] for s in rendered.truth["shapes"]])
        record.log_points(
            rec,
            f"/{STAGE}/sheet/image/truth",
            apply_homography(H_px, centres),
            color=record.COLORS["truth"],
            labels=[s["name"] for s in rendered.truth["shapes"]],
        )


def render_checks(args, scene: SyntheticScene, out: Path) -> None:
    cfg, focal, sensor = floore_camera_settings(args)
    camera = floor_camera("floor6", cfg.image_width, cfg.image_height, focal, cfg.distortion)
    log.info("rendering the calibration views with floor6's camera")
    rendered = build_checks(seed=scene.seed, camera=camera, tile_size_m=scene.tile_size_m, sensor=sensor)
    for name, image in rendered.images.items():
        io.write_image(out / f"{name}.jpg", image, jpeg_quality=cfg.jpeg_quality)
        log.info("wrote %s.jpg", name)
    io.write_json(out / layout.TRUTH_CALIBRATION, rendered.truth)
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views("world", [], with_world=True)
    ) as rec:
        record.log_camera(rec, "/world/camera/floore", camera, rendered.images["check_ext"])
        record.log_floor_grid(rec, "/world/floor", scene.tile_size_m, (-1, 10), (-2, 10))


def render_pano(args, scene: SyntheticScene, out: Path) -> None:
    cfg, focal, sensor = floore_camera_settings(args)
    log.info("rendering the skyline pair and the ideal panorama")
    rendered = build_panorama(
        seed=scene.seed,
        width=cfg.image_width,
        height=cfg.image_height,
        focal_px=focal,
        sensor=sensor,
        n_points=cfg.n_clicks,
        click_noise_px=cfg.click_noise_px,
        margin_px=cfg.click_margin_px,
    )
    io.write_image(out / layout.LEFT, rendered.images["left"], jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / layout.RIGHT, rendered.images["right"], jpeg_quality=cfg.jpeg_quality)
    io.write_image(out / layout.TRUTH_PANORAMA_IDEAL, rendered.images["panorama_ideal"])
    clicks = rendered.clicks["left_right"]
    io.write_csv(out / layout.LEFT_RIGHT, clicks.columns, clicks.rows)
    io.write_json(out / layout.TRUTH_PANORAMA, rendered.truth)
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views(STAGE, ["left", "right", "ideal"])
    ) as rec:
        record.log_image(rec, f"/{STAGE}/left/image", rendered.images["left"])
        record.log_image(rec, f"/{STAGE}/right/image", rendered.images["right"])
        record.log_image(rec, f"/{STAGE}/ideal/image", rendered.images["panorama_ideal"])


def main(args) -> None:
    scene: SyntheticScene = parse_slice(SyntheticScene, args.scene_params, f"scenes.{args.scene}")
    out = Path(args.out_dir)
    if scene.kind == "worksheet":
        render_sheet(args, scene, out)
    elif args.part == "checks":
        render_checks(args, scene, out)
    elif args.part == "panorama":
        render_pano(args, scene, out)
    else:
        render_floore(args, scene, out)


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--scene-params", required=True)
    p.add_argument(
        "--part",
        choices=("views", "checks", "panorama"),
        default="views",
        help="floore scenes: the floor views, the calibration views or the panorama pair",
    )
    p.add_argument("--out-dir", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    files = {
        "views": layout.RENDERED_FLOORE + layout.RENDERED_WORKSHEET,
        "checks": layout.RENDERED_CHECKS,
        "panorama": layout.RENDERED_PANORAMA,
    }[args.part]
    outs = [Path(args.out_dir) / f for f in files] + [Path(args.recording)]
    run(STAGE, main, args, outs)


if __name__ == "__main__":
    cli()
