"""The GTSAM back end: estimators over egograph's object factor graph.

``make_estimator(mode, cfg)`` with ``mode`` one of ``online`` (iSAM2, trusted
cameras), ``online-slam`` (fixed-lag smoother, cameras refined) and
``offline`` (the online pass, then batch Levenberg-Marquardt over the whole
sequence). See ``docs/backend.md``.
"""

from __future__ import annotations

from egograph.backend.base import Estimator, FinalEstimate
from egograph.backend.layer import ObjectLayer
from egograph.config import Config
from egograph.errors import ConfigError

MODES = ("online", "online-slam", "offline")


def make_estimator(mode: str, cfg: Config) -> Estimator:
    """The estimator of ``mode`` (``online`` | ``online-slam`` | ``offline``)."""
    from factors.noise import robust_kernel, trajectory_noise

    try:
        robust_kernel(cfg.backend.robust_kernel, cfg.backend.robust_k)
        trajectory_noise(cfg.backend)
    except ValueError as e:
        raise ConfigError(f"[backend] {e}") from None
    if mode == "online":
        from egograph.backend.online import OnlineEstimator

        return OnlineEstimator(cfg)
    if mode == "online-slam":
        from egograph.backend.slam import OnlineSlamEstimator

        return OnlineSlamEstimator(cfg)
    if mode == "offline":
        from egograph.backend.offline import OfflineEstimator

        return OfflineEstimator(cfg)
    raise ConfigError(f"unknown back-end mode {mode!r} ({', '.join(MODES)})")


__all__ = ["make_estimator", "Estimator", "FinalEstimate", "ObjectLayer", "MODES"]
