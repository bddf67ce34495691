"""The embedded world: a ray-cast renderer of Floor-E's tiled floor, its solids, the
calibration boards, the skyline pair and the seed-001 worksheet, each with its ground truth;
the room it draws is the seed 000 reference or one generated from a seed (:mod:`.world`).
It uses only :mod:`pipeline.common`, never the estimators it is used to score."""

__all__ = ["board", "checks", "floore", "raycast", "skyline", "texture", "worksheet", "world"]
