"""The room the renderer draws: the seed 000 reference world, or one generated from a seed.

A :class:`FloorWorld` holds everything about Floor-E's room that is not the camera's sensor: the
floor's colours, the light, the robot's camera poses (``floor1..3``, ``floor6``, ``floor7``),
the objects on the cluttered floor, the world frame of §3.3, the calibration boards' poses and
the panorama's turn. The render stages build one with :func:`make_world` and write it into the
truth, so every number a stage is scored against comes from it.

``reference`` is one fixed room, the one the default deliverables show. ``generated`` draws a
room from the seed (:func:`generate_world`): three to eight solids of random kinds, sizes and
colours (now and then the floor's own colour, now and then touching another), zero to two
sheets of paper, camera heights and tilts within Floor-E's range, floor colours, the light, the
boards' poses and the panorama's turn. The draw is checked against the cameras that will see it
(objects inside both cluttered views, boards fully visible, enough bare floor to click on), so
a generated room is always renderable; it is not checked for being easy.

Floor metres, ``z`` up (:mod:`pipeline.render.floore`). The tile size is the scene's
``tile_size_m`` (the stages are told it, as a user measures their own floor); the sweep
benchmark draws it per world with :func:`generated_tile_size`.
"""

from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass

import numpy as np

from pipeline.common.camera import PinholeCamera, intrinsics, look_at, project_points

#: The board lying on the floor in check_ext: its face sits this far above the floor (paper on card).
EXT_LIFT_M = 0.001

#: the render config's values: the reference room and a generated one
WORLD_KINDS = ("reference", "generated")


@dataclass(frozen=True)
class ObjectSpec:
    """An object on the floor; ``footprint`` is (x0, x1, y0, y1) for boxes and sheets or
    (cx, cy, r) for cylinders, floor metres."""

    name: str
    kind: str  # box, cylinder, flat
    footprint: tuple[float, ...]
    height_m: float
    color_srgb: tuple[float, float, float]

    def bounds(self) -> tuple[float, float, float, float]:
        """The footprint's bounding rectangle ``(x0, x1, y0, y1)``."""
        if self.kind == "cylinder":
            cx, cy, r = self.footprint
            return (cx - r, cx + r, cy - r, cy + r)
        return tuple(self.footprint)  # type: ignore[return-value]

    def corners_3d(self) -> np.ndarray:
        """The eight corners of the bounding box ``(8, 3)``: what must be in view."""
        x0, x1, y0, y1 = self.bounds()
        return np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (0.0, self.height_m)])


@dataclass(frozen=True)
class FloorWorld:
    """Floor-E's room. Views are ``name -> (eye, target)`` in floor metres; held poses are
    :data:`pipeline.render.board.HELD_POSES`'s tuples; ``pano_yaw_deg`` the two panorama shots'
    headings and ``pano_exposure`` their exposures."""

    kind: str
    floor_views: dict
    clutter_views: dict
    clutter: tuple[ObjectSpec, ...]
    world_origin_tile: tuple[int, int]
    floor_base_srgb: tuple[float, float, float]
    floor_grout_srgb: tuple[float, float, float]
    grout_m: float
    light_position: tuple[float, float, float]
    light_intensity: float
    ambient: float
    held_poses: tuple
    ext_origin_floor: tuple[float, float]
    ext_yaw_deg: float
    pano_yaw_deg: dict
    pano_pitch_deg: float
    pano_exposure: dict

    @property
    def views(self) -> dict:
        return {**self.floor_views, **self.clutter_views}

    def camera(self, name: str, width: int, height: int, focal_px: float, dist=None) -> PinholeCamera:
        """Floor-E's camera at view ``name``, with lens distortion ``dist`` (``None`` = ideal)."""
        return view_camera(self.views[name], width, height, focal_px, dist)

    def ext_origin(self) -> np.ndarray:
        """Floor position (metres) of the origin of the board lying on the floor in check_ext,
        its face :data:`EXT_LIFT_M` above the floor."""
        return np.array([self.ext_origin_floor[0], self.ext_origin_floor[1], EXT_LIFT_M])

    def ext_rotation(self) -> np.ndarray:
        """``R_world_from_board`` of the board lying on the floor in check_ext (a turn about z)."""
        a = np.radians(self.ext_yaw_deg)
        return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        """The world as plain JSON values (written into the truth)."""
        d = asdict(self)
        d["clutter"] = [asdict(o) for o in self.clutter]
        return d


