"""The ``[sparse]`` table of a config (``configs/sparse.toml``), typed.

:class:`~egograph.config.Config` keeps tables of optional variants in
``cfg.extra``; :func:`sparse_config` turns ``cfg.extra["sparse"]`` into a
:class:`SparseConfig` with the same strict rules as the core tables (unknown
keys and wrong types are :class:`~egograph.errors.ConfigError` s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egograph.config import Config, _build
from egograph.errors import ConfigError

UP_AXES = {"z": (0.0, 0.0, 1.0), "y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0)}


@dataclass
class SparseConfig:
    """EgoTrack3D-Sparse (Sec. 3.2). Thresholds in pixels are of the stored image."""

    # --- masks and prompts
    segmenter: str = "sequence"  # "sequence": the masks of pipeline.mask_dir (e.g. masks_pred)
    min_area_px: int = 60  # prompts of smaller masks are ignored
    border_margin_px: int = 4  # prompts whose 2D box comes this close to the border are discarded
    hand_exclude_overlap: float = 0.3  # discard a prompt when this fraction of its mask is hand
    # --- box lifting
    lifter: str = "geometric"  # "geometric" (offline, no model) | "onnx" (BoxerNet-compatible export)
    onnx_model: str = ""  # local path of the exported model, for lifter = "onnx"
    up_axis: str = "auto"  # gravity "up" of the world: auto (ADT: y, else z) | z | y | -y | -z
    point_window_frames: int = 30  # sparse points of this many latest frames are pooled (a SLAM map's recent points)
    dynamic_current_points: bool = True  # dynamic prompts use only this frame's points
    min_depth_m: float = 0.05
    outlier_method: str = "cluster"  # "cluster" (mode band + the depths connected to it) | "mode" (depth-histogram mode, then MAD) | "mad" (MAD around the median)
    outlier_k: float = 3.0  # keep |z - z_ref| <= k * 1.4826 * MAD
    depth_bin_m: float = 0.05  # histogram bin of the "mode" and "cluster" methods
    min_sigma_m: float = 0.01  # floor on the robust depth sigma
    depth_gap_m: float = 0.1  # "cluster": consecutive sorted depths closer than this are one surface
    height_quantile: float = 0.0  # trim this quantile at each end of the vertical span
    min_extent_m: float = 0.02  # floor on box sides (a handful of points span almost nothing)
    prompt_extent: bool = True  # grow the box until its projection covers the 2D prompt
    min_points: int = 3  # fewer inlier points: no box
    amodal_completion: bool = True  # one-face (camera-facing sheet) point sets: grow the box backwards to a prior depth
    amodal_min_points: int = 10  # fewer inliers: too few to call the points a planar sheet
    amodal_sheet_ratio: float = 0.25  # a sheet: points' sd along the view axis < this x their smaller principal sd on the face
    amodal_depth_ratio: float = 0.75  # prior depth = this x visible width (median depth/width of common furniture)
    amodal_depth_min_m: float = 0.05  # floor on the prior depth
    amodal_depth_max_m: float = 0.6  # cap on the prior depth (standard cabinet / wardrobe / appliance depth)
    amodal_confidence_scale: float = 0.8  # completed boxes' confidence is multiplied by this
    confidence_n0: float = 8.0  # c_n = 1 - exp(-n / n0)
    min_confidence: float = 0.3  # boxes below this are discarded
    # --- interaction-guided dynamics
    dynamics: bool = True  # masks touching the interacting hand region are dynamic
    hand_source: str = "masks"  # "masks" (the sequence's hands/) | "mps" (palm discs from MPS wrist/palm poses)
    mps_hands: str = ""  # wrist_and_palm_poses(_v2).csv, for hand_source = "mps"
    mps_trajectory: str = ""  # the MPS closed_loop_trajectory.csv of the same recording
    palm_radius_m: float = 0.08  # disc radius around a projected palm
    interaction_radius_px: int = 6  # the hand mask dilated by this many px is the interaction region
    dynamic_overlap: float = 0.08  # fraction of a mask inside the interaction region to be dynamic
    dynamic_max_area_fraction: float = 0.25  # masks larger than this fraction of the image never are
    # --- dynamic mask associator (2D anchoring)
    anchoring: bool = True
    propagator: str = "lk"  # "lk" (LK points + RANSAC similarity warp) | "sam2" (local checkpoint)
    sam2_checkpoint: str = ""
    anchor_frames: int = 15  # K: frames a dynamic mask is propagated after its last dynamic detection
    anchor_overlap: float = 0.5  # |det n propagated| / |det| to hard-associate
    anchor_reacquire_overlap: float = 0.5  # a dynamic mask re-acquires an anchor that found no detection this frame at this overlap (= anchor_overlap: off; 0.2 and 0.3 measured worse)
    anchor_carry_confidence: float = 0.2  # confidence of an anchored, unlifted prompt's carried box (the previous box moved with its mask)
    # the four below (True / 2) were measured worse on the sparse bench (docs/sparse.md, "Anchoring variants")
    anchor_seed_frames: int = 0  # an anchor this young with no 3D box yet lifts its unlifted prompt from the pooled points (0: off)
    anchor_all_prompts: bool = False  # the associator runs on every kept prompt (False: only on the lifted ones)
    anchor_carry_boxes: bool = False  # an anchored prompt the lifter misses gets the anchor's previous box moved with its mask
    anchor_drop_split_parts: bool = False  # a second detection of an anchored identity in one frame starts no track (False: it goes through Eq. 4)
    lk_max_corners: int = 60
    lk_win_size: int = 15
    ransac_threshold_px: float = 2.0
    # --- tracking
    chamfer_on: str = "corners"  # Eq. 4 Chamfer on "corners" (box corners + centre) or "points"
    max_fused_weight: float = 30.0  # cap on the summed confidence of a static track (keeps it adaptive)
    merge_iou: float = 0.25  # duplicates: 3D box IoU above this ...
    merge_similarity: float = 0.6  # ... and appearance cosine similarity above this
    # --- per-frame segmenters (issue 15; egograph/tracking/fragments.py, docs/sparse.md)
    split_merged: str = "drop"  # a mask over two distinct tracks: "drop" for the frame | "off" (no "split": a part has no lifted box)
    fragment_absorb: bool = True  # an unmatched fragment of a track (points in its box and on its points, alike) updates it
    merge_containment: float = 0.7  # duplicates also merge when the smaller box lies this much in the larger (and alike); > 1: off
    merge_coseen: bool = False  # co-observed tracks merge when tracker.merge_coseen_* hold, on box containment (measured worse: -5.5 AP on kitchen-busy)


def up_axis_name(name: str, meta: dict | None = None) -> str:
    """``up_axis`` with ``auto`` resolved: ``y`` for ADT sequences, whose scene
    frame has gravity along -y, else ``z`` as in the synthetic scenes."""
    if name == "auto":
        return "y" if meta and ("adt" in meta or str(meta.get("source", "")).startswith("adt")) else "z"
    return name


def resolve_up(name: str, meta: dict | None = None) -> np.ndarray:
    """The world's up vector for ``up_axis`` (:func:`up_axis_name` resolves ``auto``)."""
    name = up_axis_name(name, meta)
    if name not in UP_AXES:
        raise ConfigError(f"[sparse] up_axis must be auto or one of {', '.join(UP_AXES)}, got {name!r}")
    return np.array(UP_AXES[name], dtype=np.float64)


