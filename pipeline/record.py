"""Every Rerun call of the pipeline.

One application id for the whole pipeline and one recording id per scene, so that the
recordings of all stages of a scene open in the viewer as one recording
(``rerun results/<scene>/recordings/*.rrd``). Entity paths are ``/<stage>/<view>/image``,
``/<stage>/<view>/image/<points>`` for 2-D data and ``/world/...`` for the 3-D world, with
cameras at ``/world/camera/<view>`` so that an image logged under a camera's pinhole lands in
its frustum.

Each recording is written to a temporary file and renamed when the stage finishes, with its
footer (``disconnect()``), so ``rerun rrd verify`` passes on every file the pipeline leaves.
"""

from __future__ import annotations

import contextlib
import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipeline.common.camera import PinholeCamera
from pipeline.io import atomic_path, to_bgr

APPLICATION_ID = "floore_pipeline"

COLORS = {
    "observed": (255, 200, 0),
    "predicted": (0, 200, 255),
    "truth": (0, 255, 0),
    "error": (255, 60, 60),
    "grid": (120, 120, 120),
}


@contextlib.contextmanager
def recording(path: str | Path, *, scene: str, stage: str, blueprint: rrb.Blueprint | None = None):
    """Open a recording stream that is saved to ``path`` when the block succeeds."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=scene)
    with atomic_path(path) as tmp:
        rec.save(tmp, default_blueprint=blueprint)
        rec.send_recording_name(f"{scene}")
        rec.log(f"/{stage}", rr.TextDocument(f"stage {stage} of scene {scene}"), static=True)
        try:
            yield rec
        finally:
            rec.disconnect()


#: RGB images of more pixels than this are logged JPEG-encoded (``ENCODED_JPEG_QUALITY``): raw,
#: a 12-megapixel photograph took 4 s to write and 31 MB of the recording; encoded, 0.3 s and
#: about 1-3 MB. Smaller ones (the default world's 640 x 480) are logged as they are
ENCODE_ABOVE_PX = 2_000_000
ENCODED_JPEG_QUALITY = 95


def _image(image: np.ndarray):
    """The archetype that shows ``image`` (RGB uint8, or grey): raw, or a JPEG if it is large."""
    image = np.asarray(image)
    if image.shape[0] * image.shape[1] <= ENCODE_ABOVE_PX or image.dtype != np.uint8:
        return rr.Image(image)
    import cv2

    ok, buf = cv2.imencode(".jpg", to_bgr(image), [cv2.IMWRITE_JPEG_QUALITY, ENCODED_JPEG_QUALITY])
    if not ok:  # pragma: no cover - OpenCV encodes any 8-bit image
        return rr.Image(image)
    return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")


def log_image(rec: rr.RecordingStream, entity: str, image: np.ndarray, *, static: bool = True) -> None:
    rec.log(entity, _image(image), static=static)


def log_points(
    rec: rr.RecordingStream,
    entity: str,
    pts: np.ndarray,
    *,
    color=COLORS["observed"],
    labels=None,
    radius: float = 3.0,
    static: bool = True,
) -> None:
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    rec.log(entity, rr.Points2D(pts, colors=color, labels=labels, radii=radius), static=static)


def log_segments(rec, entity: str, starts: np.ndarray, ends: np.ndarray, *, color=COLORS["error"], static=True) -> None:
    strips = np.stack([np.asarray(starts), np.asarray(ends)], axis=1)
    rec.log(entity, rr.LineStrips2D(strips, colors=color, radii=1.0), static=static)


def log_outline(rec, entity: str, polyline: np.ndarray, *, label: str | None = None, color=COLORS["truth"]) -> None:
    """A closed 2-D outline (for example an image frame inside a larger canvas)."""
    rec.log(
        entity, rr.LineStrips2D([np.asarray(polyline)], colors=color, labels=[label] if label else None), static=True
    )


def log_camera(rec: rr.RecordingStream, entity: str, camera: PinholeCamera, image: np.ndarray | None = None) -> None:
    """A camera in the 3-D world: its pose, its pinhole, and optionally its image."""
    rec.log(entity, rr.Transform3D(translation=camera.center, mat3x3=camera.R.T), static=True)
    rec.log(
        f"{entity}/image",
        rr.Pinhole(
            image_from_camera=camera.K, resolution=[camera.width, camera.height], camera_xyz=rr.ViewCoordinates.RDF
        ),
        static=True,
    )
    if image is not None:
        rec.log(f"{entity}/image", _image(image), static=True)


def log_floor_grid(rec: rr.RecordingStream, entity: str, tile_size_m: float, i_range, j_range) -> None:
    """The floor's grout lines as 3-D line strips on ``z = 0``."""
    i0, i1 = i_range
    j0, j1 = j_range
    strips = [
        [(i * tile_size_m, j0 * tile_size_m, 0.0), (i * tile_size_m, j1 * tile_size_m, 0.0)] for i in range(i0, i1 + 1)
    ]
    strips += [
        [(i0 * tile_size_m, j * tile_size_m, 0.0), (i1 * tile_size_m, j * tile_size_m, 0.0)] for j in range(j0, j1 + 1)
    ]
    rec.log(entity, rr.LineStrips3D(strips, colors=COLORS["grid"], radii=0.002), static=True)
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def log_text(rec: rr.RecordingStream, entity: str, text: str, *, markdown: bool = True) -> None:
    media = rr.MediaType.MARKDOWN if markdown else rr.MediaType.TEXT
    rec.log(entity, rr.TextDocument(text, media_type=media), static=True)