def floore_intrinsics(width: int, height: int, focal_px: float) -> np.ndarray:
    """Floor-E's ``K``: the principal point a few pixels off the centre, as a real lens's is."""
    scale = width / 640.0
    return intrinsics(focal_px, focal_px, (width - 1) / 2 + 3.0 * scale, (height - 1) / 2 - 2.0 * scale)


def view_camera(view, width: int, height: int, focal_px: float, dist=None) -> PinholeCamera:
    """Floor-E's camera at ``view = (eye, target)``."""
    eye, target = view
    R, t = look_at(np.asarray(eye, float), target)
    return PinholeCamera(K=floore_intrinsics(width, height, focal_px), R=R, t=t, width=width, height=height, dist=dist)


def _reference() -> FloorWorld:
    from pipeline.render.board import HELD_POSES

    return FloorWorld(
        kind="reference",
        # camera centres and look-at targets: 0.5 to 0.62 m above the floor, looking down and forward
        floor_views={
            "floor1": ((1.15, -0.30, 0.55), (1.22, 0.35, 0.0)),
            "floor2": ((0.80, -0.40, 0.58), (0.95, 0.30, 0.0)),
            "floor3": ((1.30, -0.30, 0.50), (1.02, 0.36, 0.0)),
        },
        clutter_views={
            "floor6": ((0.95, -0.55, 0.62), (1.00, 0.55, 0.0)),
            "floor7": ((1.30, -0.50, 0.60), (1.02, 0.58, 0.0)),
        },
        # five solids of different shapes, colours and heights, and one flat sheet of paper
        clutter=(
            ObjectSpec("red_box", "box", (0.52, 0.72, 0.58, 0.72), 0.12, (0.75, 0.12, 0.10)),
            ObjectSpec("blue_can", "cylinder", (1.02, 0.98, 0.05), 0.28, (0.12, 0.25, 0.70)),
            ObjectSpec("green_crate", "box", (1.30, 1.50, 0.50, 0.64), 0.20, (0.15, 0.55, 0.20)),
            ObjectSpec("yellow_tin", "cylinder", (0.70, 1.22, 0.07), 0.08, (0.90, 0.75, 0.10)),
            ObjectSpec("purple_pillar", "box", (0.30, 0.42, 1.10, 1.22), 0.38, (0.45, 0.18, 0.55)),
            ObjectSpec("paper", "flat", (0.86, 1.16, 0.28, 0.49), 0.0005, (0.96, 0.96, 0.94)),
        ),
        world_origin_tile=(2, 1),
        floor_base_srgb=(0.78, 0.72, 0.62),
        floor_grout_srgb=(0.40, 0.39, 0.37),
        grout_m=0.006,
        light_position=(1.2, 1.0, 2.4),
        light_intensity=4.0,
        ambient=0.30,
        held_poses=HELD_POSES,
        ext_origin_floor=(0.70, -0.05),
        ext_yaw_deg=0.0,
        # with a 70-degree lens a turn of 30 degrees overlaps the shots by about half
        pano_yaw_deg={"left": -15.0, "right": 15.0},
        pano_pitch_deg=0.0,
        pano_exposure={"left": 1.0, "right": 0.78},
    )


REFERENCE = _reference()


def make_world(kind: str, seed: int, width: int, height: int, focal_px: float, dist=None, tile_size_m: float = 0.31):
    """The room of a render config: :data:`REFERENCE`, or :func:`generate_world` for the seed."""
    if kind == "reference":
        return REFERENCE
    if kind == "generated":
        return generate_world(seed, width=width, height=height, focal_px=focal_px, dist=dist, tile_size_m=tile_size_m)
    raise ValueError(f"render.world: expected one of {', '.join(WORLD_KINDS)}, got {kind!r}")


def generated_tile_size(seed: int) -> float:
    """The tile size (m) the sweep gives generated world ``seed``: 0.20 to 0.45 m, rounded to mm."""
    return round(float(np.random.default_rng([seed, 9100]).uniform(0.20, 0.45)), 3)


# --- the generator -----------------------------------------------------------------------------

#: how many draws a part of the room may take before the generator gives up (a bug, not bad luck:
#: every part is drawn from ranges where most draws succeed)
_TRIES = 400
_PALETTE_NAMES = ("red", "orange", "yellow", "lime", "green", "teal", "cyan", "blue", "violet", "magenta")


def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    return tuple(round(float(c), 4) for c in colorsys.hsv_to_rgb(h % 1.0, s, v))  # type: ignore[return-value]


