"""Stage: load and validate the clicked correspondences of a Floor-E scene (seed 000 §2.3).

Reads ``correspondences/floor2_floor3.csv`` (``x1,y1,x2,y2``) and
``correspondences/floor2_tiles.csv`` (``x,y,i,j``), checks them against the images they were
clicked in, and writes the validated points as JSON for the homography stages.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import io, layout, record
from pipeline.config import CorrespondencesConfig, parse_slice
from pipeline.correspondences import (
    TILE_COLUMNS,
)
from pipeline.geometry import collinearity
from pipeline.stages._cli import log, parser, run
from pipeline.stages._inputs import load_image_to_plane, load_pairs

STAGE = "correspondences"


def main(args) -> None:
    cfg: CorrespondencesConfig = parse_slice(CorrespondencesConfig, args.params, STAGE)
    scene = Path(args.scene_dir)
    img2 = io.read_image(scene / layout.FLOOR2)
    img3 = io.read_image(scene / layout.FLOOR3)
    pair_file = scene / layout.FLOOR2_FLOOR3
    pts2, pts3 = load_pairs(pair_file, img2.shape, img3.shape, cfg)
    log.info("%s: %d valid correspondences", pair_file.name, len(pts2))
    tile_file = scene / layout.FLOOR2_TILES
    xy, ij = load_image_to_plane(tile_file, TILE_COLUMNS, img2.shape, cfg, "tile-index")
    tiles = np.hstack([xy, ij])
    if not np.allclose(tiles[:, 2:], np.round(tiles[:, 2:])):
        bad = int(np.argmax(np.any(np.abs(tiles[:, 2:] - np.round(tiles[:, 2:])) > 1e-9, axis=1)))
        raise ValueError(
            f"{tile_file}: line {bad + 2}: tile-corner indices i, j must be integers, got {tiles[bad, 2:].tolist()}"
        )
    log.info("%s: %d valid tile corners", tile_file.name, len(tiles))

    io.write_json(
        args.out_points,
        {
            "floor2_floor3": {"pts1": pts2, "pts2": pts3, "source": str(pair_file)},
            "floor2_tiles": {"xy": tiles[:, :2], "ij": tiles[:, 2:].astype(int), "source": str(tile_file)},
        },
    )
    io.write_json(
        args.out_metrics,
        {
            "floor2_floor3": {
                "n_points": len(pts2),
                "spread_ratio_1": collinearity(pts2),
                "spread_ratio_2": collinearity(pts3),
            },
            "floor2_tiles": {"n_points": len(tiles), "spread_ratio": collinearity(tiles[:, :2])},
        },
    )
    views = ["floor2", "floor3"]
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views(STAGE, views)
    ) as rec:
        labels = [str(k + 1) for k in range(len(pts2))]
        for view, img, pts in (("floor2", img2, pts2), ("floor3", img3, pts3)):
            record.log_image(rec, f"/{STAGE}/{view}/image", img)
            record.log_points(rec, f"/{STAGE}/{view}/image/pairs", pts, labels=labels)
        record.log_points(
            rec,
            f"/{STAGE}/floor2/image/tile_corners",
            tiles[:, :2],
            color=record.COLORS["predicted"],
            labels=[f"({int(i)},{int(j)})" for i, j in tiles[:, 2:]],
        )


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--out-points", required=True)
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    run(STAGE, main, args, [Path(args.out_points), Path(args.out_metrics), Path(args.recording)])


if __name__ == "__main__":
    cli()
