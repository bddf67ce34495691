"""Floor-E's panorama pair (seed 000 §2.4): a distant city skyline at sunset.

The skyline is far enough to be a function of the viewing direction alone (an environment at
infinity), and the camera turns about its own centre between the two shots, so the views are
related by the exact homography ``H_left_from_right = K R_L R_R^T K^-1`` (H&Z §8.4.2). The two
shots differ in exposure and both have vignetting, so that pasting shows a seam.

World frame: ``X`` east, ``Y`` north, ``Z`` up; azimuth from north towards east, elevation
above the horizon.
"""

from __future__ import annotations

import numpy as np

from pipeline.common.camera import PinholeCamera, intrinsics
from pipeline.common.colour import srgb_to_linear
from pipeline.render.floore import ClickSet, RenderedScene
from pipeline.render.raycast import SensorModel, expose, row_norms
from pipeline.render.texture import hash01, lattice_hash01, value_noise
from pipeline.render.world import REFERENCE, FloorWorld

#: pixels whose directions are evaluated at a time: few enough for the arrays to stay in the
#: processor's cache (the left view in 0.77 s of CPU against 0.89-1.08 s in 64-row chunks)
CHUNK_PIXELS = 10_240

#: Vignetting of the phone that took the pair (the turn and exposures are the room's:
#: :class:`pipeline.render.world.FloorWorld`).
VIGNETTING = 0.28


