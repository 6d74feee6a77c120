"""Synthetic back-end problems: tracker output (``FrameResult`` s) with known
ground truth, for tests and ``benchmarks/bench_backend.py``.

A camera walks a loop through a room of static objects; a few objects are
picked up, carried and put down (``moving`` observations while carried). Each
observation is the true ``T_camera_object`` perturbed by Gaussian noise of the
stated sigmas (plus optional gross outliers); the reported camera trajectory
can be drifted away from the true one (open-loop odometry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from egograph.geometry import invert_pose, make_pose
from egograph.observations import FrameResult, Merge, Observation


@dataclass
class SyntheticProblem:
    results: list[FrameResult]
    T_world_camera_true: np.ndarray  # (N, 4, 4)
    T_world_object_true: dict[int, np.ndarray]  # track -> (N, 4, 4)
    extents: dict[int, np.ndarray]
    moving_ids: list[int]
    fps: float


def perturb(T: np.ndarray, sigma_t: float, sigma_r: float, rng: np.random.Generator) -> np.ndarray:
    """``T ∘ Exp([w, v])`` with ``w ~ N(0, sigma_r^2 I)``, ``v ~ N(0, sigma_t^2 I)``."""
    d = make_pose(Rotation.from_rotvec(rng.normal(0, sigma_r, 3)).as_matrix(), rng.normal(0, sigma_t, 3))
    return T @ d


def camera_loop(n: int, fps: float, radius: float = 2.0, period_s: float = 20.0) -> np.ndarray:
    """Camera poses on a horizontal circle (z up), looking outward, OpenCV axes."""
    ts = np.arange(n) / fps
    a = 2 * np.pi * ts / period_s
    out = np.tile(np.eye(4), (n, 1, 1))
    for i, ai in enumerate(a):
        fwd = np.array([np.cos(ai), np.sin(ai), -0.2])
        fwd /= np.linalg.norm(fwd)
        down = np.array([0.0, 0.0, -1.0])
        x = np.cross(down, fwd)
        x /= np.linalg.norm(x)
        y = np.cross(fwd, x)
        out[i, :3, :3] = np.stack([x, y, fwd], axis=1)
        out[i, :3, 3] = [radius * np.cos(ai) * 0.5, radius * np.sin(ai) * 0.5, 1.5 + 0.05 * np.sin(3 * ai)]
    return out


def drift(T_true: np.ndarray, yaw_per_s: float, trans_per_s: float, fps: float) -> np.ndarray:
    """An open-loop trajectory: the true one with a yaw and translation error
    growing linearly in time (applied in the world frame)."""
    out = T_true.copy()
    for i in range(len(T_true)):
        s = i / fps
        D = make_pose(Rotation.from_euler("z", yaw_per_s * s).as_matrix(), np.array([trans_per_s * s, 0.5 * trans_per_s * s, 0]))
        out[i] = D @ T_true[i]
    return out


def make_problem(
    n_frames: int = 300,
    n_static: int = 40,
    n_moving: int = 2,
    obs_per_frame: int = 30,
    fps: float = 30.0,
    sigma_t: float = 0.02,
    sigma_r: float = 0.02,
    outlier_rate: float = 0.0,
    drift_yaw_per_s: float = 0.0,
    drift_trans_per_s: float = 0.0,
    move_frames: int = 60,
    seed: int = 0,
    room: float = 4.0,
    period_s: float = 20.0,
) -> SyntheticProblem:
    rng = np.random.default_rng(seed)
    cams = camera_loop(n_frames, fps, period_s=period_s)
    reported = drift(cams, drift_yaw_per_s, drift_trans_per_s, fps) if (drift_yaw_per_s or drift_trans_per_s) else cams
    n_obj = n_static + n_moving
    ang = rng.uniform(0, 2 * np.pi, n_obj)
    rad = rng.uniform(1.8, room, n_obj)
    pos = np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(0.3, 1.8, n_obj)], axis=1)
    rots = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (n_obj, 1))).as_matrix()
    extents = {j: rng.uniform(0.05, 0.6, 3) for j in range(n_obj)}
    traj = {j: np.repeat(make_pose(rots[j], pos[j])[None], n_frames, axis=0) for j in range(n_obj)}
    moving_ids = list(range(n_static, n_obj))
    moving_at = np.zeros((n_obj, n_frames), dtype=bool)
    for m, j in enumerate(moving_ids):
        # picked up at a random time, carried along a smooth arc, put down elsewhere
        start = int(rng.integers(n_frames // 10, max(n_frames // 10 + 1, n_frames - move_frames - n_frames // 10)))
        end = min(start + move_frames, n_frames - 1)
        p0 = pos[j]
        p1 = p0 + rng.uniform(-1.0, 1.0, 3) * np.array([1, 1, 0.3])
        yaw1 = rng.uniform(-1.5, 1.5)
        for t in range(n_frames):
            s = np.clip((t - start) / max(end - start, 1), 0.0, 1.0)
            u = 0.5 - 0.5 * np.cos(np.pi * s)  # smooth start and stop
            p = (1 - u) * p0 + u * p1 + np.array([0, 0, 0.3 * np.sin(np.pi * u)])
            R = rots[j] @ Rotation.from_euler("z", yaw1 * u).as_matrix()
            traj[j][t] = make_pose(R, p)
        moving_at[j, start : end + 1] = True

    results = []
    for t in range(n_frames):
        T_cw = invert_pose(cams[t])
        centers = np.array([traj[j][t][:3, 3] for j in range(n_obj)])
        pc = centers @ T_cw[:3, :3].T + T_cw[:3, 3]
        in_front = pc[:, 2] > 0.3
        score = np.where(in_front, np.linalg.norm(pc, axis=1), np.inf)
        vis = [int(j) for j in np.argsort(score)[:obs_per_frame] if np.isfinite(score[j])]
        for j in moving_ids:  # a carried object is in view
            if moving_at[j, t] and j not in vis:
                vis.append(j)
        obs = []
        for j in vis:
            Z = T_cw @ traj[j][t]
            st, sr = sigma_t, sigma_r
            Zn = perturb(Z, st, sr, rng)
            if outlier_rate and rng.random() < outlier_rate:
                Zn = perturb(Z, 0.5, 0.5, rng)
            obs.append(Observation(j, t, int(t * 1e9 / fps), Zn, extents[j] * (1 + rng.normal(0, 0.02, 3)),
                                   st, sr, bool(moving_at[j, t]), 500))
        results.append(FrameResult(t, int(t * 1e9 / fps), reported[t].copy(), [], obs, []))
    return SyntheticProblem(results, cams, traj, extents, moving_ids, fps)


def split_track(problem: SyntheticProblem, track: int, new_id: int, merge_frame: int | None = None,
                switch_frame: int | None = None) -> SyntheticProblem:
    """Relabel ``track``'s observations before ``switch_frame`` (default the
    first half of its observations) as ``new_id``, then emit ``Merge(track,
    new_id)`` at ``merge_frame`` (default its last observation): one object seen as two tracks, later fused."""
    frames = [r.frame_index for r in problem.results if any(o.track_id == track for o in r.observations)]
    sw = frames[len(frames) // 2] if switch_frame is None else switch_frame
    merge_frame = max(sw, merge_frame if merge_frame is not None else frames[-1])
    for r in problem.results:
        for o in r.observations:
            if o.track_id == track and r.frame_index < sw:
                o.track_id = new_id
        if r.frame_index == merge_frame:
            r.merges.append(Merge(track, new_id, merge_frame))
    return problem


def reappear_as_new_tracks(problem: SyntheticProblem, gap_frames: int = 150, id_stride: int = 1000,
                           embeddings: dict[int, np.ndarray] | None = None) -> dict[int, int]:
    """What a tracker on drifted poses does: an object seen again after more
    than ``gap_frames`` comes back under a NEW track id (``id + id_stride * k``
    on its k-th return). Sets every observation's ``embedding`` from
    ``embeddings`` (by original id) when given. Modifies ``problem`` in place;
    returns the original object of every track id used."""
    last: dict[int, int] = {}
    gen: dict[int, int] = {}
    ident: dict[int, int] = {}
    for r in problem.results:
        for o in r.observations:
            g = o.track_id
            if g in last and r.frame_index - last[g] > gap_frames:
                gen[g] = gen.get(g, 0) + 1
            last[g] = r.frame_index
            o.track_id = g + id_stride * gen.get(g, 0)
            ident[o.track_id] = g
            if embeddings is not None:
                o.embedding = embeddings[g]
    return ident