def _stable_ids(node, key: str) -> None:
    """Give a blueprint's containers and views ids derived from their place in the tree
    instead of Rerun's random ones, so that the same layout is saved with the same content."""
    node.id = uuid.uuid5(uuid.NAMESPACE_URL, f"floore-pipeline/{key}")
    if hasattr(node, "kind"):  # a container: its contents are containers and views
        for k, child in enumerate(node.contents):
            _stable_ids(child, f"{key}/{k}")


def image_views(stage: str, views: list[str], *, with_world: bool = False) -> rrb.Blueprint:
    """A default blueprint: one 2-D view per image of the stage, and the 3-D world if asked."""
    panels = [rrb.Spatial2DView(origin=f"/{stage}/{v}", name=v) for v in views]
    body = rrb.Grid(*panels)
    if with_world:
        body = rrb.Horizontal(body, rrb.Spatial3DView(origin="/world", name="world"))
    _stable_ids(body, stage)
    return rrb.Blueprint(body, collapse_panels=True)


def log_series(
    rec: rr.RecordingStream, entity: str, timeline: str, t: np.ndarray, values: np.ndarray, name: str | None = None
) -> None:
    """A scalar time series on ``timeline`` (seconds), sent as one column."""
    if name:
        rec.log(entity, rr.SeriesLines(names=[name]), static=True)
    rec.send_columns(
        entity,
        indexes=[rr.TimeColumn(timeline, duration=np.asarray(t, float))],
        columns=rr.Scalars.columns(scalars=np.asarray(values, float)),
    )


def log_arm_motion(rec: rr.RecordingStream, entity: str, timeline: str, t: np.ndarray, joints: np.ndarray) -> None:
    """The arm as a line strip (base, elbow, hand) in its plane ``z = 0`` at each time ``t``:
    ``joints`` is (T, 3, 2), shown in 3-D so that the plane's ``y`` points up. The strips are
    sent as one column (a ``log`` call per time step took most of the recording's time); the
    colour and the width, the same at every time, once."""
    joints = np.asarray(joints, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (3, 2) or len(joints) != len(t):
        raise ValueError(f"an arm motion is (T, 3, 2) joints at T times: got joints {joints.shape}, times {t.shape}")
    if not len(t):
        return
    strips = np.concatenate([joints, np.zeros(joints.shape[:2] + (1,))], axis=2)
    radius = 0.004 * float(np.ptp(joints[..., 0]) + 1e-9)
    rec.log(entity, rr.LineStrips3D.from_fields(colors=(255, 160, 0), radii=radius), static=True)
    rec.send_columns(
        entity,
        indexes=[rr.TimeColumn(timeline, duration=t)],
        columns=rr.LineStrips3D.columns(strips=list(strips)),
    )


def log_heatmap(rec: rr.RecordingStream, entity: str, values: np.ndarray) -> None:
    """A single-channel image shown through a colour map (a heat map of e.g. a difference)."""
    import cv2

    v = np.asarray(values, dtype=np.float32)  # a 12 MP mosaic's weights in float64: 350 MB
    scaled = _levels(v, max(1e-9, float(v.max())))
    rec.log(entity, _image(cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_INFERNO), cv2.COLOR_BGR2RGB)), static=True)


def _levels(values: np.ndarray, top: float) -> np.ndarray:
    """``clip(255 * values / top, 0, 255)`` as uint8, computed in one temporary (a 12 MP map
    in float64 is 100 MB, and every fresh temporary of that size costs its page faults)."""
    x = 255.0 * values
    x /= top
    np.maximum(x, 0, out=x)
    np.minimum(x, 255, out=x)
    return x.astype(np.uint8)


