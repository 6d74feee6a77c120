"""Interaction-guided dynamics (Sec. 3.2): hand regions and the hand-overlap rules.

The paper marks a mask dynamic when it overlaps a Hands23 primary-object
(interacted-object) mask above a threshold, and discards prompts that overlap
the hands themselves. egograph has no hand-object detector; the interaction
region is the hand mask grown by ``interaction_radius_px`` (what touches the
hand), from either

- the sequence's hand masks (``hands/``), or
- Aria MPS wrist/palm poses: discs of radius ``palm_radius_m`` around each
  palm projected into the image (:class:`MpsHandRegions`).

Two rules act on each prompt mask ``M`` with hand mask ``H`` and interaction
region ``I = dilate(H) \\ H``:

- excluded (a hand, or mostly hand): ``|M n H| / |M| > hand_exclude_overlap``;
- dynamic: ``|M n I| / |M| >= dynamic_overlap`` (and ``M`` is not larger than
  ``dynamic_max_area_fraction`` of the image: walls and tables the hand rests
  on are not carried).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from egograph.errors import ConfigError
from egograph.sparse.lifting import project_points
from egograph.types import CameraIntrinsics


def interaction_region(hand_mask: np.ndarray, radius_px: int) -> np.ndarray:
    """``dilate(H, disc(radius_px)) \\ H`` as a bool (H, W) image: the pixels next
    to a hand (an object touched or held by it)."""
    H = np.asarray(hand_mask) > 0
    if radius_px <= 0 or not H.any():
        return np.zeros(H.shape, dtype=bool)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))
    grown = cv2.dilate(H.astype(np.uint8), k) > 0
    return grown & ~H


def overlap_fractions(labels: np.ndarray, ids: np.ndarray, region: np.ndarray) -> np.ndarray:
    """For each id in ``ids`` the fraction of its pixels in ``labels`` that lie
    in the bool image ``region`` (one ``bincount`` over the image)."""
    lab = np.asarray(labels).ravel()
    ids = np.asarray(ids, dtype=np.int64)
    if len(ids) == 0:
        return np.zeros(0)
    n = int(max(lab.max(initial=0), ids.max(initial=0))) + 1
    total = np.bincount(lab, minlength=n)
    inside = np.bincount(lab[np.asarray(region).ravel()], minlength=n)
    return np.where(total[ids] > 0, inside[ids] / np.maximum(total[ids], 1), 0.0)


@dataclass
class HandRules:
    """Per-prompt results of the two hand rules."""

    hand_fraction: np.ndarray  # |M n H| / |M|
    interaction_fraction: np.ndarray  # |M n I| / |M|
    excluded: np.ndarray  # bool
    dynamic: np.ndarray  # bool


def hand_rules(
    labels: np.ndarray,
    ids: np.ndarray,
    pixel_counts: np.ndarray,
    hand_mask: np.ndarray | None,
    radius_px: int,
    exclude_overlap: float,
    dynamic_overlap: float,
    max_area_fraction: float,
    dynamics: bool = True,
) -> HandRules:
    """Apply the exclusion and the dynamic rule (module docstring) to the masks
    ``ids`` of ``labels``. Without a hand mask nothing is excluded or dynamic."""
    m = len(ids)
    if hand_mask is None or not np.any(hand_mask):
        z = np.zeros(m)
        return HandRules(z, z.copy(), np.zeros(m, bool), np.zeros(m, bool))
    H = np.asarray(hand_mask) > 0
    fh = overlap_fractions(labels, ids, H)
    fi = overlap_fractions(labels, ids, interaction_region(H, radius_px)) if dynamics else np.zeros(m)
    excluded = fh > exclude_overlap
    small = np.asarray(pixel_counts, dtype=np.float64) <= max_area_fraction * H.size
    dynamic = dynamics & (fi >= dynamic_overlap) & small & ~excluded if dynamics else np.zeros(m, bool)
    return HandRules(fh, fi, excluded, np.asarray(dynamic, dtype=bool))


def palm_discs(
    palms_world: np.ndarray, T_world_camera: np.ndarray, intrinsics: CameraIntrinsics, radius_m: float
) -> np.ndarray:
    """A uint8 (H, W) hand mask: a filled disc of radius ``f radius_m / z`` pixels
    around each palm position (world, (k, 3); NaN rows = untracked) projected
    into the image; palms behind the camera draw nothing."""
    W, H = intrinsics.width, intrinsics.height
    out = np.zeros((H, W), np.uint8)
    P = np.asarray(palms_world, dtype=np.float64).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) == 0:
        return out
    uv, z = project_points(P, T_world_camera, intrinsics.K)
    for (u, v), d in zip(uv, z):
        if d <= 0.05:
            continue
        r = int(round(intrinsics.fx * radius_m / d))
        if -r <= u < W + r and -r <= v < H + r:
            cv2.circle(out, (int(round(u)), int(round(v))), max(r, 1), 1, thickness=-1)
    return out


class MpsHandRegions:
    """Hand masks from Aria MPS wrist/palm poses (``wrist_and_palm_poses_v2.csv``):
    at a frame's timestamp, both palms (device frame, interpolated to the
    nearest sample) are taken to the world with the MPS trajectory and drawn
    as discs (:func:`palm_discs`). The sequence's timestamps must be on the
    MPS device clock."""

    def __init__(self, hands_csv: str | Path, trajectory_csv: str | Path, radius_m: float = 0.08, max_gap_ns: int = 50_000_000):
        from egograph.io.mps import read_wrist_and_palm_poses
        from egograph.io.trajectory import read_mps_trajectory

        for what, p in (("mps_hands", hands_csv), ("mps_trajectory", trajectory_csv)):
            if not str(p) or not Path(p).is_file():
                raise ConfigError(f"[sparse] hand_source = \"mps\" needs {what} = an existing file, got {str(p)!r}")
        self.hands = read_wrist_and_palm_poses(hands_csv)
        self.trajectory = read_mps_trajectory(trajectory_csv)
        self.radius_m = float(radius_m)
        self.max_gap_ns = int(max_gap_ns)
        self._world = np.stack(
            [self.hands.in_world(self.trajectory, "left"), self.hands.in_world(self.trajectory, "right")], axis=1
        )  # (N, 2, 3)

    def palms_at(self, timestamp_ns: int) -> np.ndarray:
        """(2, 3) world palm positions (left, right) at the nearest sample within
        ``max_gap_ns``; NaN rows where untracked."""
        ts = self.hands.timestamps_ns
        i = int(np.clip(np.searchsorted(ts, timestamp_ns), 0, len(ts) - 1))
        if i > 0 and abs(ts[i - 1] - timestamp_ns) < abs(ts[i] - timestamp_ns):
            i -= 1
        if abs(int(ts[i]) - int(timestamp_ns)) > self.max_gap_ns:
            return np.full((2, 3), np.nan)
        return self._world[i]

    def hand_mask(self, timestamp_ns: int, T_world_camera: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
        return palm_discs(self.palms_at(timestamp_ns), T_world_camera, intrinsics, self.radius_m)