def camera_rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """``R_cam_from_world`` of a camera at the origin looking at azimuth ``yaw``, tilted up by
    ``pitch`` (OpenCV camera axes: x right, y down, z forward)."""
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    fwd = np.array([np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
    right = np.array([np.cos(yaw), -np.sin(yaw), 0.0])
    down = np.cross(fwd, right)
    return np.vstack([right, down, fwd])


def skyline_radiance(dirs: np.ndarray, seed: int) -> np.ndarray:
    """Linear radiance ``(N, 3)`` of the sunset skyline seen along unit directions ``(N, 3)``:
    the buildings below their rooflines, the river below the waterline, the sky elsewhere; each
    evaluated only in its own directions."""
    az = np.degrees(np.arctan2(dirs[:, 0], dirs[:, 1]))
    el = np.degrees(np.arctan2(dirs[:, 2], np.hypot(dirs[:, 0], dirs[:, 1])))
    # buildings: azimuth slots of varying width, each with a height and a window grid
    slot = np.floor(az / SLOT_W).astype(np.int64)
    h_bld = 0.6 + 7.5 * lattice_hash01(slot, 0, seed, 52) ** 2.2
    tower = lattice_hash01(slot, 1, seed, 53) > 0.9
    h_bld = np.where(tower, h_bld + 6.0, h_bld)
    in_bld = (el < h_bld) & (el > -0.8)
    water = el <= -0.8
    sky = ~(in_bld | water)
    out = np.empty((len(dirs), 3))
    out[sky] = _sky(az[sky], el[sky], seed)
    out[in_bld] = _buildings(az[in_bld], el[in_bld], slot[in_bld], seed)
    if water.any():
        out[water] = _river(az[water], el[water], seed)
    return out


#: the buildings' azimuth slots (degrees)
SLOT_W = 1.3


def _sky(az: np.ndarray, el: np.ndarray, seed: int) -> np.ndarray:
    """The sky's gradient, the sun and its glow, and streaks of cloud lit from below by the sun
    (two octaves of noise, stretched along azimuth), at azimuths and elevations in degrees."""
    t = np.clip(el / 40.0, 0.0, 1.0)[:, None]
    horizon = srgb_to_linear((0.98, 0.55, 0.25))
    zenith = srgb_to_linear((0.12, 0.16, 0.38))
    fade = (1 - t) ** 1.6
    sky = horizon * fade + zenith * (1 - fade)
    sun_d = np.hypot(az - 8.0, el - 2.5)
    sky = sky + (np.exp(-((sun_d / 1.2) ** 2)) * 6.0 + np.exp(-((sun_d / 8.0) ** 2)) * 0.5)[:, None] * srgb_to_linear(
        (1.0, 0.8, 0.5)
    )
    clouds = 0.65 * value_noise(az / 6.0, el / 1.5, 1.0, seed, 51)
    clouds = clouds + 0.35 * value_noise(az / 1.5, el / 0.4, 1.0, seed, 57)
    cover = np.clip((clouds - 0.5) * 4.0, 0.0, 1.0)[:, None]
    lit_cloud = srgb_to_linear((0.95, 0.45, 0.35)) * (0.5 + 0.5 * (1 - t))
    return sky * (1 - 0.8 * cover) + lit_cloud * 0.8 * cover * (1 - t)


def _buildings(az: np.ndarray, el: np.ndarray, slot: np.ndarray, seed: int) -> np.ndarray:
    """A building's wall, or one of its lit windows, in azimuth slot ``slot``."""
    base = srgb_to_linear((0.10, 0.08, 0.14)) * (0.8 + 0.4 * lattice_hash01(slot, 2, seed, 54))[:, None]
    wx = np.floor((az - slot * SLOT_W) / 0.16).astype(np.int64)
    wy = np.floor(el / 0.22).astype(np.int64)
    frac_x = ((az - slot * SLOT_W) / 0.16) % 1.0
    frac_y = (el / 0.22) % 1.0
    lit = (
        (hash01(slot * 97 + wx, wy, seed, 55) > 0.62)
        & (frac_x > 0.25)
        & (frac_x < 0.75)
        & (frac_y > 0.3)
        & (frac_y < 0.8)
    )
    window = srgb_to_linear((1.0, 0.82, 0.45)) * 0.9
    return np.where(lit[:, None], window, base)


def _river(az: np.ndarray, el: np.ndarray, seed: int) -> np.ndarray:
    """The river below the waterline reflects the skyline: the mirrored direction, rippled along
    azimuth (a function of direction alone, so the views stay related by the rotation
    homography)."""
    ripple = 0.25 * (value_noise(az / 0.3, el / 0.04, 1.0, seed, 56) - 0.5)
    mirrored = np.maximum(-1.6 - el, -0.8 + 1e-6)  # about the waterline, never water again
    az_r, el_r = np.radians(az + ripple), np.radians(mirrored)
    d_r = np.column_stack([np.sin(az_r) * np.cos(el_r), np.cos(az_r) * np.cos(el_r), np.sin(el_r)])
    reflected = skyline_radiance(d_r, seed)
    tint = srgb_to_linear((0.55, 0.45, 0.45))
    return reflected * tint * (0.55 + 0.15 * value_noise(az / 0.5, el / 0.08, 1.0, seed, 58))[:, None]


def render_directions(
    camera: PinholeCamera, seed: int, supersample: int, shape=None, offset=(0, 0), known=None
) -> np.ndarray:
    """Mean radiance per pixel of the skyline through ``camera`` (rotation only), supersampled.

    ``shape`` and ``offset`` render a canvas of ``shape`` whose pixel ``(0, 0)`` is the
    camera's pixel ``offset`` (for the ideal panorama on the mosaic's canvas). ``known`` =
    ``(radiance, (x0, y0))``: radiance this call would give for the canvas block whose corner
    is the canvas pixel ``(x0, y0)`` (the left view, inside the ideal panorama's canvas): it is
    copied there, not rendered again.
    """
    h, w = shape if shape is not None else (camera.height, camera.width)
    g = (np.arange(supersample) + 0.5) / supersample - 0.5
    ox, oy = offset
    Kinv = np.linalg.inv(camera.K)
    out = np.empty((h, w, 3))
    todo = np.ones((h, w), dtype=bool)
    if known is not None:
        block, (x0, y0) = known
        if x0 < 0 or y0 < 0 or x0 + block.shape[1] > w or y0 + block.shape[0] > h:
            raise ValueError(f"known block {block.shape[1]} x {block.shape[0]} at ({x0}, {y0}) is not inside the {w} x {h} canvas")
        out[y0 : y0 + block.shape[0], x0 : x0 + block.shape[1]] = block
        todo[y0 : y0 + block.shape[0], x0 : x0 + block.shape[1]] = False
    rows = max(1, CHUNK_PIXELS // max(w, 1))
    for r0 in range(0, h, rows):
        gx, gy = np.meshgrid(np.arange(w), np.arange(r0, min(h, r0 + rows)))
        sel = todo[r0 : r0 + rows].ravel()
        xs, ys = gx.ravel()[sel], gy.ravel()[sel]
        if len(xs) == 0:
            continue
        acc = np.zeros((len(xs), 3))
        for dy in g:
            for dx in g:
                pix = np.column_stack([xs + ox + dx, ys + oy + dy, np.ones(len(xs))])
                d = (pix @ Kinv.T) @ camera.R
                d /= row_norms(d)[:, None]
                acc += skyline_radiance(d, seed)
        out[ys, xs] = acc / supersample**2
    return out


def pano_camera(name: str, width: int, height: int, focal_px: float, world: FloorWorld = REFERENCE) -> PinholeCamera:
    K = intrinsics(focal_px, focal_px, (width - 1) / 2, (height - 1) / 2)
    R = camera_rotation(world.pano_yaw_deg[name], world.pano_pitch_deg)
    return PinholeCamera(K=K, R=R, t=np.zeros(3), width=width, height=height)


def homography_left_from_right(left: PinholeCamera, right: PinholeCamera) -> np.ndarray:
    H = left.K @ left.R @ right.R.T @ np.linalg.inv(right.K)
    return H / H[2, 2]


def build_panorama(
    *,
    seed: int,
    width: int,
    height: int,
    focal_px: float,
    sensor: SensorModel,
    n_points: int,
    click_noise_px: float,
    margin_px: float,
    world: FloorWorld = REFERENCE,
) -> RenderedScene:
    """``left.jpg``, ``right.jpg``, their simulated clicks, and the truth with the ideal panorama
    (the scene rendered on the mosaic's canvas in the left view's frame, at the left exposure,
    without vignetting or noise)."""
    out = RenderedScene()
    cams = {n: pano_camera(n, width, height, focal_px, world) for n in ("left", "right")}
    exposure = world.pano_exposure
    radiance = {}
    for k, (name, cam) in enumerate(cams.items()):
        rad = radiance[name] = render_directions(cam, seed, sensor.supersample)
        s = SensorModel(
            exposure=exposure[name],
            vignetting=VIGNETTING,
            noise_sigma=sensor.noise_sigma,
            supersample=sensor.supersample,
        )
        out.images[name] = expose(rad, s, np.random.default_rng([seed, 4000 + k]))
    H = homography_left_from_right(cams["left"], cams["right"])
    # the ideal panorama on the canvas covering both views, in the left view's pixels
    corners = np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], float)
    ph = np.column_stack([corners, np.ones(4)]) @ H.T
    mapped = ph[:, :2] / ph[:, 2:3]
    pts = np.vstack([corners, mapped])
    lo, hi = np.floor(pts.min(axis=0)).astype(int), np.ceil(pts.max(axis=0)).astype(int)
    shape = (int(hi[1] - lo[1] + 1), int(hi[0] - lo[0] + 1))
    ideal = render_directions(
        cams["left"], seed, sensor.supersample, shape=shape, offset=(lo[0], lo[1]), known=(radiance["left"], (-lo[0], -lo[1]))
    )
    out.images["panorama_ideal"] = expose(
        ideal, SensorModel(exposure=exposure["left"], vignetting=0.0, noise_sigma=0.0), np.random.default_rng(0)
    )

    rng = np.random.default_rng([seed, 4100])
    Hinv = np.linalg.inv(H)
    cand = rng.uniform([margin_px, margin_px], [width - 1 - margin_px, height - 1 - margin_px], size=(20 * n_points, 2))
    ph = np.column_stack([cand, np.ones(len(cand))]) @ Hinv.T
    in_right = ph[:, :2] / ph[:, 2:3]
    ok = np.all((in_right >= margin_px) & (in_right <= [width - 1 - margin_px, height - 1 - margin_px]), axis=1)
    if ok.sum() < n_points:
        raise ValueError(f"only {int(ok.sum())} candidate clicks fall in the overlap; cannot simulate {n_points}")
    left_pts = cand[ok][:n_points] + rng.normal(0, click_noise_px, (n_points, 2))
    right_pts = in_right[ok][:n_points] + rng.normal(0, click_noise_px, (n_points, 2))
    out.clicks["left_right"] = ClickSet(("x1", "y1", "x2", "y2"), np.hstack([left_pts, right_pts]))
    out.truth = {
        "kind": "panorama",
        "seed": seed,
        "views": {n: c.to_dict() for n, c in cams.items()},
        "exposure": exposure,
        "yaw_deg": world.pano_yaw_deg,
        "pitch_deg": world.pano_pitch_deg,
        "vignetting": VIGNETTING,
        "H_left_from_right": H.tolist(),
        "ideal_canvas_offset": [int(lo[0]), int(lo[1])],
        "note": "panorama_ideal.png is the skyline on the mosaic canvas in left's pixels: canvas (u, v) = left (u + ox, v + oy)",
    }
    return out
