# Floor-E pipeline configuration. Every key is validated (pipeline/config.py); unknown keys,
# wrong types and out-of-range values stop the run before any job starts.

# Scenes to build. source: synthetic renders the embedded world with a seed;
# source: folder uses your own photographs (see README, "Your own scene").
scenes:
  floore:
    source: synthetic
    kind: floore
    seed: 0
    tile_size_m: 0.31

# The embedded world's camera and sensor (synthetic scenes only).
render:
  image_width: 640
  image_height: 480
  focal_px: 460.0        # for a 640-px-wide image; scaled with image_width
  supersample: 2         # samples per pixel per axis
  noise_sigma: 1.5       # sensor noise, 8-bit units
  vignetting: 0.10
  jpeg_quality: 92
  n_clicks: 12           # simulated manual clicks per correspondence file
  click_noise_px: 0.5
  click_margin_px: 12.0

# Loading the clicked correspondences (seed 000 §2.3).
correspondences:
  collinearity_tol: 0.001
  outside_tolerance_px: 0.5

# floor2 -> floor3 homography and floor_2_to_3.jpg (seed 000 §2.3).
homography:
  refine: true           # maximum-likelihood refinement after the normalised DLT
  grid_step_px: 8
  collinearity_tol: 0.001
  jpeg_quality: 95
  max_output_pixels: 40000000

# The three warps of floor1.jpg (seed 000 §2.2).
warps:
  h1: [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]          # stretch vertically by 2
  h2: [[1.0, 0.0, 120.0], [0.0, 1.0, 60.0], [0.0, 0.0, 1.0]]       # shift
  h3: [[0.9, 0.25, 40.0], [-0.1, 1.1, 30.0], [0.0006, 0.0004, 1.0]] # odd projective warp + shift
  max_output_pixels: 40000000
  keep_frame: true
  interpolation: linear
  jpeg_quality: 95

# Overhead view floor2_to_top.jpg (seed 000 §2.3.1).
overhead:
  px_per_m: 400.0
  margin_m: 0.31
  refine: true
  max_output_pixels: 40000000
  jpeg_quality: 95
