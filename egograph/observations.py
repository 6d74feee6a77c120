"""The contract between the front end, the tracker, the back end and outputs.

- The front end turns a :class:`~egograph.types.Frame` into :class:`Detection` s.
- The tracker associates them and emits a :class:`FrameResult`: the current
  :class:`TrackState` of every object in the map, the :class:`Observation` s
  the GTSAM back end consumes, and the :class:`Merge` s it performed.
- The back end returns :class:`ObjectEstimate` s, which the tracker adopts as
  the pose of its tracks (``Tracker.apply_estimates``).

Box rotations in observations are *canonicalised* against the track's current
rotation (the axis permutation/sign that is closest to it, with the extent
permuted to match), so that successive observations of one object do not
jump between the 24 equivalent PCA frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from egograph.types import OrientedBox


@dataclass
class Detection:
    """One lifted mask of one frame (Sec. 3.1.3): world points P_j, box o_j,
    appearance q_j, and the motion score of Eq. 2."""

    mask_id: int  # the id of the mask in the input (never used to associate)
    pixel_count: int
    bbox_2d: tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive)
    points: np.ndarray  # (N, 3) world points, voxel-downsampled
    box: OrientedBox  # BOX_PCA(P) in the world frame
    embedding: np.ndarray | None = None  # q_j, L2-normalised
    motion_score: float = 0.0  # m_t^{M_j}
    direction_score: float = 0.0  # |d_t^{M_j}|
    moving: bool = False
    confidence: float = 1.0
    touches_border: bool = False


@dataclass
class TrackState:
    """The public state of one track after a frame."""

    track_id: int
    box: OrientedBox  # world frame; from the graph estimate when a back end runs
    moving: bool
    num_points: int
    first_seen: int
    last_seen: int
    visible: bool  # observed in this frame
    mask_id_counts: dict[int, int] = field(default_factory=dict)  # input mask id -> pixels absorbed
    covariance: np.ndarray | None = None  # 3x3 covariance of the centre, when known
    confidence: float | None = None  # the track's score in [0, 1) (track_score), AP's ranking


@dataclass
class Observation:
    """One measurement of one track at one frame, for the back end.

    ``T_camera_object`` is the detection's box pose in the camera frame,
    ``sigma_t`` (metres) and ``sigma_r`` (radians) the front end's 1-sigma
    noise estimate from point count and extent.
    """

    track_id: int
    frame_index: int
    timestamp_ns: int
    T_camera_object: np.ndarray
    extent: np.ndarray
    sigma_t: float
    sigma_r: float
    moving: bool
    num_points: int
    weight: float = 1.0  # e.g. sparse-lifter confidence
    embedding: np.ndarray | None = None  # the track's appearance q_i (re-identification in the back end)


@dataclass
class Merge:
    """Track ``removed_id`` was fused into ``kept_id`` (Eq. 6)."""

    kept_id: int
    removed_id: int
    frame_index: int
    overlap: float = 0.0


@dataclass
class FrameResult:
    frame_index: int
    timestamp_ns: int
    T_world_camera: np.ndarray
    tracks: list[TrackState]
    observations: list[Observation]
    merges: list[Merge]
    num_detections: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)
    #: tracks that left the map unconfirmed this frame (``[tracker] confirm_hits``): the back end
    #: keeps their landmarks out of what it publishes, re-identifies and fuses in hindsight
    dropped: list[int] = field(default_factory=list)


@dataclass
class ObjectEstimate:
    """The back end's estimate of one object (static landmark or the current
    node of a moving object)."""

    track_id: int
    T_world_object: np.ndarray
    extent: np.ndarray
    covariance: np.ndarray | None = None  # 6x6 (rot, trans) in GTSAM's tangent order, or None
    moving: bool = False

    @property
    def box(self) -> OrientedBox:
        return OrientedBox.from_pose(self.T_world_object, self.extent)

    @property
    def position_covariance(self) -> np.ndarray | None:
        """3x3 covariance of the centre in the world frame."""
        if self.covariance is None:
            return None
        R = self.T_world_object[:3, :3]
        return R @ self.covariance[3:, 3:] @ R.T


@dataclass
class TrackSummary:
    """Everything the map keeps about one track at the end of a run (for
    ``scene.json`` and the PLY files)."""

    track_id: int
    box: OrientedBox
    num_points: int
    first_seen: int
    last_seen: int
    moving_intervals: list[tuple[int, int]]  # inclusive frame intervals when it moved
    merges: list[Merge]  # merges into this track (it is ``kept_id``)
    mask_id_counts: dict[int, int]
    points: np.ndarray  # (N, 3) world points
    covariance: np.ndarray | None = None  # 3x3 of the centre
    confidence: float | None = None  # the track's score in [0, 1) (track_score)
