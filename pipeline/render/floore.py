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

from pipeline.camera import (
    PinholeCamera,
    homography_between_views,
    homography_image_from_plane,
    intrinsics,
    look_at,
    project_points,
)
from pipeline.render.raycast import (
    PointLight,
    Scene,
    SensorModel,
    TexturedPlane,
    render_image,
)
from pipeline.render.texture import TileFloor

#: Camera centres and look-at targets (metres) of the floor views. The robot's camera sits
#: 0.35 to 0.5 m above the floor, looking down and forward.
FLOOR_VIEWS = {
    "floor1": ((1.15, -0.30, 0.55), (1.22, 0.35, 0.0)),
    "floor2": ((0.80, -0.40, 0.58), (0.95, 0.30, 0.0)),
    "floor3": ((1.30, -0.30, 0.50), (1.02, 0.36, 0.0)),
}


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


def floor_scene(tile_size_m: float, seed: int) -> Scene:
    """The floor plane with its tiles, a ceiling light and ambient light."""
    floor = TileFloor(tile_size_m=tile_size_m, seed=seed)
    plane = TexturedPlane(
        name="floor",
        origin=(0.0, 0.0, 0.0),
        u_axis=(1.0, 0.0, 0.0),
        v_axis=(0.0, 1.0, 0.0),
        texture=floor.albedo,
    )
    return Scene(primitives=(plane,), light=PointLight(position=(1.2, 1.0, 2.4), intensity=4.0), ambient=0.30)


def floor_camera(name: str, width: int, height: int, focal_px: float) -> PinholeCamera:
    """The ideal-lens camera of floor view ``name`` (a key of :data:`FLOOR_VIEWS`)."""
    eye, target = FLOOR_VIEWS[name]
    scale = width / 640.0
    eye = np.asarray(eye)
    R, t = look_at(eye, target)
    K = intrinsics(focal_px, focal_px, (width - 1) / 2 + 3.0 * scale, (height - 1) / 2 - 2.0 * scale)
    return PinholeCamera(K=K, R=R, t=t, width=width, height=height)


def visible_tile_corners(cameras: list[PinholeCamera], tile_size_m: float, margin_px: float, span: int = 12):
    """Tile corner indices ``(M, 2)`` and their pixels in every camera, for corners that all
    ``cameras`` see at least ``margin_px`` inside the image border."""
    ii, jj = np.meshgrid(np.arange(-span, span + 1), np.arange(-span, span + 1), indexing="ij")
    ij = np.column_stack([ii.ravel(), jj.ravel()])
    world = np.column_stack([ij * tile_size_m, np.zeros(len(ij))])
    keep = np.ones(len(ij), dtype=bool)
    pix = []
    for cam in cameras:
        xy = project_points(cam, world)
        ok = np.all(np.isfinite(xy), axis=1)
        ok &= (xy[:, 0] >= margin_px) & (xy[:, 0] <= cam.width - 1 - margin_px)
        ok &= (xy[:, 1] >= margin_px) & (xy[:, 1] <= cam.height - 1 - margin_px)
        keep &= ok
        pix.append(xy)
    return ij[keep], [p[keep] for p in pix]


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
    pick = np.sort(rng.choice(len(ij), size=n_points, replace=False))
    clicked = [p[pick] + rng.normal(0.0, noise_px, size=(n_points, 2)) for p in pix]
    return ij[pick], clicked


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
) -> RenderedScene:
    """Render ``floor1..3.jpg`` of Floor-E's world with the clicks and the truth."""
    scene = floor_scene(tile_size_m, seed)
    out = RenderedScene()
    cams = {name: floor_camera(name, width, height, focal_px) for name in FLOOR_VIEWS}
    for k, (name, cam) in enumerate(cams.items()):
        rng = np.random.default_rng([seed, 1000 + k])
        image, _ = render_image(scene, cam, sensor, rng)
        out.images[name] = image

    rng = np.random.default_rng([seed, 1])
    _, (p2, p3) = simulate_clicks(
        [cams["floor2"], cams["floor3"]], tile_size_m, n_points, click_noise_px, margin_px, rng
    )
    out.clicks["floor2_floor3"] = ClickSet(("x1", "y1", "x2", "y2"), np.hstack([p2, p3]))
    ij, (pt,) = simulate_clicks([cams["floor2"]], tile_size_m, n_points, click_noise_px, margin_px, rng)
    out.clicks["floor2_tiles"] = ClickSet(("x", "y", "i", "j"), np.hstack([pt, ij.astype(np.float64)]))

    out.truth = {
        "kind": "floore",
        "seed": seed,
        "tile_size_m": tile_size_m,
        "views": {name: cam.to_dict() for name, cam in cams.items()},
        "homographies": {
            "floor3_from_floor2": homography_between_views(cams["floor2"], cams["floor3"]).tolist(),
            "floor2_from_world": homography_image_from_plane(cams["floor2"]).tolist(),
        },
        "clicks": {"noise_px": click_noise_px, "n_points": n_points},
    }
    return out
