"""Floor-E's world (seed 000): a tiled floor seen from the robot's camera at several positions.

The world frame has ``z`` up and the floor at ``z = 0``; tile ``(i, j)`` covers
``[i s, (i + 1) s) x [j s, (j + 1) s)`` metres with ``s`` the tile size (0.31 m in the seed), so
tile corner ``(i, j)`` is world point ``(i s, j s, 0)``.

This module builds the scene description, the cameras and the simulated clicks; it does no file
I/O (the render stage writes what it returns).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.common.camera import PinholeCamera, homography_between_views, homography_image_from_plane
from pipeline.common.tiles import visible_tile_corners
from pipeline.render.raycast import (
    Box,
    Cylinder,
    PointLight,
    Scene,
    SensorModel,
    TexturedPlane,
    expose,
    render_backdrop,
    render_over,
    solid_color,
)
from pipeline.render.board import SEED_BOARD, BoardSpec, board_plane
from pipeline.render.texture import TileFloor
from pipeline.render.world import REFERENCE, FloorWorld, ObjectSpec

#: The reference room's objects (:data:`pipeline.render.world.REFERENCE`).
CLUTTER = REFERENCE.clutter


@dataclass(frozen=True)
class ClickSet:
    """Simulated manual clicks: the CSV columns and their rows."""

    columns: tuple[str, ...]
    rows: np.ndarray


@dataclass
class RenderedScene:
    """Everything the render stage writes: images (RGB uint8), click tables and the truth."""

    images: dict[str, np.ndarray] = field(default_factory=dict)
    clicks: dict[str, ClickSet] = field(default_factory=dict)
    truth: dict = field(default_factory=dict)
    #: per view, per object name, a boolean (rows, cols) mask (where the object is visible)
    masks: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)


def floor_scene(tile_size_m: float, seed: int, world: FloorWorld = REFERENCE) -> Scene:
    """The floor plane with its tiles, a ceiling light and ambient light."""
    floor = TileFloor(
        tile_size_m=tile_size_m, grout_m=world.grout_m, base_srgb=world.floor_base_srgb,
        grout_srgb=world.floor_grout_srgb, seed=seed,
    )  # fmt: skip
    plane = TexturedPlane(
        name="floor",
        origin=(0.0, 0.0, 0.0),
        u_axis=(1.0, 0.0, 0.0),
        v_axis=(0.0, 1.0, 0.0),
        texture=floor.albedo,
    )
    light = PointLight(position=world.light_position, intensity=world.light_intensity)
    return Scene(primitives=(plane,), light=light, ambient=world.ambient)


def object_primitive(spec: ObjectSpec, seed: int, k: int):
    # printed and worn surfaces: strong texture, so that a misaligned view of an object differs
    # from the object everywhere, not only along its outline
    color = solid_color(spec.color_srgb, seed, 40 + k, mottle=0.0 if spec.kind == "flat" else 0.7, scale_m=0.012)
    if spec.kind == "box":
        x0, x1, y0, y1 = spec.footprint
        return Box(spec.name, x0, x1, y0, y1, spec.height_m, color)
    if spec.kind == "cylinder":
        cx, cy, r = spec.footprint
        return Cylinder(spec.name, cx, cy, r, spec.height_m, color)
    x0, x1, y0, y1 = spec.footprint
    return TexturedPlane(
        name=spec.name,
        origin=(0.0, 0.0, spec.height_m),
        u_axis=(1.0, 0.0, 0.0),
        v_axis=(0.0, 1.0, 0.0),
        texture=lambda u, v, c=color: c(np.column_stack([u, v, np.zeros_like(u)])),
        extent=(x0, x1, y0, y1),
    )


def cluttered_scene(tile_size_m: float, seed: int, world: FloorWorld = REFERENCE) -> Scene:
    """The floor with the world's objects on it."""
    base = floor_scene(tile_size_m, seed, world)
    prims = base.primitives + tuple(object_primitive(o, seed, k) for k, o in enumerate(world.clutter))
    return Scene(primitives=prims, light=base.light, ambient=base.ambient)


def floor_camera(name: str, width: int, height: int, focal_px: float, dist=None, world: FloorWorld = REFERENCE) -> PinholeCamera:
    """Floor-E's camera at view ``name`` of ``world`` (``floor1..3``, ``floor6``, ``floor7``),
    with lens distortion ``dist`` (OpenCV's ``k1, k2, p1, p2, k3``; ``None`` = ideal)."""
    return world.camera(name, width, height, focal_px, dist)


