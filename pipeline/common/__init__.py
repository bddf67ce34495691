"""Neutral helpers that the renderer and the estimators both use: the pinhole camera,
projective primitives, colour conversion, the checkerboard's and the floor tiles' geometry,
overlays drawn into images, off-screen matplotlib figures, and the numbers printed in seed 001. Nothing here estimates
anything from data, so the renderer can use it without importing what it is used to test."""

__all__ = ["board", "camera", "colour", "draw", "figure", "projective", "seed001", "tiles"]
