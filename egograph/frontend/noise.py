"""A 1-sigma noise model of one lifted box observation, for the back end.

This is a documented heuristic (the paper uses no observation covariance), see
``docs/frontend.md``. Two effects set the centre uncertainty:

* depth noise, which grows with the square of the depth (stereo / ToF) and
  averages down with the number of independent points:
  ``sigma_depth = c_depth * z^2 / sqrt(n)``;
* partial views: one view sees only the front of an object, so the PCA centre
  is biased by up to half its depth-wise size; modelled as ``c_extent * max(extent)``.

``sigma_t = clip(sqrt(sigma_depth^2 + sigma_partial^2), floor, ceiling)``.

The rotation uncertainty is the angle that a ``sigma_t`` displacement of the
box's ends subtends, ``atan(sigma_t / (max(extent) / 2))``, plus an ambiguity
term when the two largest sides are nearly equal (the PCA axes of a square
or round footprint are ill-defined), clipped to ``[floor_r, ceiling_r]``.
"""

from __future__ import annotations

import numpy as np

C_DEPTH = 0.01  # metres of depth noise per m^2 of depth, per point
C_EXTENT = 0.1  # fraction of the largest side: partial-view bias of the centre
SIGMA_T_FLOOR = 0.005
SIGMA_T_CEIL = 0.5
SIGMA_R_FLOOR = 0.01
SIGMA_R_CEIL = np.pi / 2
AMBIGUITY_GAP = 0.15  # relative gap between the two largest sides under which yaw is ambiguous
AMBIGUITY_SIGMA = 0.5  # radians added at full ambiguity


def observation_noise(num_points: int, extent: np.ndarray, depth: float) -> tuple[float, float]:
    """``(sigma_t [m], sigma_r [rad])`` of one box observation made from
    ``num_points`` points at median ``depth`` metres with side lengths
    ``extent`` (3,). See the module docstring for the model."""
    n = max(int(num_points), 1)
    e = np.sort(np.abs(np.asarray(extent, dtype=np.float64).ravel()))[::-1]
    if e.shape != (3,) or not np.all(np.isfinite(e)):
        raise ValueError(f"observation_noise: extent must be 3 finite numbers, got {extent!r}")
    z = float(depth) if np.isfinite(depth) and depth > 0 else 1.0
    sigma_depth = C_DEPTH * z * z / np.sqrt(n)
    sigma_partial = C_EXTENT * e[0]
    sigma_t = float(np.clip(np.hypot(sigma_depth, sigma_partial), SIGMA_T_FLOOR, SIGMA_T_CEIL))
    half = max(e[0] / 2.0, 1e-6)
    gap = (e[0] - e[1]) / max(e[0], 1e-9)
    ambiguity = max(0.0, 1.0 - gap / AMBIGUITY_GAP)
    sigma_r = float(np.arctan(sigma_t / half)) + AMBIGUITY_SIGMA * ambiguity
    return sigma_t, float(np.clip(sigma_r, SIGMA_R_FLOOR, SIGMA_R_CEIL))
