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
  worksheet:
    source: synthetic
    kind: worksheet
    seed: 0

# The embedded world's room, camera and sensor (synthetic scenes only).
render:
  world: reference       # or generated: the scene's seed draws the room (README, "Many rooms")
  image_width: 640
  image_height: 480
  focal_px: 460.0        # for a 640-px-wide image; scaled with image_width
  supersample: 2         # samples per pixel per axis
  noise_sigma: 1.5       # sensor noise, 8-bit units
  vignetting: 0.10
  jpeg_quality: 92
  distortion: [-0.015, 0.003, 0.0004, -0.0003, 0.0]   # k1 k2 p1 p2 k3 of Floor-E's lens
  n_clicks: 12           # simulated manual clicks per correspondence file
  click_noise_px: 0.5
  click_margin_px: 12.0

# The floor correspondences (seed 000 §2.3, §3): clicked CSV files, or automatic matches.
correspondences:
  collinearity_tol: 0.001
  outside_tolerance_px: 0.5
  floor2_floor3: manual        # or auto: match floor2 and floor3 (no floor2_floor3.csv needed)
  floor6_floor7: manual        # or auto: match floor6 and floor7; features on the objects are outliers
  floor2_tiles: manual         # or auto: floor2's tile lattice from its grout lines (no floor2_tiles.csv needed)
  auto:
    detector: asift            # sift, or asift: SIFT on simulated affine views (a floor seen from two places)
    contrast_threshold: 0.01   # SIFT's; a plain floor's faint texture needs less than Lowe's 0.04
    ratio: 0.8                 # Lowe's ratio test
    robust_method: usac_magsac # or ransac
    threshold_px: 1.5          # small: features on objects move by their parallax and become outliers
    max_match_pixels: 1000000  # larger views are matched shrunk to this (ASIFT's time grows with the pixels)
    photometric_refine: false  # refine by direct alignment (ECC) after the feature fit
    planes: 3                  # planes fitted in turn; the floor is the one that lines up the views' edges best
    guided_radius_px: 3.0      # then matched again within this of where that plane puts each keypoint (0: off)
    min_matches: 30
    min_inliers: 20
  lattice:                     # floor2_tiles: auto
    min_segment_frac: 0.02     # shorter line segments (fraction of the image diagonal) are texture
    vp_tol_deg: 1.0            # a segment points at its family's vanishing point within this angle ...
    vp_tol_px: 1.0             # ... or its endpoints within this (px at 640 wide) of the line to it
    min_lines: 3               # grout lines each family needs
    min_grout_contrast: 5.0    # grey levels between the grout's centre and the tiles beside it
    max_rms_px: 2.0            # the grid must fit the grout's centres within this RMS (px at 640 wide)
    max_shape_error: 0.05      # ... and its tiles be square within 5 % (with square pixels, centred principal point)

# floor2 -> floor3 homography and floor_2_to_3.jpg (seed 000 §2.3).
homography:
  refine: true           # maximum-likelihood refinement after the normalised DLT
  grid_step_px: 8
  collinearity_tol: 0.001
  jpeg_quality: 95
  max_output_pixels: 40000000
  max_click_rms_px: 6.0  # clicked floor2_floor3 pairs further off (px at 640 wide) are refused, naming the worst pair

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
  max_corner_rms_px: 6.0    # clicked floor2_tiles corners further off square tiles' image (px at 640 wide) are refused, naming the worst

# The two-image mosaic pittsburgh_panorama.jpg (seed 000 §2.4).
mosaic:
  left: left.jpg
  right: right.jpg
  correspondences: manual     # manual: correspondences/left_right.csv; auto: SIFT (AutoStitch's way)
  blending: feather           # none, feather or multiband
  model: homography           # or rotation: H = K R K^-1, for a camera turned on the spot
  gain_compensation: true
  ratio: 0.8                  # Lowe's ratio test (auto)
  robust_method: usac_magsac  # or ransac (auto)
  ransac_threshold_px: 3.0
  min_matches: 20
  min_inliers: 12
  refine: true
  multiband_bands: 5
  max_output_pixels: 100000000   # two 12 MP photographs need 30-60 MP
  jpeg_quality: 95