def log_value_map(
    rec: rr.RecordingStream, entity: str, values: np.ndarray, size: tuple[int, int], *, unit: str, what: str
) -> None:
    """A map of values on a grid over an image (``(ny, nx)``, such as a projection uncertainty)
    stretched to the image's ``(width, height)`` and shown through a colour map from 0 to its
    largest value; the range, the unit and what the values are ride along as properties."""
    import cv2

    v = np.asarray(values, dtype=np.float64)
    top = max(1e-12, float(v.max()))
    full = cv2.resize(v, (int(size[0]), int(size[1])), interpolation=cv2.INTER_LINEAR)
    rgb = cv2.cvtColor(cv2.applyColorMap(_levels(full, top), cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    rec.log(entity, _image(rgb), rr.AnyValues(what=what, unit=unit, colour_map_max=top, colour_map_min=0.0), static=True)


def log_segmentation(rec: rr.RecordingStream, entity: str, labels: np.ndarray) -> None:
    rec.log(entity, rr.SegmentationImage(np.asarray(labels, dtype=np.uint16)), static=True)


def _footprint_outline(kind: str, fp, z: float = 0.001) -> np.ndarray:
    if kind == "cylinder":
        a = np.linspace(0, 2 * np.pi, 33)
        return np.column_stack([fp[0] + fp[2] * np.cos(a), fp[1] + fp[2] * np.sin(a), np.full(33, z)])
    x0, x1, y0, y1 = fp
    return np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z], [x0, y0, z]])


def log_world_map(
    rec,
    entity: str,
    contacts_world: np.ndarray,
    centroids_world: np.ndarray,
    *,
    truth: dict | None,
    tile_size_m: float = 0.31,
    tiles: bool = True,
) -> None:
    """Top-down world map (§3.3): the tile grid (unless ``tiles`` is false), each object's
    estimated ground-contact point (cyan) and centroid position (yellow), and, where known, the
    true footprints (green)."""
    s = truth["tile_size_m"] if truth else tile_size_m
    o = np.asarray(truth["world_frame"]["origin_floor_m"]) if truth else np.zeros(2)
    if tiles:
        strips = [[(i * s - o[0], -s - o[1], 0.0), (i * s - o[0], 6 * s - o[1], 0.0)] for i in range(-1, 7)]
        strips += [[(-s - o[0], j * s - o[1], 0.0), (6 * s - o[0], j * s - o[1], 0.0)] for j in range(-1, 7)]
        rec.log(f"{entity}/tiles", rr.LineStrips3D(strips, colors=COLORS["grid"], radii=0.002), static=True)
    rec.log(
        f"{entity}/contacts",
        rr.Points3D(np.column_stack([contacts_world, np.zeros(len(contacts_world))]), colors=(0, 255, 255), radii=0.01),
        static=True,
    )
    rec.log(
        f"{entity}/centroids",
        rr.Points3D(
            np.column_stack([centroids_world, np.zeros(len(centroids_world))]), colors=(255, 255, 0), radii=0.008
        ),
        static=True,
    )
    if truth:
        outlines = [_footprint_outline(ob["kind"], ob["footprint_world_m"]) for ob in truth["objects"]]
        rec.log(
            f"{entity}/truth",
            rr.LineStrips3D(
                outlines, colors=COLORS["truth"], radii=0.003, labels=[ob["name"] for ob in truth["objects"]]
            ),
            static=True,
        )


def log_points3d(rec, entity: str, pts: np.ndarray, *, color=COLORS["observed"], radius: float = 0.01) -> None:
    rec.log(
        entity, rr.Points3D(np.asarray(pts, dtype=np.float64).reshape(-1, 3), colors=color, radii=radius), static=True
    )


def log_board_poses(rec, entity: str, boards: list[np.ndarray], inner: tuple[int, int]) -> None:
    """Each calibration board pose as the outline of its inner corners (3-D, metres)."""
    nx, ny = inner
    outlines = []
    for pts in boards:
        grid = np.asarray(pts).reshape(ny, nx, 3)
        outlines.append(np.vstack([grid[0, 0], grid[0, -1], grid[-1, -1], grid[-1, 0], grid[0, 0]]))
    rec.log(
        entity,
        rr.LineStrips3D(
            outlines, colors=(255, 200, 0), radii=0.002, labels=[f"view {k + 1}" for k in range(len(boards))]
        ),
        static=True,
    )


def save_run_blueprint(path: str | Path, stages: list[str]) -> None:
    """The default blueprint of a scene's run: one tab per stage (its 2-D views in a grid, and
    the 3-D world beside them), saved as a ``.rbl`` for the viewer."""
    tabs = []
    for stage in stages:
        origin = "/world" if stage.startswith("scene") else f"/{stage}"
        if stage.startswith("scene"):
            tabs.append(rrb.Spatial3DView(origin="/world", name=stage))
        else:
            tabs.append(
                rrb.Horizontal(
                    rrb.Spatial2DView(origin=origin, name=stage),
                    rrb.Spatial3DView(origin="/world", name="world"),
                    name=stage,
                )
            )
    root = rrb.Tabs(*tabs)
    _stable_ids(root, "run")
    bp = rrb.Blueprint(root, collapse_panels=True)
    with atomic_path(path) as tmp:
        bp.save(APPLICATION_ID, tmp)