_CHOICES = {
    "segmenter": ("sequence",),
    "lifter": ("geometric", "onnx"),
    "outlier_method": ("cluster", "mode", "mad"),
    "hand_source": ("masks", "mps"),
    "propagator": ("lk", "sam2"),
    "chamfer_on": ("corners", "points"),
    "split_merged": ("drop", "off"),
}


def sparse_config(cfg: Config | dict | None) -> SparseConfig:
    """The typed ``[sparse]`` table of ``cfg`` (defaults when it has none)."""
    if cfg is None:
        table = {}
    elif isinstance(cfg, dict):
        table = cfg
    else:
        table = cfg.extra.get("sparse", {})
    if not isinstance(table, dict):
        raise ConfigError("[sparse] must be a table")
    sc = _build(SparseConfig, table, "sparse")
    for key, allowed in _CHOICES.items():
        v = getattr(sc, key)
        if v not in allowed:
            raise ConfigError(f"[sparse] {key} must be one of {', '.join(allowed)}, got {v!r}")
    for key in ("hand_exclude_overlap", "dynamic_overlap", "anchor_overlap", "dynamic_max_area_fraction", "min_confidence",
                "amodal_confidence_scale", "anchor_carry_confidence", "anchor_reacquire_overlap"):
        v = getattr(sc, key)
        if not 0.0 <= v <= 1.0:
            raise ConfigError(f"[sparse] {key} must lie in [0, 1], got {v}")
    if sc.amodal_sheet_ratio <= 0 or sc.amodal_depth_ratio <= 0 or not 0 <= sc.amodal_depth_min_m <= sc.amodal_depth_max_m:
        raise ConfigError("[sparse] amodal_sheet_ratio > 0, amodal_depth_ratio > 0 and 0 <= amodal_depth_min_m <= amodal_depth_max_m are required")
    if sc.anchor_frames < 0 or sc.anchor_seed_frames < 0 or sc.point_window_frames < 1 or sc.min_points < 1:
        raise ConfigError("[sparse] anchor_frames >= 0, anchor_seed_frames >= 0, point_window_frames >= 1 and min_points >= 1 are required")
    resolve_up(sc.up_axis)
    return sc


__all__ = ["SparseConfig", "sparse_config", "resolve_up", "up_axis_name", "UP_AXES"]
