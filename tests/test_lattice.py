"""The tile lattice of a floor photograph (pipeline.vision.lattice, correspondences.floor2_tiles:
auto): corners against a floor warped by a known homography, both grout polarities, the
rendered world's seeds 0-9 against the clicks' squareness, and refusals."""

from __future__ import annotations

import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from pipeline.stages.correspondences import TileLatticeConfig
from pipeline.vision.lattice import LatticeNotFoundError, find_tile_lattice

SETTINGS = TileLatticeConfig().settings()  # the config's defaults

TILE_PX = 60  # tile side on the flat floor texture


def _floor_texture(n: int, grout: int, dark: bool, rng, aspect: float = 1.0) -> np.ndarray:
    """``n`` x ``n`` tiles seen from straight above (``aspect``: their height over their width,
    1 for squares), grout lines ``grout`` px wide, tiles of slightly varied shade with
    sensor-like noise; the texture is square."""
    size = n * TILE_PX
    th = TILE_PX * aspect
    img = np.zeros((size, size, 3), np.float32)
    for i in range(n):
        for j in range(int(np.ceil(size / th))):
            img[int(j * th):int((j + 1) * th), i * TILE_PX:(i + 1) * TILE_PX] = 170 + rng.uniform(-12, 12)
    colour = 70.0 if dark else 235.0
    for k in range(n + 1):
        a, b = k * TILE_PX - grout // 2, k * TILE_PX + (grout + 1) // 2
        img[:, max(a, 0):b] = colour
    for k in range(int(size / th) + 1):
        c = int(round(k * th))
        img[max(c - grout // 2, 0):c + (grout + 1) // 2, :] = colour
    img += rng.normal(0, 2.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _perspective(texture: np.ndarray) -> np.ndarray:
    """``H`` (image from texture pixels): the flat floor seen obliquely by a 640 x 480 camera,
    the texture reaching beyond the image on every side (no edge of it is seen)."""
    s = texture.shape[0]
    src = np.float32([[0, 0], [s, 0], [s, s], [0, s]])
    dst = np.float32([[80, -60], [560, -60], [900, 620], [-260, 620]])
    return cv2.getPerspectiveTransform(src, dst).astype(np.float64)


def _view(dark: bool, rng, aspect: float = 1.0):
    tex = _floor_texture(12, 5, dark, rng, aspect)
    H = _perspective(tex)
    img = cv2.warpPerspective(tex, H, (640, 480), flags=cv2.INTER_AREA, borderValue=(90, 90, 90))
    return img, H


def _corner_errors(lat, H) -> np.ndarray:
    """Pixel distance of each reported corner from where the known homography puts its
    texture corner, the lattice's indices tied to the texture's by the one grid symmetry and
    shift that fits them (an integer map; the frame is the lattice's own)."""
    truth_ij = cv2.perspectiveTransform(lat.xy.reshape(-1, 1, 2), np.linalg.inv(H)).reshape(-1, 2) / TILE_PX
    A = np.column_stack([lat.ij, np.ones(len(lat.ij))])
    M, *_ = np.linalg.lstsq(A, np.round(truth_ij), rcond=None)
    assert np.allclose(M, np.round(M), atol=1e-6), "the lattice's indices are not a grid symmetry of the texture's"
    ideal = (A @ np.round(M)) * TILE_PX
    return np.linalg.norm(cv2.perspectiveTransform(ideal.reshape(-1, 1, 2), H).reshape(-1, 2) - lat.xy, axis=1)


@pytest.mark.parametrize("dark", [True, False], ids=["dark grout", "light grout"])
def test_corners_where_the_known_homography_puts_them(rng, dark):
    img, H = _view(dark, rng)
    lat = find_tile_lattice(img, SETTINGS)
    assert lat.grout == ("dark" if dark else "light")
    assert len(lat.xy) >= 40
    err = _corner_errors(lat, H)
    assert np.sqrt(np.mean(err**2)) < 0.3 and err.max() < 0.8, err.max()


def test_lattice_indices_grow_right_and_up_the_image(rng):
    """The convention: ``i`` grows to the image's right, ``j`` up it, and (0, 0) is the corner
    nearest the bottom centre."""
    img, _ = _view(True, rng)
    lat = find_tile_lattice(img, SETTINGS)
    by = {tuple(k): p for k, p in zip(lat.ij.tolist(), lat.xy)}
    assert (0, 0) in by
    assert by[(1, 0)][0] > by[(0, 0)][0] and by[(0, 1)][1] < by[(0, 0)][1]
    bottom = lat.xy[lat.xy[:, 1] > lat.xy[:, 1].max() - 40]
    centre = bottom[np.argmin(np.abs(bottom[:, 0] - np.median(bottom[:, 0])))]
    assert np.linalg.norm(by[(0, 0)] - centre) < 2 * TILE_PX


def test_rectangular_tiles_are_refused(rng):
    """Tiles of 2 x 3: a homography maps their grid onto a square one exactly, so the fit
    alone cannot tell; the camera (square pixels, centred principal point) can."""
    img, _ = _view(True, rng, aspect=1.5)
    with pytest.raises(LatticeNotFoundError, match="not square"):
        find_tile_lattice(img, SETTINGS)


def test_no_lattice_in_a_plain_floor_is_refused(rng):
    img = np.clip(rng.normal(150, 3, (480, 640, 3)), 0, 255).astype(np.uint8)
    with pytest.raises(LatticeNotFoundError, match="needed"):
        find_tile_lattice(img, SETTINGS)


def test_one_family_of_lines_is_refused(rng):
    """Stripes (one family of parallel lines) are not a grid of tiles."""
    img = np.full((480, 640, 3), 170, np.uint8)
    for x in range(20, 640, 60):
        img[:, x : x + 4] = 60
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    with pytest.raises(LatticeNotFoundError):
        find_tile_lattice(img, SETTINGS)


@pytest.fixture(scope="module")
def seeds_0_to_9():
    """floor2 of the default world at 640 x 480, seeds 0-9 (one sample per pixel, through JPEG
    as the render stage writes it), with its true camera."""
    from pipeline.render.floore import floor_scene
    from pipeline.render.raycast import SensorModel, render_image
    from pipeline.render.world import REFERENCE
    from pipeline.stages.render_scene import RenderConfig

    r = RenderConfig()
    out = {}
    for seed in range(10):
        cam = REFERENCE.camera("floor2", r.image_width, r.image_height, r.focal_px, r.distortion)
        sensor = SensorModel(vignetting=r.vignetting, noise_sigma=r.noise_sigma, supersample=1)
        img, _ = render_image(floor_scene(0.31, seed, REFERENCE), cam, sensor, np.random.default_rng([seed, 1000]))
        _, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, r.jpeg_quality])
        out[seed] = (cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1], cam)
    return out


