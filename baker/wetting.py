"""Wetting in degrees: a solid's contact angle and hysteresis to what the passes read.

The angle is set by two dials of the solid, both calibrated on sessile drops (bench/wetting.py,
docs/method.md):
- its weight w in the surface normals (passes.wall_normal_share): seed eq. (4) sums the fluid's
  colour gradient, and the solid's boundary particles join the sum with weight w. At w = 0 the
  curvature term treats the wall as vapour, so liquid on it has a free surface there and beads;
  at w = 1 the wall reads as more liquid; w > 1 draws the liquid's surface onto it and w < 0
  pushes it off. This is the colour-function form of a wetting boundary (the solid given a
  colour of its own), with the triple-line normal of Breinlinger et al. 2013 left to emerge
  from the sum instead of being imposed;
- the seed's adhesion (eq. 6-7, passes.adhesion_liu) at ADHESION_PER_COHESION times the
  cohesion coefficient where w >= 0, fading to 0 at w = -1: without it a drop on a wetting
  solid rocks on its contact line (its angle swung 89-125 degrees at w = 4).
CALIBRATION holds the angle a drop settles to along that path, at 10 and 16 particle radii
(they agree within 3 degrees from 45 to 160); `dials` inverts it.

Hysteresis pins the contact line (passes.wall_slip, passes.footprint_pinning): each wetted
patch (one drop's first layer on the solid) is held as one body by a static friction whose limit
is the sum of its particles' shares of the line times sigma (cos theta_R - cos theta_A) / pi
(line_hold), which a round base of width w = 2 a sums to Furmidge's w sigma (cos theta_R -
cos theta_A) (Furmidge 1962): below it the patch's slips are cancelled, above it cut by that
force (Coulomb's law; docs/method.md).
"""

from __future__ import annotations

import math

import numpy as np

ADHESION_PER_COHESION = 35.0  # the seed's gamma over the cohesion delta on wetting solids

# (w, angle reached at 10 r, at 16 r) in degrees, water's sigma, Bond number 0.2, 12 capillary
# times, the mean of the last 3 (bench/wetting.py --calibrate; bench/RESULTS.md, 2026-12-22).
# `dials` inverts the 16 r column; at 10 r a cap below 45 degrees is three or four lattice layers
# tall, and the drop settles to one or the other (23 or 37-41 degrees).
CALIBRATION: tuple[tuple[float, float, float], ...] = (
    (-1.0, 159.9, 157.4),
    (-0.875, 151.7, 153.4),
    (-0.75, 147.4, 147.3),
    (-0.5, 137.5, 139.5),
    (0.0, 120.3, 122.2),
    (1.0, 93.7, 95.6),
    (2.0, 68.6, 67.3),
    (3.0, 45.8, 46.5),
    (3.25, 40.7, 43.5),
    (3.5, 37.2, 40.6),
    (3.75, 23.0, 35.9),
    (4.0, 21.2, 28.6),
)
# The angles a scene may set: within the calibrated ones (28.6-157.4 at 16 r).
LOWEST_ANGLE, HIGHEST_ANGLE = 30.0, 155.0


def dials(theta_deg: float) -> tuple[float, float]:
    """(w, gamma / delta) for a solid of contact angle theta: w from CALIBRATION's 16 r angles
    (interpolated), the adhesion along the path of the module doc."""
    share = np.array([row[0] for row in CALIBRATION])
    angle = np.array([row[2] for row in CALIBRATION])
    return along_path(float(np.interp(theta_deg, angle[::-1], share[::-1])))


def along_path(w: float) -> tuple[float, float]:
    """(w, gamma / delta) at weight w on the calibrated path: the adhesion full for w >= 0,
    fading to 0 at w = -1 (module doc)."""
    return w, ADHESION_PER_COHESION * min(max(1.0 + w, 0.0), 1.0)


def line_hold(theta_deg: float, hysteresis_deg: float, sigma: float) -> float:
    """N/m: what the contact line holds per unit length, sigma (cos theta_R - cos theta_A) / pi
    (module doc), theta_A and theta_R half the hysteresis either side of theta."""
    half = 0.5 * hysteresis_deg
    receding = math.radians(theta_deg - half)
    advancing = math.radians(theta_deg + half)
    return sigma * (math.cos(receding) - math.cos(advancing)) / math.pi


# The length of the contact line over the sum of the first layer's line shares (contact_line):
# 1.40 and 1.45 on drops at 90 and 60 degrees (10 r, their cap's base 2 pi a against the sum):
# the colour's kernel-smoothed fall at the rim of the layer undercounts a round line.
LINE_CALIBRATION = 1.42


def line_area(spacing: float, h: float) -> float:
    """m^2: s^2 / c_mono times LINE_CALIBRATION, c_mono = sum_j W_ij / sum_lattice W of a
    particle in a full lone lattice layer: the colour the wall's first layer of liquid reads
    inside a wetted patch when only that layer counts (passes.contact_line)."""
    from baker.reference import lattice_weights

    g, w = lattice_weights(spacing, h)
    mono = w[np.abs(g[:, 2]) < 1e-9 * spacing].sum() / w.sum()
    return float(spacing * spacing / mono * LINE_CALIBRATION)


# The thin sheet's tension (passes.thin_sheet_edge) as a share of the spreading coefficient's
# -S = sigma (1 - cos theta_e); 1 is the film's whole retraction force. Off (0) by default: it
# holds a 5 mm drop's impact on a free-slip board at 16 r, but it pulls on the rim of resting
# caps too, and with it on no one table of the dials holds both 10 r and 16 r drops within 5
# degrees (docs/method.md, "Wetting": impacts; bench/impact.py --sheet-tension).
SHEET_TENSION = 0.0


def upper_colour(spacing: float, h: float) -> float:
    """The colour sum_j m / rho0 W_ij a full lattice puts more than half a spacing above a node
    (the whole lattice's is 1): what passes.thin_sheet_edge measures a first-layer particle's
    cover against."""
    from baker.reference import lattice_weights

    g, w = lattice_weights(spacing, h)
    return float(w[g[:, 2] > 0.5 * spacing].sum() / w.sum())


def sheet_line_tension(spacing: float, h: float) -> float:
    """N/m: the tension of a square lattice layer (spacing s) whose particles attract each
    other with the pair force C(r) (kernels.cohesion_density_c) at kappa = 1: the pull of the
    particles beyond a line between two rows on those before it, per unit length of the line
    (what passes.thin_sheet_edge scales to the sheet's -S)."""
    from baker.reference import cohesion_density_c_np

    n = int(np.ceil(h / spacing)) + 1
    k = np.arange(-n, n + 1)
    gx, gy = np.meshgrid(k, k, indexing="ij")
    pull = 0.0
    for row in range(n + 1):  # particles at x = -row s pulled by those at x >= s
        dx = (gx - (-row)) * spacing
        r = np.hypot(dx, gy * spacing)
        beyond = (gx >= 1) & (r < h) & (r > 0)
        pull += float((cohesion_density_c_np(r[beyond], h) * dx[beyond] / r[beyond]).sum())
    return pull / spacing
