"""The printed worksheet of seed 001 and the webcam photograph of it.

The sheet carries nine blue reference circles at the ruler positions the seed prints, the seed's
three targets (a red rectangle at (20.1, 15.6) cm, a green rectangle at (6.8, 14.6) cm and a red
circle at the top left at (7.4, 19.0) cm, the ruler values it reports) and a few more shapes.
The webcam's pixel <-> sheet map is the homography that the seed's nine printed pixel / ruler
pairs define, so the rendered photograph reproduces the seed's geometry. The seed's pixels come
from MATLAB (1-based); they are shifted by one to this project's 0-based convention.

Sheet coordinates are centimetres from the ruler's origin, ``x`` to the right and ``y`` up the
sheet as printed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pipeline.common.colour import srgb_to_linear
from pipeline.common.projective import normalize_homography, normalized_dlt
from pipeline.common.seed001 import REFERENCE_CM, REFERENCE_PX_MATLAB
from pipeline.render.floore import RenderedScene
from pipeline.render.raycast import SensorModel, expose, render_plane_by_homography
from pipeline.render.texture import value_noise

#: Print colours (sRGB).
INK = {"red": (0.86, 0.13, 0.12), "green": (0.12, 0.60, 0.22), "blue": (0.13, 0.23, 0.84)}
PAPER_SRGB = (0.94, 0.93, 0.90)
#: The paper's extent on the ruler frame, cm (x0, x1, y0, y1).
PAPER_EXTENT_CM = (-1.2, 27.4, -0.9, 22.2)
IMAGE_SIZE = (1280, 720)


@dataclass(frozen=True)
class SheetShape:
    """A printed shape: ``size_cm`` is the radius of a circle or ``(width, height)`` of a rectangle."""

    name: str
    color: str
    kind: str
    center_cm: tuple[float, float]
    size_cm: tuple[float, ...]


def default_shapes() -> tuple[SheetShape, ...]:
    refs = tuple(SheetShape(f"blue_reference_{k + 1}", "blue", "circle", c, (0.9,)) for k, c in enumerate(REFERENCE_CM))
    return refs + (
        SheetShape("red_rectangle", "red", "rectangle", (20.1, 15.6), (3.0, 2.0)),
        SheetShape("green_rectangle", "green", "rectangle", (6.8, 14.6), (3.0, 2.0)),
        SheetShape("red_circle", "red", "circle", (7.4, 19.0), (0.9,)),
        SheetShape("red_circle_2", "red", "circle", (18.0, 6.0), (0.8,)),
        SheetShape("green_circle", "green", "circle", (8.0, 6.5), (0.8,)),
        SheetShape("blue_rectangle", "blue", "rectangle", (19.5, 9.2), (2.4, 1.6)),
        SheetShape("green_rectangle_2", "green", "rectangle", (15.5, 17.8), (2.6, 1.8)),
    )


def seed_homography_px_from_sheet() -> np.ndarray:
    """``H_px_from_sheet`` (0-based pixels from sheet cm): the normalised DLT of the seed's nine pairs."""
    px = np.asarray(REFERENCE_PX_MATLAB) - 1.0
    return normalize_homography(normalized_dlt(np.asarray(REFERENCE_CM), px)[0])


def sheet_texture(shapes, seed: int):
    """Albedo ``(u, v) -> (N, 3)`` (linear RGB) of the sheet on a neutral desk, ``u, v`` in cm."""
    paper = srgb_to_linear(PAPER_SRGB)
    desk = srgb_to_linear((0.36, 0.35, 0.34))
    inks = {c: srgb_to_linear(v) for c, v in INK.items()}
    x0, x1, y0, y1 = PAPER_EXTENT_CM

    def albedo(u, v):
        on_paper = (u >= x0) & (u <= x1) & (v >= y0) & (v <= y1)
        fibre = 1 + 0.03 * (value_noise(u, v, 0.08, seed, 21) - 0.5)
        out = np.where(
            on_paper[:, None],
            paper * fibre[:, None],
            desk * (1 + 0.2 * (value_noise(u, v, 0.5, seed, 22) - 0.5))[:, None],
        )
        for s in shapes:
            cx, cy = s.center_cm
            if s.kind == "circle":
                inside = (u - cx) ** 2 + (v - cy) ** 2 <= s.size_cm[0] ** 2
            else:
                inside = (np.abs(u - cx) <= s.size_cm[0] / 2) & (np.abs(v - cy) <= s.size_cm[1] / 2)
            out[inside] = inks[s.color] * fibre[inside, None]
        return out

    return albedo


def desk_lamp(u, v):
    """Illumination over the sheet: a lamp above (20, 25) cm at 45 cm, plus room light."""
    d2 = (u - 20.0) ** 2 + (v - 25.0) ** 2
    return 0.55 + 0.5 * 45.0**2 / (45.0**2 + d2)


def build_worksheet(*, seed: int, sensor: SensorModel) -> RenderedScene:
    """Render ``sheet.jpg`` with the truth: every shape's position and the homography."""
    shapes = default_shapes()
    H_px = seed_homography_px_from_sheet()
    H_sheet_from_px = np.linalg.inv(H_px)
    w, h = IMAGE_SIZE
    radiance = render_plane_by_homography(
        sheet_texture(shapes, seed), H_sheet_from_px, w, h, supersample=sensor.supersample, illumination=desk_lamp
    )
    image = expose(radiance, sensor, np.random.default_rng([seed, 2001]))
    out = RenderedScene()
    out.images["sheet"] = image
    out.truth = {
        "kind": "worksheet",
        "seed": seed,
        "unit": "cm",
        "image_size": [w, h],
        "H_px_from_sheet": H_px.tolist(),
        "H_sheet_from_px": (H_sheet_from_px / H_sheet_from_px[2, 2]).tolist(),
        "shapes": [asdict(s) for s in shapes],
        "paper_extent_cm": list(PAPER_EXTENT_CM),
    }
    return out
