"""The estimators of seed 000 and the worksheet of seed 001: homographies, warps, the overhead
view, the mosaic, non-planar object detection, calibration, the worksheet's segmentation, and
the scores against a rendered scene's truth. Pure functions on arrays: no files, no recordings,
no config objects."""

__all__ = [
    "calibration",
    "correspondences",
    "detection",
    "geometry",
    "mosaic",
    "overhead",
    "scoring",
    "warp",
    "worksheet",
]