def _view(rng, target_xy, heading_deg, ground_m, height_m):
    """``(eye, target)`` of a camera ``ground_m`` behind ``target_xy`` along ``heading_deg``."""
    a = np.radians(heading_deg)
    tx, ty = target_xy
    eye = (round(tx - ground_m * np.cos(a), 4), round(ty - ground_m * np.sin(a), 4), round(height_m, 4))
    return eye, (round(float(tx), 4), round(float(ty), 4), 0.0)


def _inside(cam: PinholeCamera, pts: np.ndarray, margin_px: float) -> bool:
    xy = project_points(cam, pts)
    return bool(
        np.all(np.isfinite(xy))
        and np.all((xy >= margin_px) & (xy <= np.array([cam.width - 1, cam.height - 1]) - margin_px))
    )


def _hull_covers(cam: PinholeCamera, obj: ObjectSpec, pts_world: np.ndarray, pad_px: float) -> np.ndarray:
    """Which of ``pts_world`` the object's projected bounding box covers in ``cam`` (within ``pad_px``)."""
    import cv2

    hull = cv2.convexHull(project_points(cam, obj.corners_3d()).astype(np.float32))
    xy = project_points(cam, pts_world)
    return np.array([cv2.pointPolygonTest(hull, (float(x), float(y)), True) >= -pad_px for x, y in xy])


#: bare-floor tile corners floor6 and floor7 must both show: twice the default's 12 clicks
MIN_BARE_CORNERS = 24


def _keeps_clear(obj, placed, cam6, cam7, board_pts, floor_corners, scale) -> bool:
    """Whether solid ``obj`` may join ``placed``: the board's corners stay visible in check_ext
    (floor6's camera), every solid's top stays in sight in both views (objects may hide each
    other's sides, not each other), and at least :data:`MIN_BARE_CORNERS` tile corners stay bare."""
    pad = 3 * scale
    if _hull_covers(cam6, obj, board_pts, pad).any():
        return False
    solids = [o for o in placed if o.kind != "flat"]
    for cam in (cam6, cam7):
        for other in solids:
            if _hull_covers(cam, obj, _top(other), pad).any() or _hull_covers(cam, other, _top(obj), pad).any():
                return False
    bare = np.ones(len(floor_corners), dtype=bool)
    for cam in (cam6, cam7):
        for o in (*solids, obj):
            bare &= ~_hull_covers(cam, o, floor_corners, 4 * scale)
    return int(bare.sum()) >= MIN_BARE_CORNERS


def _top(o: ObjectSpec) -> np.ndarray:
    x0, x1, y0, y1 = o.bounds()
    return np.array([[(x0 + x1) / 2, (y0 + y1) / 2, o.height_m]])


def _gap(a: ObjectSpec, b: ObjectSpec) -> float:
    """Distance (m) between two footprints' bounding rectangles (0 where they touch or overlap)."""
    ax0, ax1, ay0, ay1 = a.bounds()
    bx0, bx1, by0, by1 = b.bounds()
    dx = max(bx0 - ax1, ax0 - bx1, 0.0)
    dy = max(by0 - ay1, ay0 - by1, 0.0)
    return float(np.hypot(dx, dy))


def _overlap(a: ObjectSpec, b: ObjectSpec) -> bool:
    ax0, ax1, ay0, ay1 = a.bounds()
    bx0, bx1, by0, by1 = b.bounds()
    return ax0 < bx1 and bx0 < ax1 and ay0 < by1 and by0 < ay1


