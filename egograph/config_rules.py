"""The allowed values of every config field (:mod:`egograph.config`).

Every field is checked from its dataclass: its annotation gives the type (int,
float, bool, str), and the first rule of :data:`RULES` whose ``section.key``
pattern (fnmatch) matches gives the range of a number or the values of a
string. A number without a matching rule must be finite and >= 0 (every
threshold, weight, size and count of egograph is), so a field added to a
dataclass is checked without touching this table; a field that may be
negative needs a rule here. Every string field has a rule: its allowed values,
or :data:`TEXT` (free text, e.g. a path); a test enforces it.
"""

from __future__ import annotations

import fnmatch
import functools
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Rule:
    """The allowed values of a field: bounds for numbers, ``choices`` for strings."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[str, ...] | None = None
    free: bool = False  # a string field without fixed values (a path)

    @property
    def for_text(self) -> bool:
        return self.choices is not None or self.free

    def describe(self) -> str:
        if self.free:
            return "any string"
        if self.choices is not None:
            return " | ".join(f'"{c}"' for c in self.choices)
        lo = f"[{self.ge:g}" if self.ge is not None else (f"({self.gt:g}" if self.gt is not None else None)
        hi = f"{self.le:g}]" if self.le is not None else (f"{self.lt:g})" if self.lt is not None else None)
        if lo and hi:
            return f"{lo}, {hi}"
        if lo:
            return (">= " if lo[0] == "[" else "> ") + lo[1:]
        if hi:
            return ("<= " if hi[-1] == "]" else "< ") + hi[:-1]
        return "any"

    def problem(self, v: Any) -> str | None:
        """Why ``v`` is not allowed (None: it is)."""
        if self.free:
            return None
        if self.choices is not None:
            return None if v in self.choices else f"must be one of {', '.join(map(repr, self.choices))}, got {v!r}"
        ok = ((self.ge is None or v >= self.ge) and (self.gt is None or v > self.gt)
              and (self.le is None or v <= self.le) and (self.lt is None or v < self.lt))
        if ok:
            return None
        where = self.describe()
        return f"must lie in {where}, got {v!r}" if "," in where else f"must be {where}, got {v!r}"


POSITIVE = Rule(gt=0)
AT_LEAST_1 = Rule(ge=1)
UNIT = Rule(ge=0, le=1)
NON_NEGATIVE = Rule(ge=0)  # every number without a rule
TEXT = Rule(free=True)  # every string field has a rule: its values, or this

#: (pattern, rule), first match wins: exact keys first, then name patterns that also cover new fields.
RULES: tuple[tuple[str, Rule], ...] = (
    # strings with a fixed set of values
    ("pipeline.mode", Rule(choices=("heuristic", "online", "online-slam", "offline"))),
    ("pipeline.tracker", Rule(choices=("egotrack3d", "osnom"))),
    ("pipeline.variant", Rule(choices=("dense", "sparse"))),
    ("pipeline.frontend_process", Rule(choices=("auto", "on", "off"))),
    ("motion.mode", Rule(choices=("causal", "lookahead"))),
    ("motion.tracker", Rule(choices=("lk", "dis", "lk+dis", "cotracker3"))),
    ("motion.aggregate", Rule(choices=("per_step", "stepwise", "points"))),
    ("motion.near_rule", Rule(choices=("window", "reference"))),
    ("motion.depth_sampling", Rule(choices=("bilinear", "nearest"))),
    ("motion.lk_zero_motion", Rule(choices=("failed", "compete", "off"))),
    ("motion.fill_missing", Rule(choices=("interpolate", "mean"))),
    ("appearance.embedder", Rule(choices=("mobilenetv2", "histhog"))),
    ("backend.robust_kernel", Rule(choices=("huber", "cauchy", "tukey", "none"))),
    ("backend.trajectory_preset", Rule(choices=("", "aria_mps", "tum", "kitti", "vo", "vio"))),
    ("sparse.segmenter", Rule(choices=("sequence",))),
    ("sparse.lifter", Rule(choices=("geometric", "onnx"))),
    ("sparse.up_axis", Rule(choices=("auto", "z", "y", "-y", "-z"))),
    ("loops.up_axis", Rule(choices=("auto", "z", "y", "-y", "-z"))),
    ("sparse.outlier_method", Rule(choices=("cluster", "mode", "mad"))),
    ("sparse.hand_source", Rule(choices=("masks", "mps"))),
    ("sparse.propagator", Rule(choices=("lk", "sam2"))),
    ("sparse.chamfer_on", Rule(choices=("corners", "points"))),
    ("tracker.split_merged", Rule(choices=("split", "drop", "off"))),  # masks over two tracks (fragments.py)
    ("sparse.split_merged", Rule(choices=("drop", "off"))),  # the sparse tracker's (a part has no lifted box)
    ("loops.pose_source", Rule(choices=("auto", "ground_truth", "closed_loop", "open_loop"))),  # backend/keyframes.py
    ("loops.closure", Rule(choices=("auto", "on", "off"))),
    ("loops.closed_loop_preset", Rule(choices=("aria_mps", "tum", "kitti", "vo", "vio"))),  # factors/noise.py
    ("pipeline.mask_dir", TEXT),  # a folder of the sequence
    ("*.*_checkpoint", TEXT),  # local files
    ("*.onnx_*", TEXT),
    ("*.mps_*", TEXT),
    # numbers
    ("motion.window", Rule(ge=2)),  # Eq. 1 sums the displacements i = 2..Delta t
    ("motion.tau_d", UNIT),  # the norm of a mean of unit vectors
    ("*.lk_win_size", Rule(ge=3)),  # OpenCV's LK needs a window larger than 2 px
    ("motion.grid_size", AT_LEAST_1),
    ("motion.min_points_per_mask", AT_LEAST_1),
    ("motion.min_valid_steps", AT_LEAST_1),
    ("motion.seed_subgrid", AT_LEAST_1),
    ("motion.max_step_m", POSITIVE),
    ("motion.max_point_depth_m", POSITIVE),
    ("lifting.max_points_per_detection", AT_LEAST_1),
    ("lifting.outlier_quantile", Rule(ge=0, lt=0.5)),  # trimmed at each end
    ("mask_filter.max_depth_m", POSITIVE),
    ("appearance.crop_size", AT_LEAST_1),
    ("appearance.alpha", UNIT),  # q = alpha q_old + (1 - alpha) q_new (Eq. 5)
    ("association.chamfer_samples", AT_LEAST_1),
    ("tracker.max_points_per_track", AT_LEAST_1),
    ("tracker.merge_tau", UNIT),  # a ratio of voxel counts (Eq. 6)
    ("tracker.score_half_evidence", POSITIVE),
    ("tracker.split_min_share", Rule(gt=0, le=1)),  # shares of a detection's points
    ("tracker.fragment_min_share", Rule(gt=0, le=1)),
    ("tracker.fragment_min_similarity", Rule(ge=-1)),  # a cosine similarity (> 1: never)
    ("tracker.merge_coseen_min_similarity", Rule(ge=-1)),  # a cosine similarity (> 1: never)
    ("tracker.merge_coseen_max_share", UNIT),
    ("tracker.fusion_chi2_prob", Rule(gt=0, lt=1)),  # a probability (its chi-square quantile, 3 dof)
    ("tracker.fusion_young_max_seen", AT_LEAST_1),
    ("tracker.fusion_min_checks", AT_LEAST_1),
    ("tracker.fusion_extent_ratio", Rule(ge=1)),  # a ratio of side lengths
    ("tracker.fusion_min_similarity", Rule(ge=-1)),  # a cosine similarity (> 1: never)
    ("backend.robust_k", POSITIVE),
    ("backend.lag_frames", AT_LEAST_1),
    ("backend.online_prior_window", AT_LEAST_1),
    ("backend.offline_relative_tol", POSITIVE),
    ("tracker.merge_every", AT_LEAST_1),
    ("backend.static_obs_every", AT_LEAST_1),
    ("backend.slam_obs_every", AT_LEAST_1),
    ("loops.keyframe_every", AT_LEAST_1),
    ("loops.keyframe_min_gap", AT_LEAST_1),
    ("loops.keyframe_cull_observers", AT_LEAST_1),
    ("sparse.point_window_frames", AT_LEAST_1),
    ("sparse.min_points", AT_LEAST_1),
    ("sparse.lk_max_corners", AT_LEAST_1),
    ("sparse.amodal_sheet_ratio", POSITIVE),
    ("sparse.amodal_depth_ratio", POSITIVE),
    ("sparse.confidence_n0", POSITIVE),  # c_n = 1 - exp(-n / n0)
    ("sparse.amodal_confidence_scale", UNIT),
    ("sparse.merge_iou", UNIT),
    ("sparse.merge_similarity", Rule(ge=-1, le=1)),  # a cosine similarity
    ("sparse.merge_containment", POSITIVE),  # a share of a box's volume (> 1: off)
    ("*.*sigma*", POSITIVE),  # noise models need sigma > 0
    ("*.*voxel_size_m", POSITIVE),
    ("*.*_fraction", UNIT),
    ("*.*_overlap", UNIT),
    ("*.*_quantile", Rule(ge=0, lt=0.5)),
    ("*.*_confidence", UNIT),
)

#: ``(smaller, larger)`` pairs of keys of one section that must be ordered.
ORDERED: tuple[tuple[str, str], ...] = (
    ("mask_filter.min_depth_m", "mask_filter.max_depth_m"),
)


@functools.cache
def rule_for(section: str, key: str, kind: type) -> Rule | None:
    """The rule of ``section.key`` whose annotation is ``kind`` (None: any value of the type)."""
    dotted = f"{section}.{key}"
    for pattern, rule in RULES:
        if fnmatch.fnmatchcase(dotted, pattern) and rule.for_text == (kind is str):
            return rule
    return NON_NEGATIVE if kind in (int, float) else None