def spread_pick(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` of ``points`` (N, 2) picked the way a person clicks: at random, but
    spread over the image rather than where the points are dense (far tiles crowd towards the
    horizon). Candidates are taken in random order and kept when they lie at least ``d`` px from
    every kept one, with ``d`` the largest of a shrinking sequence for which ``n`` are kept."""
    if len(points) < n:
        raise ValueError(f"cannot pick {n} of {len(points)} points")
    order = rng.permutation(len(points))
    span = np.ptp(points, axis=0)
    d = 0.5 * float(np.sqrt(max(span[0] * span[1], 1.0) / n))
    while d > 1e-6:
        kept: list[int] = []
        for i in order:
            if all(np.hypot(*(points[i] - points[k])) >= d for k in kept):
                kept.append(int(i))
                if len(kept) == n:
                    return np.sort(np.array(kept))
        d *= 0.8
    return np.sort(order[:n])  # points closer than a micro-pixel: no spacing to keep


def simulate_clicks(
    cameras: list[PinholeCamera],
    tile_size_m: float,
    n_points: int,
    noise_px: float,
    margin_px: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """A person clicking ``n_points`` tile corners seen in all ``cameras``, each click off by
    Gaussian noise of ``noise_px`` per coordinate.

    Returns the tile indices ``(n, 2)`` and the clicked pixels ``(n, 2)`` per camera.

    Raises
    ------
    ValueError
        When fewer than ``n_points`` tile corners are visible in all views.
    """
    ij, pix = visible_tile_corners(cameras, tile_size_m, margin_px)
    if len(ij) < n_points:
        raise ValueError(
            f"only {len(ij)} tile corners are visible in all views; cannot simulate {n_points} clicks "
            "(lower correspondences.n_points or correspondences.margin_px)"
        )
    pick = spread_pick(pix[0], n_points, rng)
    clicked = [p[pick] + rng.normal(0.0, noise_px, size=(n_points, 2)) for p in pix]
    return ij[pick], clicked


def floor_only_clicks(
    cameras: list[PinholeCamera],
    labels: list[np.ndarray],
    tile_size_m: float,
    n_points: int,
    noise_px: float,
    margin_px: float,
    rng: np.random.Generator,
    clearance_px: int = 4,
):
    """Like :func:`simulate_clicks`, but only tile corners whose neighbourhood shows bare
    floor (primitive 0) in every view: a person clicks floor points, not objects."""
    ij, pix = visible_tile_corners(cameras, tile_size_m, margin_px)
    keep = np.ones(len(ij), dtype=bool)
    for xy, lab in zip(pix, labels):
        r = np.rint(xy).astype(int)
        for dy in range(-clearance_px, clearance_px + 1):
            for dx in range(-clearance_px, clearance_px + 1):
                rr = np.clip(r[:, 1] + dy, 0, lab.shape[0] - 1)
                cc = np.clip(r[:, 0] + dx, 0, lab.shape[1] - 1)
                keep &= lab[rr, cc] == 0
    ij, pix = ij[keep], [p[keep] for p in pix]
    if len(ij) < n_points:
        raise ValueError(
            f"only {len(ij)} bare-floor tile corners are visible in all views; cannot simulate {n_points} clicks"
        )
    pick = spread_pick(pix[0], n_points, rng)
    return ij[pick], [p[pick] + rng.normal(0.0, noise_px, size=(n_points, 2)) for p in pix]


def build_floore(
    *,
    seed: int,
    width: int,
    height: int,
    focal_px: float,
    tile_size_m: float,
    sensor: SensorModel,
    n_points: int,
    click_noise_px: float,
    margin_px: float,
    dist=None,
    world: FloorWorld = REFERENCE,
    board: BoardSpec = SEED_BOARD,
) -> RenderedScene:
    """Render Floor-E's views (``floor1..3``, the cluttered ``floor6``, ``floor7``) of ``world``
    with the clicks and the truth (cameras, plane homographies, objects and their masks); and
    ``check_ext``, the calibration board lying among floor6's objects, rendered over floor6 (its
    pose is in :func:`pipeline.render.checks.build_checks`' truth)."""
    scene = floor_scene(tile_size_m, seed, world)
    clutter = cluttered_scene(tile_size_m, seed, world)
    out = RenderedScene()
    cams = {name: world.camera(name, width, height, focal_px, dist) for name in world.views}
    labels, floor6 = {}, None  # floor6's render is kept: check_ext is rendered over it
    for k, (name, cam) in enumerate(cams.items()):
        view = render_backdrop(
            clutter if name in world.clutter_views else scene, cam, sensor.supersample,
            edge_supersample=sensor.edge_supersample, edge_threshold=sensor.edge_threshold,
        )  # fmt: skip
        out.images[name] = expose(view.radiance, sensor, np.random.default_rng([seed, 1000 + k]))
        labels[name] = view.labels
        if name == "floor6":
            floor6 = view
    ext_board = board_plane(board, world.ext_rotation(), world.ext_origin())
    radiance, _ = render_over(floor6, (ext_board,), edge_supersample=sensor.board_edge_supersample)
    out.images["check_ext"] = expose(radiance, sensor, np.random.default_rng([seed, 3100]))

    rng = np.random.default_rng([seed, 1])
    _, (p2, p3) = simulate_clicks(
        [cams["floor2"], cams["floor3"]], tile_size_m, n_points, click_noise_px, margin_px, rng
    )
    out.clicks["floor2_floor3"] = ClickSet(("x1", "y1", "x2", "y2"), np.hstack([p2, p3]))
    ij, (pt,) = simulate_clicks([cams["floor2"]], tile_size_m, n_points, click_noise_px, margin_px, rng)
    out.clicks["floor2_tiles"] = ClickSet(("x", "y", "i", "j"), np.hstack([pt, ij.astype(np.float64)]))
    _, (p6, p7) = floor_only_clicks(
        [cams["floor6"], cams["floor7"]],
        [labels["floor6"], labels["floor7"]],
        tile_size_m,
        n_points,
        click_noise_px,
        margin_px,
        rng,
    )
    out.clicks["floor6_floor7"] = ClickSet(("x1", "y1", "x2", "y2"), np.hstack([p6, p7]))
    ij6, (pw,) = floor_only_clicks(
        [cams["floor6"]], [labels["floor6"]], tile_size_m, n_points, click_noise_px, margin_px, rng
    )
    xy_world = (ij6 - np.asarray(world.world_origin_tile)) * tile_size_m
    out.clicks["floor6_world"] = ClickSet(("x", "y", "X", "Y"), np.hstack([pw, xy_world]))

    names = [p.name for p in clutter.primitives]
    out.masks = {view: {o.name: labels[view] == names.index(o.name) for o in world.clutter} for view in world.clutter_views}
    origin = np.asarray(world.world_origin_tile, float) * tile_size_m
    out.truth = {
        "kind": "floore",
        "seed": seed,
        "tile_size_m": tile_size_m,
        "views": {name: cam.to_dict() for name, cam in cams.items()},
        "homographies": {
            "floor3_from_floor2": homography_between_views(cams["floor2"], cams["floor3"]).tolist(),
            "floor2_from_world": homography_image_from_plane(cams["floor2"]).tolist(),
            "floor7_from_floor6": homography_between_views(cams["floor6"], cams["floor7"]).tolist(),
            "note": "exact for the ideal projection; the views also carry the lens distortion of views.*.dist",
        },
        "world_frame": {
            "origin_tile": list(world.world_origin_tile),
            "origin_floor_m": origin.tolist(),
            "note": "world X = floor x - origin x, world Y = floor y - origin y (floor6_world.jpg)",
        },
        "objects": [
            {
                "name": o.name,
                "kind": o.kind,
                "solid": o.kind != "flat",
                "height_m": o.height_m,
                "color_srgb": list(o.color_srgb),
                "footprint_floor_m": list(o.footprint),
                "footprint_world_m": list(_shift_footprint(o, origin)),
            }
            for o in world.clutter
        ],
        "world": world.to_dict(),
        "clicks": {"noise_px": click_noise_px, "n_points": n_points},
    }
    return out


def _shift_footprint(o: ObjectSpec, origin: np.ndarray) -> tuple[float, ...]:
    if o.kind == "cylinder":
        cx, cy, r = o.footprint
        return (cx - origin[0], cy - origin[1], r)
    x0, x1, y0, y1 = o.footprint
    return (x0 - origin[0], x1 - origin[0], y0 - origin[1], y1 - origin[1])
