"""The estimators of seed 000 and the worksheet of seed 001: homographies (and how well one lays
a photograph of a plane onto another, the second's exposure matched), warps, the overhead
view and the floor's tile lattice, the mosaic, non-planar object detection and the objects'
heights from two views, calibration, the worksheet's segmentation, and
the scores against a rendered scene's truth, and the material of sec2_1 (the plane-induced
homography and the pages of its proof). Pure functions on arrays: no files, no recordings,
no config objects."""

__all__ = [
    "alignment",
    "calibration",
    "calibration_figures",
    "calibration_uncertainty",
    "correspondences",
    "detection",
    "geometry",
    "heights",
    "lattice",
    "matching",
    "mosaic",
    "object_figures",
    "overhead",
    "plane_homography",
    "scoring",
    "theory_document",
    "warp",
    "worksheet",
    "world_map",
]