def _squareness(xy, ij, cam) -> float:
    """Tile squareness (pipeline.vision.scoring) of the true tile corners in view, rectified by
    the overhead view fitted to ``xy, ij``: the overhead stage's own score."""
    from pipeline.common.projective import apply_homography
    from pipeline.common.tiles import visible_tile_corners
    from pipeline.vision.overhead import fit_top_view
    from pipeline.vision.scoring import tile_squareness

    view = fit_top_view(xy, ij, tile_size_m=0.31, px_per_m=400.0, margin_m=0.31, max_pixels=40_000_000)
    t_ij, (t_xy,) = visible_tile_corners([cam], 0.31, 0.0, 15)
    rect = apply_homography(view.H_top_from_img, t_xy)
    return tile_squareness({(int(i), int(j)): p for (i, j), p in zip(t_ij, rect)})[0]


def test_seeds_0_to_9_tiles_as_square_as_the_clicks(seeds_0_to_9):
    """#15's goal: the lattice's overhead view at least as square as the clicked tiles' (0.011
    on the default build, `overhead.json`) on every seed, and on average over the seeds at
    least as square as the renderer's own simulated clicks of each (12 clicks of 0.5 px)."""
    from pipeline.render.floore import simulate_clicks
    from pipeline.stages.render_scene import RenderConfig

    r = RenderConfig()
    auto, clicked = {}, {}
    for seed, (img, cam) in seeds_0_to_9.items():
        lat = find_tile_lattice(img, SETTINGS)
        auto[seed] = _squareness(lat.xy, lat.ij, cam)
        ij, (pt,) = simulate_clicks([cam], 0.31, r.n_clicks, r.click_noise_px, r.click_margin_px, np.random.default_rng([seed, 1]))
        clicked[seed] = _squareness(pt, ij, cam)
    assert max(auto.values()) <= 0.011, auto
    # the focal length that makes the tiles square is the camera's (the renderer's K)
    for seed, (img, cam) in seeds_0_to_9.items():
        assert find_tile_lattice(img, SETTINGS).focal_px == pytest.approx(cam.K[0, 0], rel=0.03), seed
    assert np.mean(list(auto.values())) <= np.mean(list(clicked.values())), (auto, clicked)


def test_stage_without_a_lattice_names_the_photograph(tmp_path, rng):
    """correspondences.floor2_tiles: auto on a floor2 without grout: the overhead stage stops,
    naming the file, what was found and what to do instead, and writes nothing."""
    from pipeline import io
    from pipeline.workflow.registry import stages
    from pipeline.workflow.job import make_job

    plain = np.clip(rng.normal(150, 3, (240, 320, 3)), 0, 255).astype(np.uint8)
    io.write_image(tmp_path / "floor2.jpg", plain)
    outputs = {"top": tmp_path / "out" / "top.jpg", "metrics": tmp_path / "out" / "m.json", "rrd": tmp_path / "out" / "r.rrd"}
    job = make_job(stages()["overhead"], "t", {"floor2": tmp_path / "floor2.jpg"}, outputs,
                   config={"correspondences": {"floor2_tiles": "auto"}}, scene_fields={"tile_size_m": 0.31})  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "pipeline.workflow.run", job], capture_output=True, text=True, env=dict(os.environ, CI="1"))
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert "floor2.jpg" in last and "no tile lattice" in last and "floor2_tiles.csv" in last, last
    assert not any(p.exists() for p in outputs.values())


@pytest.mark.parametrize("mirror", [False, True])
def test_similarity_onto_recovers_a_known_one(rng, mirror):
    """Points moved by a known similarity (turn, scale, shift, and a mirror) give it back."""
    from pipeline.vision.lattice import similarity_onto

    src = rng.uniform(-3, 3, (24, 2))
    a, s = np.radians(27.0), 0.31
    R = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    if mirror:
        R = R @ np.diag([1.0, -1.0])
    dst = src @ R.T + [0.4, -1.2]
    S, res = similarity_onto(src, dst)
    np.testing.assert_allclose(S[:2, :2], R, atol=1e-12)
    np.testing.assert_allclose(S[:2, 2], [0.4, -1.2], atol=1e-12)
    assert res < 1e-12
