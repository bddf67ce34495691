"""Numbers printed in seed 001 (the worksheet and two-link arm project), as reference values.

Pixels are MATLAB's (1-based); subtract 1 for this project's convention. Lengths in cm,
angles in degrees, as printed.
"""

from __future__ import annotations

#: Ruler positions (cm) of the nine blue circles, in the seed's order (x1..x9, y1..y9).
REFERENCE_CM = (
    (25.2, 1.3), (13.2, 1.3), (1.0, 1.3),
    (25.2, 12.0), (12.8, 12.4), (1.3, 12.0),
    (25.2, 20.5), (12.0, 20.7), (1.4, 20.5),
)  # fmt: skip

#: Their centroids in the seed's webcam image (1-based pixels), same order.
REFERENCE_PX_MATLAB = (
    (812.58, 632.44), (440.79, 614.77), (109.58, 609.01),
    (790.08, 291.088), (432.46, 296.78), (100.71, 307.13),
    (783.76, 45.65), (403.78, 57.11), (104.155, 69.46),
)  # fmt: skip

#: The homography it prints (pixel -> sheet cm), to 4 decimals.
H_PRINTED = ((0.0384, -0.0006, -2.6168), (0.0009, -0.0362, 23.3421), (0.0001, 0.0000, 1.0053))

#: Its three targets: world coordinates computed in MATLAB, measured with a ruler, and the
#: joint angles (degrees) its inverse kinematics gave for the computed coordinates.
TARGETS = {
    "red_rectangle": {"computed_cm": (20.3402, 15.5460), "ruler_cm": (20.1, 15.6), "angles_deg": (5.9695, 62.8423)},
    "green_rectangle": {"computed_cm": (6.8226, 14.7407), "ruler_cm": (6.8, 14.6), "angles_deg": (7.9448, 114.4372)},
    "red_circle": {"computed_cm": (7.3568, 18.8297), "ruler_cm": (7.4, 19.0), "angles_deg": (21.0252, 95.2682)},
}

#: Link lengths (cm).
L1_CM = 15.0
L2_CM = 15.0