def generate_world(
    seed: int, *, width: int = 640, height: int = 480, focal_px: float = 460.0, dist=None, tile_size_m: float = 0.31
) -> FloorWorld:
    """A room drawn from ``seed`` and checked against the cameras (``width`` x ``height``,
    ``focal_px``, lens ``dist``) that will see it.

    Raises
    ------
    RuntimeError
        When a part of the room cannot be placed in :data:`_TRIES` draws.
    """
    from pipeline.render.board import BoardSpec

    from pipeline.common.tiles import visible_tile_corners

    rng = np.random.default_rng([seed, 9000])
    scale = width / 640.0
    margin = 10.0 * scale

    # the floor: a tile colour (mostly low saturation), grout darker or lighter than it
    hue = rng.uniform(0, 1)
    base = _hsv(hue, rng.uniform(0.03, 0.35), rng.uniform(0.50, 0.85))
    vb = max(base)
    grout_v = vb * rng.uniform(0.45, 0.65) if rng.uniform() < 0.75 else min(0.97, vb * rng.uniform(1.12, 1.25))
    grout = _hsv(hue + rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.12), grout_v)
    grout_m = round(float(rng.uniform(0.004, 0.008)), 4)
    light = (round(rng.uniform(0.5, 1.6), 3), round(rng.uniform(0.1, 1.5), 3), round(rng.uniform(2.0, 2.8), 3))

    def camera(views, name):
        return view_camera(views[name], width, height, focal_px, dist)

    # floor1..3: floor2 and floor3 see one floor area from headings 20-40 degrees apart
    for _ in range(_TRIES):
        t2 = (rng.uniform(0.8, 1.2), rng.uniform(0.2, 0.5))
        h2 = rng.uniform(60, 120)
        h3 = h2 + rng.choice([-1, 1]) * rng.uniform(20, 40)
        t3 = (t2[0] + rng.normal(0, 0.06), t2[1] + rng.normal(0, 0.06))
        floor_views = {
            "floor1": _view(rng, (rng.uniform(0.9, 1.4), rng.uniform(0.2, 0.5)), rng.uniform(60, 120), rng.uniform(0.55, 0.8), rng.uniform(0.40, 0.62)),
            "floor2": _view(rng, t2, h2, rng.uniform(0.6, 0.85), rng.uniform(0.42, 0.62)),
            "floor3": _view(rng, t3, h3, rng.uniform(0.6, 0.85), rng.uniform(0.42, 0.62)),
        }  # fmt: skip
        ij, _ = visible_tile_corners([camera(floor_views, "floor2"), camera(floor_views, "floor3")], tile_size_m, 12 * scale)
        if len(ij) >= 30:
            break
    else:
        raise RuntimeError(f"generated world {seed}: floor2 and floor3 share too few tile corners")

    # floor6, floor7: the cluttered floor from two places, headings 10-30 degrees apart
    for _ in range(_TRIES):
        t6 = (rng.uniform(0.8, 1.2), rng.uniform(0.4, 0.7))
        h6 = rng.uniform(70, 110)
        side = rng.choice([-1, 1])
        clutter_views = {
            "floor6": _view(rng, t6, h6, rng.uniform(0.95, 1.2), rng.uniform(0.45, 0.65)),
            "floor7": _view(
                rng, (t6[0] + rng.normal(0, 0.05), t6[1] + rng.normal(0, 0.05)), h6 + side * rng.uniform(10, 30),
                rng.uniform(0.95, 1.2), rng.uniform(0.45, 0.65),
            ),
        }  # fmt: skip
        eye6, eye7 = np.array(clutter_views["floor6"][0]), np.array(clutter_views["floor7"][0])
        if 0.15 <= np.linalg.norm((eye6 - eye7)[:2]) <= 0.6:  # a baseline for parallax, like the seed's 0.36 m
            break
    else:
        raise RuntimeError(f"generated world {seed}: no baseline of 0.15 to 0.6 m between floor6 and floor7")
    cam6, cam7 = camera(clutter_views, "floor6"), camera(clutter_views, "floor7")

    # the board lying on the floor in check_ext: fully in floor6's view, its centre 0.4-0.7 m
    # ahead of the camera on the floor (as near as the seed's), where its squares are large
    # enough to be found
    spec = BoardSpec()
    bx0, bx1, by0, by1 = spec.extent()
    centre_board = np.array([(bx0 + bx1) / 2, (by0 + by1) / 2, 0.0])
    for _ in range(_TRIES):
        yaw = rng.uniform(-25, 25)
        reach, bearing = rng.uniform(0.4, 0.7), np.radians(h6 + rng.uniform(-20, 20))
        a = np.radians(yaw)
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        centre = eye6[:2] + reach * np.array([np.cos(bearing), np.sin(bearing)])
        origin = centre - (Rz @ centre_board)[:2]
        ext = np.array([[x, y, 0.0] for x in (bx0, bx1) for y in (by0, by1)]) @ Rz.T + [origin[0], origin[1], 0.001]
        xy = project_points(cam6, ext)
        if _inside(cam6, ext, 2 * margin) and np.all(xy[:, 1] > 0.45 * height):
            break
    else:
        raise RuntimeError(f"generated world {seed}: no place for the board in floor6's view")
    board_pts = spec.object_points() @ Rz.T + [origin[0], origin[1], 0.001]
    board_box = ObjectSpec("board", "flat", (ext[:, 0].min(), ext[:, 0].max(), ext[:, 1].min(), ext[:, 1].max()), 0.0, (1, 1, 1))

    # the objects: 3 to 8 solids and 0 to 2 sheets, inside both cluttered views
    ij, _ = visible_tile_corners([cam6, cam7], tile_size_m, 12 * scale)
    floor_corners = np.column_stack([ij * tile_size_m, np.zeros(len(ij))])
    n_solids, n_sheets = int(rng.integers(3, 9)), int(rng.integers(0, 3))
    placed: list[ObjectSpec] = []
    for k in range(n_solids + n_sheets):
        flat = k >= n_solids
        solids = [o for o in placed if o.kind != "flat"]
        # now and then a solid stands against another (touching objects, one blob in a difference)
        against_one = not flat and solids and rng.uniform() < 0.12
        for _ in range(_TRIES):
            against = solids[int(rng.integers(len(solids)))] if against_one else None
            obj = _draw_object(rng, k, flat, base, t6, against)
            if not (_inside(cam6, obj.corners_3d(), margin) and _inside(cam7, obj.corners_3d(), margin)):
                continue
            if _overlap(obj, board_box) or _gap(obj, board_box) < 0.03:
                continue
            if any(_overlap(obj, o) for o in placed):
                continue
            if any(_gap(obj, o) < 0.04 for o in placed if o is not against):
                continue
            if not flat and not _keeps_clear(obj, placed, cam6, cam7, board_pts, floor_corners, scale):
                continue
            placed.append(obj)
            break
        else:
            raise RuntimeError(f"generated world {seed}: no free place in both cluttered views for object {k + 1}")
    clutter = tuple(placed)
    world_origin = _origin_tile(cam6, tile_size_m, width, height)

    # the held boards and the panorama draw from streams of their own: they depend on the seed
    # and the camera, not on the tile size or the room
    rng_boards = np.random.default_rng([seed, 9002])
    held = tuple(_held_pose(rng_boards, seed, k, spec, width, height, focal_px, dist, margin) for k in range(8))

    world = FloorWorld(
        kind="generated",
        floor_views=floor_views,
        clutter_views=clutter_views,
        clutter=clutter,
        world_origin_tile=world_origin,
        floor_base_srgb=base,
        floor_grout_srgb=grout,
        grout_m=grout_m,
        light_position=light,
        light_intensity=round(float(rng.uniform(3.5, 4.5)), 3),
        ambient=round(float(rng.uniform(0.25, 0.38)), 3),
        held_poses=held,
        ext_origin_floor=(round(float(origin[0]), 4), round(float(origin[1]), 4)),
        ext_yaw_deg=round(float(yaw), 3),
        **generated_panorama(seed),
    )
    return world