# Non-planar objects and the world map (seed 000 §3).
# Pixel sizes are at 640 wide and grow with larger images.
objects:
  refine: true
  align_tolerance_px: 1    # misalignment the difference forgives (0 = plain difference)
  threshold: 30.0          # difference (largest channel, 8-bit) that is "not floor"
  median_ksize: 3
  open_radius: 1           # removes thin residue
  close_radius: 9          # joins an object's pieces
  min_area_px: 150
  border_px: 4
  contact_band_px: 2
  contact_method: colour   # colour: grow each blob by non-floor-coloured pixels; blob_bottom
  contact_colour_tol: 6.0  # CIELAB chroma distance from the floor's that counts as object colour
  chroma_smooth_px: 1.0    # a noisy view's chroma is smoothed by a Gaussian of this (px at 640 wide) before object colours are read ...
  chroma_noisy_spread: 4.5 # ... noisy: the floor's chroma spreads by more than this (CIELAB; clean photographs 1.5-3.3)
  contact_max_extend_px: 40   # how far (px) an object's colour region may reach beyond its blob's box
  min_seed_px: 20          # object-coloured pixels a blob needs for a colour of its own (a 4 x 5 patch)
  min_chroma: 15.0         # below this CIELAB chroma a pixel's hue is noise (2 units of noise: ~8 degrees)
  hue_tol_deg: 15.0        # hue around a colour that grows its region (one object's parts: <= 8.6 deg apart)
  merge_hue_deg: 15.0      # parts this close in hue that touch are one object (touching objects: >= 50 deg)
  merge_gap_px: 3          # "touch": regions within this many pixels
  shadow_texture_ncc: 0.85 # a colourless blob whose texture lines up with floor7's this well is the floor under another light (a shadow), not an object
  max_width_px: 1280       # larger views are shrunk to this width for the clean-up and the blobs
  parallax_step_m: 0.005   # spacing of the samples on a solid's true surface (parallax.png, truth only)
  min_overlap_fraction: 0.05
  max_click_rms_px: 2.5    # clicked floor6_floor7 pairs further off (px at 640 wide) are refined by features, or refused
  min_view_shift_px: 2.0   # floor7 from another position: the floor homography moves a corner of floor6 by at least this
  match_exposure: true     # match floor7's exposure to floor6's (gain, black level per channel) before the difference
  max_exposure_ratio: 2.0  # refuse views one of which is more than this many times as bright on their common floor
  max_clipped_fraction: 0.2   # refuse views with more of their common floor clipped (black, white) in one only
  match_sharpness: true    # blur the sharper of floor6 and floor7 to the other's sharpness before the difference
  max_blur_px: 4.0         # refuse views one of which needs a blur wider than this (px at 640 wide) to match the other
  world: clicks            # or board: the world frame from check_ext.jpg's board (no floor6_world.csv needed)
  board_lattice: true      # with board: the floor's perspective from floor6's tile lattice, the frame from the board
  board_lattice_tol_m: 0.005   # the lattice must put the board's corners within this RMS of their places
  tile_scale_tol: 0.03     # with board: the tiles, measured by the board's squares, within 3 % of the scene's tile_size_m
  max_position_shift_px: 1.5   # with board: check_ext must show the floor where floor6 does (same camera position)
  max_roll_deg: 30.0       # floor6 turned from upright by at most this (contacts are the lowest image rows)
  max_output_pixels: 40000000
  jpeg_quality: 95

# sec2_1.pdf: the homography proof, §2.1.1, and their check on the true cameras (seed 000 §2.1).
theory:
  grid_step_px: 8          # pixel grid on which homographies are compared (the homography stage's)
  exact_tol_px: 1.0e-9     # "machine precision" for two constructions of one H (double precision: ~1e-13 px)
  agreement_factor: 3.0    # a fitted H agrees within 3 x the transfer error its residuals predict

# Each object's height from floor6 and floor7 (beyond seed 000 §3; needs the calibration).
# Pixel sizes are at 640 wide and grow with larger images.
heights:
  step_m: 0.002                # spacing of the swept planes
  max_width_px: 1280           # larger views are undistorted to this width for the sweep
  window_px: 7                 # normalised cross-correlation window
  min_score: 0.9               # a pixel votes when its best correlation reaches this ...
  min_texture: 20.0            # ... and floor6 has this grey-level variance in its window
  bin_m: 0.01                  # histogram bin of the pixels' heights
  mode_fraction: 0.3           # the top: the highest mode with at least 30 % of the fullest one's pixels ...
  overhang_m: 0.03             # ... that does not overhang the object's base towards the camera by more
  min_height_m: 0.02           # below this a pixel is floor
  min_support_px: 30           # pixels the height needs
  margin_px: 20                # the region searched around each object's blob
  min_parallax_px_per_cm: 0.5  # below this (px per cm of height, at 640 wide) the views cannot tell heights apart; at no floor point: stop
  max_pose_rms_px: 3.0         # floor7's pose must reproject the floor points within this RMS
  max_position_shift_px: 1.5   # check_ext must show the floor where floor6 does (same camera position)
  match_sharpness: true        # blur the sharper of floor6 and floor7 to the other's sharpness before the sweep
  max_blur_px: 3.0             # stop where that needs a blur wider than this (px at 640 wide)

