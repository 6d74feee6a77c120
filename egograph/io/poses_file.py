"""``poses.txt``: one TUM line per frame (``timestamp tx ty tz qx qy qz qw``,
seconds with nine decimals), read and written exactly.

Timestamps are integer nanoseconds in memory and written from the integer (no
float), so a sequence's timestamps survive a round trip bit for bit. The
readers check every line and name the line (= frame) of a problem
(``docs/format.md``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egograph.errors import InputError
from egograph.geometry import matrix_to_quat_wxyz, pose_from_tq


# --------------------------------------------------------------------------- timestamps


def format_timestamp_ns(ns: int) -> str:
    """Seconds with exactly nine decimals, written from the integer (no float)."""
    ns = int(ns)
    sign = "-" if ns < 0 else ""
    ns = abs(ns)
    return f"{sign}{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def parse_timestamp_ns(text: str) -> int:
    """Inverse of :func:`format_timestamp_ns`; also accepts any decimal seconds."""
    text = text.strip()
    neg = text.startswith("-")
    if neg:
        text = text[1:]
    whole, _, frac = text.partition(".")
    if not whole.isdigit() or (frac and not frac.isdigit()):
        raise ValueError(f"not a timestamp in seconds: {text!r}")
    frac = (frac + "000000000")[:9]
    ns = int(whole) * 1_000_000_000 + int(frac)
    return -ns if neg else ns


# --------------------------------------------------------------------------- poses.txt (TUM)


def write_tum_line(timestamp_ns: int, T: np.ndarray) -> str:
    q = matrix_to_quat_wxyz(T[:3, :3])
    t = T[:3, 3]
    vals = [t[0], t[1], t[2], q[1], q[2], q[3], q[0]]
    return format_timestamp_ns(timestamp_ns) + " " + " ".join(f"{v:.9f}" for v in vals)


def scan_poses_file(path: Path) -> tuple[np.ndarray, np.ndarray, list[InputError]]:
    """Parse a TUM file ``timestamp tx ty tz qx qy qz qw`` (seconds) without
    stopping at the first problem: ``(timestamps_ns (N,), T (N, 4, 4),
    problems)``, one :class:`InputError` per bad line (naming the line and the
    frame = pose index). The arrays stay aligned with frame numbers: a line
    that cannot be parsed gives a NaN pose and repeats the previous timestamp
    (0 for the first); poses with non-finite values are NaN, non-unit
    quaternions (a non-orthonormal rotation) are normalised; all are reported,
    as are timestamps that do not increase strictly.
    """
    stamps, poses, problems = _scan_poses(path)
    return stamps, poses, [e for _, e in problems]


def _scan_poses(path: Path) -> tuple[np.ndarray, np.ndarray, list[tuple[bool, InputError]]]:
    """:func:`scan_poses_file`, each problem tagged ``structural`` (the line could not be parsed)."""
    path = Path(path)
    if not path.is_file():
        return np.zeros(0, np.int64), np.zeros((0, 4, 4)), [(True, InputError("file is missing", path))]
    stamps: list[int] = []
    poses: list[np.ndarray] = []
    problems: list[tuple[bool, InputError]] = []  # (structural, error)
    last_ts: int | None = None
    frame = 0
    with open(path) as f:
        for lineno, line in enumerate(f, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            parts = s.replace(",", " ").split()
            this = frame
            frame += 1
            if len(parts) != 8:
                problems.append((True, InputError(
                    f"line {lineno}: expected 8 values (timestamp tx ty tz qx qy qz qw), got {len(parts)}", path, this
                )))
                stamps.append(last_ts or 0)
                poses.append(np.full((4, 4), np.nan))
                continue
            try:
                ts = parse_timestamp_ns(parts[0])
                vals = np.array([float(v) for v in parts[1:]], dtype=np.float64)
            except ValueError as e:
                problems.append((True, InputError(f"line {lineno}: {e}", path, this)))
                stamps.append(last_ts or 0)
                poses.append(np.full((4, 4), np.nan))
                continue
            if not np.all(np.isfinite(vals)):
                problems.append((False, InputError(f"line {lineno}: pose has non-finite values (NaN or inf)", path, this)))
                T = np.full((4, 4), np.nan)
            elif not (qn := float(np.linalg.norm(vals[3:]))) > 1e-6:
                problems.append((False, InputError(f"line {lineno}: quaternion is zero (not a rotation)", path, this)))
                T = np.full((4, 4), np.nan)
            else:
                if abs(qn - 1.0) > 1e-3:
                    problems.append((False, InputError(
                        f"line {lineno}: quaternion norm {qn:.6f} is not 1 (rotation not orthonormal)", path, this
                    )))
                q = vals[3:] / qn
                T = pose_from_tq(vals[:3], np.array([q[3], q[0], q[1], q[2]]))
            if last_ts is not None and ts <= last_ts:
                problems.append((False, InputError(
                    f"line {lineno}: timestamp {parts[0]} is not after the previous one "
                    "(timestamps must increase strictly)",
                    path,
                    this,
                )))
            last_ts = ts
            stamps.append(ts)
            poses.append(T)
    if frame == 0:
        problems.append((True, InputError("no poses in file", path)))
    T_all = np.stack(poses) if poses else np.zeros((0, 4, 4))
    return np.array(stamps, dtype=np.int64), T_all, problems


def read_poses_file(path: Path, check: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file ``timestamp tx ty tz qx qy qz qw`` (seconds) into
    ``(timestamps_ns (N,), T_world_camera (N, 4, 4))``.

    With ``check``, every pose must be finite and its quaternion of unit norm,
    and timestamps strictly increasing; the error names the line (= frame).
    Without it only unparseable lines are errors.
    """
    stamps, poses, problems = _scan_poses(Path(path))
    for structural, err in problems:
        if check or structural:
            raise err
    return stamps, poses
