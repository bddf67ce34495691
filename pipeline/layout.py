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

#: Ground truth of a rendered Floor-E scene (cameras, plane homographies, world).
TRUTH_FLOORE = "truth/floore.json"

#: Scene files each stage reads, for the rule inputs and the "missing files" message.
STAGE_INPUTS = {
    "correspondences": (FLOOR2, FLOOR3, FLOOR2_FLOOR3, FLOOR2_TILES),
    "homography": (FLOOR2, FLOOR3),
    "warps": (FLOOR1,),
    "overhead": (FLOOR2,),
}

#: Everything the synthetic Floor-E render writes into the scene folder.
RENDERED_FLOORE = (FLOOR1, FLOOR2, FLOOR3, FLOOR2_FLOOR3, FLOOR2_TILES, TRUTH_FLOORE)

#: The worksheet photograph of seed 001 (the seed's own file name) and its truth.
SHEET = "sheet.jpg"
TRUTH_WORKSHEET = "truth/worksheet.json"
RENDERED_WORKSHEET = (SHEET, TRUTH_WORKSHEET)
