"""Plain-data descriptions of egograph's factors.

Every factor egograph adds is first written as a :class:`FactorRecord` (kind,
keys, measurement, sigmas, robust or not, frame and track) and then turned
into a built-in GTSAM factor by :func:`to_factor`. The records let the back
end rebuild a solver after a fault, re-point factors onto another key when
two landmarks fuse (offline), and count the graph's factors by type.
All factors are GTSAM built-ins (``PriorFactorPose3``,
``BetweenFactorPose3``, ``AttitudeFactorPose3``); there is no Python
``CustomFactor`` on any path.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.noise import diagonal

# kind -> (number of keys, meaning)
KINDS = {
    "object_prior": (1, "observation X̂_t ∘ Z on an object key (trusted cameras)"),
    "object_obs": (2, "observation Between(X(t), object, Z) (camera variables)"),
    "motion": (2, "random walk Between(O(j,t-1), O(j,t)), sigma * sqrt(dt)"),
    "link": (2, "random walk Between(L(j,s) <-> O(j,t)) at a start/stop of motion"),
    "fusion": (2, "tight Between(kept, removed, symmetry) at a Merge"),
    "camera_prior": (1, "prior on X(t) from the input trajectory"),
    "gravity": (1, "attitude prior on a keyframe: the input's up direction in the camera (VIO observes roll, pitch)"),
    "odometry": (2, "Between(X(t-1), X(t)) from consecutive input poses"),
    "reintroduce": (1, "prior on a key coming back into the fixed-lag window"),
    "loop": (2, "robust Between(old landmark, re-identified copy, symmetry): an object-level loop closure"),
}


@dataclass
class FactorRecord:
    kind: str
    keys: tuple[int, ...]
    measurement: np.ndarray  # 4x4: T_world_key (priors) or T_key0_key1 (betweens)
    sigmas: np.ndarray  # (6,) rot, trans; or (6, 6) covariance when ``covariance`` is True
    robust: bool
    frame: int
    track: int | None = None
    covariance: bool = False
    weight: int = 1  # how many observations the factor summarises
    direction: np.ndarray | None = None  # "gravity": the world's up (3,); measurement's rotation gives it in the camera

    def replaced(self, keys: tuple[int, ...], measurement: np.ndarray) -> "FactorRecord":
        return FactorRecord(self.kind, keys, measurement, self.sigmas, self.robust, self.frame, self.track,
                            self.covariance, self.weight, self.direction)


def noise_of(rec: FactorRecord, kernel=None):
    if rec.kind == "gravity":  # a direction: 2 degrees of freedom, one angle sigma
        return gtsam.noiseModel.Isotropic.Sigma(2, float(np.asarray(rec.sigmas, dtype=np.float64).ravel()[0]))
    if rec.covariance:
        return gtsam.noiseModel.Gaussian.Covariance(np.asarray(rec.sigmas, dtype=np.float64))
    return diagonal(rec.sigmas, kernel if rec.robust else None)


class NoiseCache:
    """Shares one GTSAM noise model between records with identical sigmas
    (batch graphs have tens of thousands of factors, mostly a few sigma sets)."""

    def __init__(self, kernel=None) -> None:
        self.kernel = kernel
        self._models: dict = {}

    def __call__(self, rec: FactorRecord):
        if rec.covariance:
            return noise_of(rec, self.kernel)
        key = (rec.kind == "gravity", rec.robust, np.asarray(rec.sigmas, dtype=np.float64).tobytes())
        m = self._models.get(key)
        if m is None:
            m = self._models[key] = noise_of(rec, self.kernel)
        return m


def to_factor(rec: FactorRecord, kernel=None, noise_cache: NoiseCache | None = None):
    """The GTSAM factor of ``rec`` (``kernel``: the m-estimator for robust records)."""
    noise = noise_cache(rec) if noise_cache is not None else noise_of(rec, kernel)
    if rec.kind == "gravity":
        return gravity_factor(rec.keys[0], np.asarray(rec.measurement, dtype=np.float64)[:3, :3], rec.direction, noise)
    pose = gtsam.Pose3(np.asarray(rec.measurement, dtype=np.float64))
    if len(rec.keys) == 1:
        return gtsam.PriorFactorPose3(rec.keys[0], pose, noise)
    return gtsam.BetweenFactorPose3(rec.keys[0], rec.keys[1], pose, noise)


def gravity_factor(key: int, R_world_camera: np.ndarray, up_world, noise):
    """``AttitudeFactorPose3``: the camera's up direction, ``b = R_wcᵀ u`` as the
    input gives it, must map back onto the world's up ``u`` (``R b ≈ u``).
    Open-loop VIO observes roll and pitch through gravity, never yaw about
    ``u`` or position: this factor constrains exactly those two angles and
    leaves the four drifting directions to odometry and loop closures."""
    u = np.asarray(up_world, dtype=np.float64)
    u = u / np.linalg.norm(u)
    b = np.asarray(R_world_camera, dtype=np.float64).T @ u
    return gtsam.AttitudeFactorPose3(key, gtsam.Unit3(u), noise, gtsam.Unit3(b))
