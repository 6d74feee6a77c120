"""Noise models of egograph's factors (GTSAM Pose3 tangent order: rotation
[rad] then translation [m]).

Presets for the input trajectory (:data:`TRAJECTORY_NOISE`) give the camera
prior and odometry sigmas for common trajectory sources; ``docs/backend.md``
has the table and where the numbers come from.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

# Sigmas outside this range are rejected: they make the linear system
# indeterminate (too loose) or numerically stiff (too tight).
MIN_SIGMA = 1e-6
MAX_SIGMA = 1e4


def pose_sigmas(sigma_t: float, sigma_r: float, weight: float = 1.0) -> np.ndarray:
    """The 6 sigmas ``[r, r, r, t, t, t] / sqrt(weight)`` of a Pose3 factor."""
    s = np.array([sigma_r] * 3 + [sigma_t] * 3, dtype=np.float64)
    return s / np.sqrt(weight)


def sigmas_valid(sigmas: np.ndarray) -> bool:
    s = np.asarray(sigmas, dtype=np.float64)
    return bool(np.all(np.isfinite(s)) and np.all(s >= MIN_SIGMA) and np.all(s <= MAX_SIGMA))


def robust_kernel(kind: str, k: float):
    """The m-estimator named by ``BackendConfig.robust_kernel`` (``None`` for
    ``"none"``)."""
    kind = kind.lower()
    if kind == "none":
        return None
    if kind == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(float(k))
    if kind == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(float(k))
    if kind == "tukey":
        return gtsam.noiseModel.mEstimator.Tukey.Create(float(k))
    raise ValueError(f"unknown robust kernel {kind!r} (huber, cauchy, tukey or none)")


def diagonal(sigmas: np.ndarray, kernel=None):
    """``Diagonal.Sigmas`` wrapped in ``Robust`` when ``kernel`` is given."""
    base = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, dtype=np.float64))
    return base if kernel is None else gtsam.noiseModel.Robust.Create(kernel, base)


def random_walk_sigmas(sigma_t: float, sigma_r: float, dt_s: float, floor_s: float = 1e-3) -> np.ndarray:
    """Sigmas of the random-walk Between O(j,t-1) -> O(j,t): ``sigma * sqrt(dt)``
    (``sigma`` per sqrt(second), ``dt`` in seconds, floored so a repeated
    timestamp never gives a zero sigma)."""
    r = np.sqrt(max(float(dt_s), floor_s))
    return pose_sigmas(sigma_t * r, sigma_r * r)


@dataclass(frozen=True)
class TrajectoryNoise:
    """Camera prior (absolute) and odometry (per frame, relative) sigmas for
    one kind of input trajectory."""

    prior_sigma_t: float
    prior_sigma_r: float
    odometry_sigma_t: float
    odometry_sigma_r: float
    note: str = ""


TRAJECTORY_NOISE: dict[str, TrajectoryNoise] = {
    # Aria MPS closed-loop trajectory: globally consistent to ~1-2 cm, very
    # smooth frame to frame (VIO at 1 kHz IMU rate, loop-closed).
    "aria_mps": TrajectoryNoise(0.02, 0.01, 0.002, 0.001, "MPS closed-loop trajectory"),
    # A SLAM estimate on TUM RGB-D-like indoor sequences (ORB-SLAM/DSO class):
    # ATE of a few cm, local drift ~1 cm per frame pair at 30 Hz.
    "tum": TrajectoryNoise(0.05, 0.02, 0.01, 0.005, "RGB-D/visual SLAM output, indoor"),
    # KITTI-like visual odometry: ~1 % translational drift, absolute prior weak.
    "kitti": TrajectoryNoise(1.0, 0.05, 0.02, 0.002, "stereo VO output, outdoor, 10 Hz"),
    # Open-loop visual(-inertial) odometry that drifts: trust only relative motion.
    "vo": TrajectoryNoise(0.5, 0.1, 0.005, 0.002, "open-loop VO, drifts"),
    # Visual-inertial odometry over a room-scale walk: position drifts by ~1 %
    # of the distance (a few cm over tens of metres), orientation is held by
    # the IMU (gravity) to a few mrad; per-frame noise of a few mm / mrad.
    # (egograph's synthetic ``apartment-drift``: ATE 4 cm after 15 m.)
    "vio": TrajectoryNoise(0.05, 0.005, 0.005, 0.003, "VIO, position drifts ~1 %, orientation IMU-held"),
}


def trajectory_noise(cfg) -> TrajectoryNoise:
    """The camera sigmas of a :class:`~egograph.config.BackendConfig`: its
    ``trajectory_preset`` when one is named, else its explicit fields."""
    name = getattr(cfg, "trajectory_preset", "") or ""
    if name:
        if name not in TRAJECTORY_NOISE:
            raise ValueError(f"unknown trajectory_preset {name!r} ({', '.join(sorted(TRAJECTORY_NOISE))})")
        return TRAJECTORY_NOISE[name]
    return TrajectoryNoise(
        cfg.camera_prior_sigma_t, cfg.camera_prior_sigma_r, cfg.odometry_sigma_t, cfg.odometry_sigma_r
    )
