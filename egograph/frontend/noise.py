"""A 1-sigma noise model of one lifted box observation, for the back end.

This is a documented heuristic (the paper uses no observation covariance), see
``docs/frontend.md``. Two effects set the centre uncertainty:

* depth noise, which grows with the square of the depth (stereo / ToF) and
  averages down with the number of independent points:
  ``sigma_depth = c_depth * z^2 / sqrt(n)``;
* partial views: one view sees only the front of an object, so the PCA centre
  is biased by up to half its depth-wise size; modelled as ``c_extent * max(extent)``.

``sigma_t = clip(sqrt(sigma_depth^2 + sigma_partial^2), floor, ceiling)``.

With the detection's per-point camera depths ``z_i`` and the depth noise
model of lifting (``sigma(z) = k z^2``, ``lifting.depth_noise_k``; issue 15),
the depth term is the standard error of the inverse-variance weighted mean of
the points, the weights the weighted ``BOX_PCA`` uses
(:func:`centre_depth_sigma`): ``sigma_depth = (sum_i sigma(z_i)^-2)^(-1/2)``,
so a far detection, or one of few points, gets a larger ``sigma_t`` than a
near one of many. Depth-edge pixels (flying pixels) never reach this sum:
lifting drops them (``depth_edges``) and the depth support test the stray
points left (``depth_support``), so they have weight 0.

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


MIN_POINT_DEPTH = 0.05  # metres: camera depths below this count as this (a point at the lens has no finite weight)


def centre_depth_sigma(point_depths: np.ndarray, noise_k: float) -> float:
    """The depth noise of a centre made from points at camera depths ``z_i``
    whose noise is ``sigma(z) = noise_k z^2``: the standard error of their
    inverse-variance weighted mean, ``(sum_i sigma(z_i)^-2)^(-1/2)`` (with
    ``n`` points at one depth ``z``: ``noise_k z^2 / sqrt(n)``). Non-finite
    depths are ignored; ``inf`` when none is left, 0 for ``noise_k = 0``."""
    z = np.asarray(point_depths, dtype=np.float64).ravel()
    z = np.maximum(z[np.isfinite(z)], MIN_POINT_DEPTH)
    if len(z) == 0:
        return float("inf")
    if noise_k <= 0:
        return 0.0
    return float(1.0 / np.sqrt(np.sum((noise_k * z * z) ** -2.0)))


def observation_noise(
    num_points: int,
    extent: np.ndarray,
    depth: float,
    point_depths: np.ndarray | None = None,
    noise_k: float | None = None,
) -> tuple[float, float]:
    """``(sigma_t [m], sigma_r [rad])`` of one box observation made from
    ``num_points`` points at median ``depth`` metres with side lengths
    ``extent`` (3,). With ``point_depths`` (the points' camera depths) and
    ``noise_k`` (``lifting.depth_noise_k``) the depth term is
    :func:`centre_depth_sigma` of them, else ``C_DEPTH depth^2 / sqrt(n)``.
    See the module docstring for the model."""
    n = max(int(num_points), 1)
    e = np.sort(np.abs(np.asarray(extent, dtype=np.float64).ravel()))[::-1]
    if e.shape != (3,) or not np.all(np.isfinite(e)):
        raise ValueError(f"observation_noise: extent must be 3 finite numbers, got {extent!r}")
    z = float(depth) if np.isfinite(depth) and depth > 0 else 1.0
    sigma_depth = C_DEPTH * z * z / np.sqrt(n)
    if point_depths is not None and noise_k is not None:
        s = centre_depth_sigma(point_depths, noise_k)
        sigma_depth = s if np.isfinite(s) else sigma_depth
    sigma_partial = C_EXTENT * e[0]
    sigma_t = float(np.clip(np.hypot(sigma_depth, sigma_partial), SIGMA_T_FLOOR, SIGMA_T_CEIL))
    half = max(e[0] / 2.0, 1e-6)
    gap = (e[0] - e[1]) / max(e[0], 1e-9)
    ambiguity = max(0.0, 1.0 - gap / AMBIGUITY_GAP)
    sigma_r = float(np.arctan(sigma_t / half)) + AMBIGUITY_SIGMA * ambiguity
    return sigma_t, float(np.clip(sigma_r, SIGMA_R_FLOOR, SIGMA_R_CEIL))