# Checkerboard calibration, extrinsics and the hummingbird (seed 000 §4).
calibration:
  images_glob: "check[0-9]*.jpg"   # check1..check8
  squares_x: 5                     # the seed's board: 5 x 7 squares of 30 mm
  squares_y: 7
  square_mm: 30.0
  winx: 5                          # the toolbox's sub-pixel window (seed: winx = winy = 5), at 640 wide
  winy: 5
  detector: sb                     # sb (sector-based) or classic
  max_width_px: 1280               # boards are looked for at most this wide, refined at full size
  distortion_model: k1k2p1p2k3
  corner_order: marker             # corner 1 beside the board's red dot (check_convention.jpg)
  min_views: 3
  min_board_tilt_deg: 3.0          # views whose boards all face the camera within this of square-on are refused (f unobservable)
  max_focal_std_pct: 2.0           # a fit whose fx or fy is uncertain by more (1 sigma, %) is refused (boards at one angle)
  hummingbird_mm: [288.5, 341.5, 355.0]   # board frame of check_ext.jpg (mm), in front of the blue can
  origin_check_tol_px: 1.0         # M must map the board origin onto corner 1 within this (else the stage stops)
  # A fit beyond these limits stops the stage, naming the value, the limit and the key:
  max_rms_px: 2.0                  # good boards fit to 0.1-0.5 px; a wrong board size gives several px
  max_view_rms_px: 3.0             # any one view used
  focal_range_widths: [0.2, 25.0]  # fx, fy as multiples of the image width: fisheye to long telephoto
  drop_outlier_views: false        # re-fit once without views above outlier_rms_factor x the median RMS
  outlier_rms_factor: 3.0
  # How good the fit is (calibration.json, calibration_uncertainty.png, calibration_residuals.png):
  uncertainty_distance_m: 1.0      # map the projection uncertainty here and at infinity (Floor-E's floor is ~1 m away)
  uncertainty_grid: [40, 30]       # grid points (columns, rows) of the maps
  cross_validation_tolerance: 3.5  # the halves' RMS difference agrees up to this many times the predicted one
  frames_scale_tol: 0.1            # the §3.3 floor frame (floor6_world.csv) in metres as the board measures them, within 10 %
  frames_disagreement_tol: 0.25    # and agree on floor6's floor, scale taken out, within 25 % of the points' spread (a mirror: ~1)

# Seed 001: the webcam photograph of the printed worksheet (synthetic worksheet scenes only).
render_worksheet:
  supersample: 2
  noise_sigma: 2.0
  vignetting: 0.15
  jpeg_quality: 90

# Seed 001: colour segmentation, the nine reference circles, and the targets.
worksheet:
  reference_circles_cm: [[25.2, 1.3], [13.2, 1.3], [1.0, 1.3], [25.2, 12.0], [12.8, 12.4],
                         [1.3, 12.0], [25.2, 20.5], [12.0, 20.7], [1.4, 20.5]]
  thresholds: {red: 0.45, green: 0.45, blue: 0.45}   # the seed's getColor threshold
  white_balance: true       # colours relative to the paper's white (a warm lamp turns the paper red)
  min_area_px: 150
  rectangle_fill_min: 0.875   # a shape filling this much of its smallest enclosing rectangle is a rectangle (a disc: 0.785)
  circle_ellipse_min: 0.85    # else a circle where it overlaps the ellipse of its moments this much (a triangle: 0.66)
  x_dir_px: [1.0, 0.0]      # image direction of the sheet's +x axis
  y_dir_px: [0.0, -1.0]     # image direction of the sheet's +y axis
  max_reference_residual_cm: 0.6
  max_target_offset_cm: 2.0
  targets:
    - {name: red_rectangle, color: red, kind: rectangle, ruler_cm: [20.1, 15.6]}
    - {name: green_rectangle, color: green, kind: rectangle, ruler_cm: [6.8, 14.6]}
    - {name: red_circle, color: red, kind: circle, ruler_cm: [7.4, 19.0]}
  jpeg_quality: 95

# Seed 001: the two-link arm (cm).
arm:
  L1_cm: 15.0
  L2_cm: 15.0
  elbow: plus               # sin(theta2) >= 0, the seed's formula
  rim_tol_cm: 0.001

# Seed 001 part 7: arm dynamics and independent-joint PD control.
control:
  units: seed               # seed: its cm numbers with g = 9.8 (reproduces its report); si: metres
  M1_kg: 1.0
  M2_kg: 0.5
  Jm: 0.01                  # motor inertia
  cm: 0.1                   # motor friction
  kt: 10.0                  # motor constant
  N: 1.0                    # gear ratio
  untuned: {Kp: [80.0, 80.0], Kd: [5.0, 5.0]}   # the seed's gains before tuning
  design_overshoot_pct: 0.0                     # linear design specs (0 % = critical damping)
  design_settling_time_s: 0.5
  gravity_compensation: true
  current_limit_A: null
  seed_target_cm: [10.0, 20.0]                  # the seed's case, from q = (0, 0)
  start_q_deg: [0.0, 0.0]
  duration_s: 4.0
  dt_s: 0.002
  speed_limit_rad_s: 1000.0