def _draw_object(rng, k: int, flat: bool, floor_srgb, centre_xy, against: ObjectSpec | None = None) -> ObjectSpec:
    """One object near ``centre_xy``: a box, a cylinder or (``flat``) a sheet of paper; with
    ``against`` a solid standing flush against one side of that one."""
    cx, cy = centre_xy[0] + rng.uniform(-0.6, 0.6), centre_xy[1] + rng.uniform(-0.45, 0.6)
    if flat:
        w, d = (0.21, 0.297) if rng.uniform() < 0.5 else (rng.uniform(0.1, 0.25), rng.uniform(0.1, 0.3))
        if rng.uniform() < 0.5:
            w, d = d, w
        white = rng.uniform() < 0.6
        color = _hsv(rng.uniform(0, 1), 0.03, 0.95) if white else _hsv(rng.uniform(0, 1), rng.uniform(0.3, 0.6), rng.uniform(0.7, 0.95))
        return ObjectSpec(f"sheet_{k}", "flat", _box(cx, cy, w, d), 0.0005, color)
    if rng.uniform() < 0.06:  # the floor's own colour: only its shape and shading tell it apart
        color, name = tuple(float(c) for c in floor_srgb), "floor_coloured"
    else:
        h = rng.uniform(0, 1)
        color = _hsv(h, rng.uniform(0.5, 0.9), rng.uniform(0.45, 0.9))
        name = _PALETTE_NAMES[int(h * len(_PALETTE_NAMES)) % len(_PALETTE_NAMES)]
    height = round(float(np.exp(rng.uniform(np.log(0.05), np.log(0.40)))), 3)
    box = rng.uniform() < 0.5
    w, d = (rng.uniform(0.06, 0.22), rng.uniform(0.06, 0.22)) if box else (2 * rng.uniform(0.03, 0.08),) * 2
    if against is not None:  # flush against a random side, 0-3 mm apart, overlapping along it
        ax0, ax1, ay0, ay1 = against.bounds()
        side, gap = int(rng.integers(4)), rng.uniform(0.0, 0.003)
        along_x, along_y = rng.uniform(ax0, ax1), rng.uniform(ay0, ay1)
        cx, cy = {
            0: (ax0 - gap - w / 2, along_y), 1: (ax1 + gap + w / 2, along_y),
            2: (along_x, ay0 - gap - d / 2), 3: (along_x, ay1 + gap + d / 2),
        }[side]  # fmt: skip
    if box:
        return ObjectSpec(f"{name}_box_{k}", "box", _box(cx, cy, w, d), height, color)
    return ObjectSpec(f"{name}_can_{k}", "cylinder", (round(cx, 4), round(cy, 4), round(w / 2, 4)), height, color)


