"""Camera trajectory errors (ATE / RPE, translation part) with ``evo``."""

from __future__ import annotations

from dataclasses import dataclass

import logging

import numpy as np

log = logging.getLogger("egograph.eval")


@dataclass(frozen=True)
class TrajectoryScores:
    ate_rmse: float  # metres, the run's poses against the reference
    rpe_rmse: float  # metres per processed frame
    input_ate_rmse: float  # the input trajectory against the same reference
    input_rpe_rmse: float
    aligned: bool  # False also when alignment was asked for but undefined (collinear path)


def _traj(stamps_ns: np.ndarray, T: np.ndarray):
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(poses_se3=[np.asarray(x, np.float64) for x in T], timestamps=np.asarray(stamps_ns, np.float64) * 1e-9)


def _ate_rpe(stamps_ns: np.ndarray, T_est: np.ndarray, T_ref: np.ndarray, align: bool) -> tuple[float, float, bool]:
    from evo.core import metrics
    from evo.core.geometry import GeometryException

    ref, est = _traj(stamps_ns, T_ref), _traj(stamps_ns, T_est)
    aligned = False
    if align:
        try:
            est.align(ref)
            aligned = True
        except GeometryException as e:  # e.g. a straight-line reference: Umeyama is undefined
            log.warning("trajectory alignment skipped (%s); errors are unaligned", e)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    ate = float(ape.get_statistic(metrics.StatisticsType.rmse))
    rpe_v = float("nan")
    if len(stamps_ns) >= 2:
        rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames, all_pairs=False)
        rpe.process_data((ref, est))
        rpe_v = float(rpe.get_statistic(metrics.StatisticsType.rmse))
    return ate, rpe_v, aligned


def trajectory_errors(
    stamps_ns: np.ndarray,
    T_est: np.ndarray,
    T_ref: np.ndarray,
    T_input: np.ndarray,
    align: bool = False,
) -> TrajectoryScores:
    """ATE and RPE (RMSE of the translation part, evo's APE / RPE with
    Δ = 1 processed frame) of the run's ``T_world_camera`` (F, 4, 4) and of
    the input trajectory, both against ``T_ref`` at the same frames. With
    ``align``, each is first SE(3)-aligned to the reference (Umeyama);
    without (default), errors are in the common world frame the map lives in.
    """
    ate, rpe, aligned = _ate_rpe(stamps_ns, T_est, T_ref, align)
    iate, irpe, _ = _ate_rpe(stamps_ns, T_input, T_ref, align)
    return TrajectoryScores(ate_rmse=ate, rpe_rmse=rpe, input_ate_rmse=iate, input_rpe_rmse=irpe, aligned=aligned)
