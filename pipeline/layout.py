"""The scene-folder contract: the file names every stage reads (the seeds' own names).

A scene folder, rendered or the user's own, holds the photographs at its top level and the
clicked correspondences in ``correspondences/``; a rendered scene also has ``truth/``. Stages read
only these paths, so a user's folder works exactly as a rendered one.
"""

from __future__ import annotations

#: The floor views of seed 000 §2.2-2.3.
FLOOR1 = "floor1.jpg"
FLOOR2 = "floor2.jpg"
FLOOR3 = "floor3.jpg"

#: ``x1,y1,x2,y2``: floor points clicked in floor2.jpg (1) and floor3.jpg (2).
FLOOR2_FLOOR3 = "correspondences/floor2_floor3.csv"
#: ``x,y,i,j``: tile corners clicked in floor2.jpg with their tile-corner indices (§2.3.1).
FLOOR2_TILES = "correspondences/floor2_tiles.csv"

#: The cluttered floor of seed 000 §3, and floor6 with the world frame drawn on it.
FLOOR6 = "floor6.jpg"
FLOOR7 = "floor7.jpg"
FLOOR6_WORLD = "floor6_world.jpg"
#: ``x1,y1,x2,y2``: floor points (never on an object) clicked in floor6.jpg and floor7.jpg.
FLOOR6_FLOOR7 = "correspondences/floor6_floor7.csv"
#: ``x,y,X,Y``: tile corners clicked in floor6.jpg and their world position in metres.
FLOOR6_WORLD_CSV = "correspondences/floor6_world.csv"

#: Calibration photographs of seed 000 §4 (the board held up; the board on the floor; the
#: corner-numbering convention).
CHECKS = tuple(f"check{k}.jpg" for k in range(1, 9))
CHECK_EXT = "check_ext.jpg"
CHECK_CONVENTION = "check_convention.jpg"
TRUTH_CALIBRATION = "truth/calibration.json"
RENDERED_CHECKS = (*CHECKS, CHECK_CONVENTION, TRUTH_CALIBRATION)

#: The panorama pair of seed 000 §2.4, its clicks, and (rendered scenes) the truth and the
#: ideal panorama on the mosaic's canvas.
LEFT = "left.jpg"
RIGHT = "right.jpg"
LEFT_RIGHT = "correspondences/left_right.csv"
TRUTH_PANORAMA = "truth/panorama.json"
TRUTH_PANORAMA_IDEAL = "truth/panorama_ideal.png"
RENDERED_PANORAMA = (LEFT, RIGHT, LEFT_RIGHT, TRUTH_PANORAMA, TRUTH_PANORAMA_IDEAL)

#: Ground truth of a rendered Floor-E scene (cameras, plane homographies, world, objects).
TRUTH_FLOORE = "truth/floore.json"
#: Per-view object masks of the cluttered views (``<view>/<object>`` boolean arrays).
TRUTH_MASKS = "truth/object_masks.npz"

#: Everything the synthetic Floor-E render writes into the scene folder.
RENDERED_FLOORE = (
    FLOOR1, FLOOR2, FLOOR3, FLOOR6, FLOOR7, FLOOR6_WORLD, CHECK_EXT,
    FLOOR2_FLOOR3, FLOOR2_TILES, FLOOR6_FLOOR7, FLOOR6_WORLD_CSV,
    TRUTH_FLOORE, TRUTH_MASKS,
)  # fmt: skip

#: The worksheet photograph of seed 001 (the seed's own file name) and its truth.
SHEET = "sheet.jpg"
TRUTH_WORKSHEET = "truth/worksheet.json"
RENDERED_WORKSHEET = (SHEET, TRUTH_WORKSHEET)