def _box(cx, cy, w, d) -> tuple[float, float, float, float]:
    return (round(cx - w / 2, 4), round(cx + w / 2, 4), round(cy - d / 2, 4), round(cy + d / 2, 4))


def generated_panorama(seed: int) -> dict:
    """The panorama of generated world ``seed`` (the :class:`FloorWorld` fields ``pano_*``):
    a turn of 20 to 36 degrees about a heading within 8 degrees of north, a pitch within 3
    degrees, the right shot 0.7 to 0.95 times as bright. It has a stream of its own, so it
    depends on the seed alone (the panorama's render job knows no tile size or camera)."""
    rng = np.random.default_rng([seed, 9001])
    turn = rng.uniform(20, 36)
    centre = rng.uniform(-8, 8)
    return {
        "pano_yaw_deg": {"left": round(centre - turn / 2, 3), "right": round(centre + turn / 2, 3)},
        "pano_pitch_deg": round(float(rng.uniform(-3, 3)), 3),
        "pano_exposure": {"left": 1.0, "right": round(float(rng.uniform(0.7, 0.95)), 3)},
    }


def _origin_tile(cam6: PinholeCamera, tile_size_m: float, width: int, height: int) -> tuple[int, int]:
    """The tile corner nearest the floor point seen at (0.5 w, 0.8 h) of floor6: the world
    origin lies on the near floor, as in floor6_world.jpg."""
    from pipeline.common.camera import pixel_rays

    d = pixel_rays(cam6, np.array([[0.5 * width, 0.8 * height]]))[0]
    c = cam6.center
    p = c - d * c[2] / d[2]
    return (int(np.rint(p[0] / tile_size_m)), int(np.rint(p[1] / tile_size_m)))


def _held_pose(rng, seed, k, spec, width, height, focal_px, dist, margin):
    """Board pose ``k`` of check1..8 in :data:`HELD_POSES`'s form: the first frontal, the others
    tilted 25-45 degrees about alternating axes, off-centre towards the image's corners, every
    corner of the board (margin included) in the image."""
    from pipeline.render.board import held_pose_in_camera

    cam = PinholeCamera(K=floore_intrinsics(width, height, focal_px), R=np.eye(3), t=np.zeros(3), width=width, height=height, dist=dist)
    bx0, bx1, by0, by1 = spec.extent()
    outline = np.array([[x, y, 0.0] for x in (bx0, bx1) for y in (by0, by1)])
    for _ in range(_TRIES):
        d = rng.uniform(0.27, 0.37)
        if k == 0:
            tilt = (rng.uniform(-8, 8), rng.uniform(-8, 8))
            offset = (rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02))
        else:
            a, b = rng.uniform(25, 45) * rng.choice([-1, 1]), rng.uniform(0, 30) * rng.choice([-1, 1])
            tilt = (a, b) if k % 2 else (b, a)
            offset = (rng.uniform(0.05, 0.09) * rng.choice([-1, 1]), rng.uniform(0.03, 0.06) * rng.choice([-1, 1]))
        roll = rng.uniform(-30, 30) if k != 7 else rng.uniform(60, 100)
        pose = (round(d, 4), round(tilt[0], 2), round(tilt[1], 2), round(roll, 2), round(offset[0], 4), round(offset[1], 4))
        R, t = held_pose_in_camera(spec, pose)
        if _inside(cam, outline @ R.T + t, margin):
            return pose
    raise RuntimeError(f"generated world {seed}: no pose of board {k + 1} keeps the whole board in view")
