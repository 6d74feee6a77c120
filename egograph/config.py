"""Typed configuration, loaded from ``configs/*.toml`` (shipped in the package).

Each TOML table maps to one dataclass below; every threshold has a name and a
default (the paper's value where the paper gives one, see ``docs/config.md``).
Unknown sections and keys are errors (with the closest valid name), and every
value is checked against its field's type and the :data:`RULES` table, so a
typo or a wrong number never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import importlib
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from egograph.config_rules import ORDERED, RULES, Rule, rule_for  # noqa: F401  (re-exported)
from egograph.errors import ConfigError


@dataclass
class MaskFilterConfig:
    min_area_px: int = 40  # masks smaller than this are ignored (a grasped object can be ~50 px at 320 x 320)
    border_margin_px: int = 2  # a mask within this many px of the border "touches" it
    drop_border_masks: bool = False  # drop border-touching masks (else: keep, flagged)
    min_depth_m: float = 0.05  # depths outside [min_depth_m, max_depth_m] are invalid
    max_depth_m: float = 10.0  # (see min_depth_m)
    min_valid_depth_fraction: float = 0.3  # of the mask's pixels
    ignore_hand_pixels: bool = True  # remove the frame's hand pixels (its hand mask) from every mask


@dataclass
class LiftingConfig:
    voxel_size_m: float = 0.01  # voxel downsampling of lifted points (Eq. 3)
    max_points_per_detection: int = 2000  # cap on a detection's lifted points (evenly spread)
    outlier_quantile: float = 0.02  # PCA box: trim this quantile at each end per axis
    depth_edge_threshold_m: float = 0.05  # drop mask pixels at depth discontinuities
    min_extent_m: float = 0.005  # floor on box side lengths (degenerate clouds)
    # noisy depth (issue 15, docs/frontend.md): sigma(z) = depth_noise_k z^2
    depth_noise_k: float = 0.0015  # metres per m^2 (0: noise-free depth; no weights, fixed edge threshold)
    depth_edge_sigmas: float = 3.0  # a depth edge also needs a step above this * sqrt(2) sigma(z)
    depth_support_mads: float = 3.0  # drop points whose depth is off the mask's median by more than this many MADs (0: off) ...
    depth_support_floor_m: float = 0.05  # ... and more than this + 3 sigma(z)


@dataclass
class MotionConfig:
    """Eq. 1-2."""

    enabled: bool = True  # false: no motion detection, every detection is static
    grid_size: int = 60  # N: an N x N grid of tracked points
    window: int = 10  # Delta t: frames of a point's trajectory
    tau_m: float = 0.1  # tau_m, metres summed over the window
    tau_d: float = 0.1  # tau_d, |mean unit direction|
    max_point_depth_m: float = 1.0  # only points within 1 m of the camera
    mode: str = "causal"  # "causal" (trailing window, online) or "lookahead" (offline, as in the paper)
    tracker: str = "lk"  # "lk" (OpenCV pyramidal Lucas-Kanade) | "dis" (dense DIS flow) | "lk+dis" (DIS for the points LK loses) | "cotracker3"
    cotracker_checkpoint: str = ""  # local path, for tracker = "cotracker3"
    lk_win_size: int = 11  # LK search window side
    lk_max_level: int = 3  # LK pyramid levels above the image
    fb_threshold_px: float = 1.0  # forward-backward check
    min_points_per_mask: int = 1  # a mask needs this many tracked points to get a motion score
    min_valid_steps: int = 2  # a point needs this many valid displacements in the window
    seed_depth_margin_m: float = 0.25  # track points up to max_point_depth_m + this (they may come closer)
    depth_edge_threshold_m: float = 0.05  # tracked points on depth discontinuities get no 3D position
    max_step_m: float = 0.3  # a per-frame 3D step longer than this is a tracking slip (invalid)
    # Eq. 2 membership: "per_step" (each displacement averaged over the points on the mask at both of its ends;
    # needs mask ids stable over the window) | "stepwise" (points on the mask at the scored frame, means swapped)
    # | "points" (Eq. 1 per point, then Eq. 2)
    aggregate: str = "per_step"
    near_rule: str = "window"  # stepwise/points: the 1 m rule at the scored frame ("reference") or any frame ("window")
    depth_sampling: str = "bilinear"  # depth at tracked points: "bilinear" (valid 2x2 neighbours) | "nearest"
    lk_min_eig_threshold: float = 0.003  # LK drops points whose gradient matrix is weaker (OpenCV minEigThreshold)
    lk_zero_motion: str = "failed"  # LK from zero motion too: for points lost from the static guess | "compete" | "off"
    seed_subgrid: int = 1  # a free grid cell is seeded at the first valid point of an s x s sub-grid (1 = centre only)
    fill_missing: str = "interpolate"  # displacements without points: "interpolate" in time | "mean" of the others
    require_same_mask: bool = False  # stepwise/points: a point counts only on its mask at the scored frame
    mask_link_max_m: float = 0.30  # per_step: masks of consecutive frames no point chain links are linked by mutual-nearest world centroids within this (0 = off; egograph/frontend/mask_links.py)


@dataclass
class AppearanceConfig:
    embedder: str = "mobilenetv2"  # "mobilenetv2" (learned, onnxruntime) or "histhog" (light fallback)
    onnx_cache: str = "~/.cache/egograph/mobilenetv2.onnx"  # the exported embedder (written on first use)
    crop_size: int = 64  # square crop side (px); 64 costs a quarter of 112 (bench_frontend.py --embed-quality)
    alpha: float = 0.9  # q = alpha q_old + (1 - alpha) q_new
    threads: int = 1  # onnxruntime intra-op threads (0 = one per core; 1 is fastest on a shared 2-core machine)


@dataclass
class AssociationConfig:
    """Eq. 4: c_ij = l_iou (1 - IoU) + l_chamfer Chamfer + l_feat (1 - s)."""

    lambda_iou: float = 1.0  # weight of (1 - 3D IoU)
    lambda_chamfer: float = 2.0  # per metre of symmetric mean Chamfer distance
    lambda_feat: float = 0.5  # weight of (1 - cosine similarity of the embeddings)
    max_cost: float = 1.6  # pairs above this cost are never assigned
    max_cost_moving: float = 2.0  # the same, for tracks whose held moving flag is on (held objects jump per frame)
    gate_center_m: float = 1.0  # candidate pairs need centres closer than this (plus box radii)
    chamfer_samples: int = 256  # bounded point samples per cloud for Chamfer


@dataclass
class TrackerConfig:
    """Eq. 5-6 and track bookkeeping."""

    max_points_per_track: int = 20000  # cap on a track's point set P_i (evenly subsampled)
    box_max_points: int = 0  # BOX_PCA of a track (Eq. 5) over at most this many of its points (an even stride of P_i; 0 = all: exact). 4096 changed PCL avg by -1.2 on a 120-frame demo (benchmarks/RESULTS.md)
    merge: bool = True  # merge duplicate tracks (Eq. 6)
    merge_voxel_size_m: float = 0.03  # voxels V(P) of Eq. 6
    merge_tau: float = 0.001  # tau of Eq. 6 (its ratio is at most |V_small| / (|V_small| + |V_big|); docs/tracking.md)
    merge_every: int = 1  # frames between merge checks
    moving_hold_frames: int = 10  # frames a track stays "moving" after its last moving detection
    max_moving_extent_m: float = 0.6  # moving flags of detections / tracks longer than this are ignored (furniture)
    score_half_evidence: float = 5.0  # a track's confidence is E / (E + this), E = sum of its detections' confidences (AP ranking)
    # graph modes on open-loop (drifting) input, where loop closure is on (docs/tracking.md): a track seen in
    # fewer than confirm_hits frames leaves the map once it has gone confirm_window_frames unseen
    confirm_hits: int = 2  # frames a track must be seen in to stay in the map (1: every track stays)
    confirm_window_frames: int = 15  # ... counted from its last sighting
    # per-frame segmenters (issue 15, egograph/tracking/fragments.py, docs/tracking.md)
    split_merged: str = "split"  # a mask over two distinct tracks: "split" by their boxes | "drop" for the frame | "off"
    split_min_share: float = 0.25  # each track's box holds at least this share of the mask's points (exclusively)
    split_margin_m: float = 0.02  # the track boxes grown by this for the split test
    fragment_absorb: bool = True  # an unmatched fragment of a track updates it instead of starting a track
    fragment_min_share: float = 0.8  # share of the fragment's points inside the track's box and on its cloud
    fragment_margin_m: float = 0.03  # the track box grown by this for the fragment test
    fragment_on_cloud_m: float = 0.03  # a fragment point is on the track's cloud within this distance
    fragment_min_similarity: float = 0.5  # cosine similarity of the embeddings, at least
    merge_coseen_containment: float = 0.7  # co-observed tracks still merge (Eq. 6) when |V_i n V_j| / min(|V_i|, |V_j|) >= this ...
    merge_coseen_min_similarity: float = 0.5  # ... and their embeddings' cosine similarity >= this (inf: never) ...
    merge_coseen_max_share: float = 0.5  # ... and they were seen together in at most this share of the less-seen one's frames,
    merge_coseen_absent_frames: int = 10  # ... or the less-seen one is missing from the other's last this many frames (0: off)
    merge_coseen_fragment_max_seen: int = 5  # ... and was itself seen in at most this many frames (a fragment track)
    # fusion by pose consistency (issue 15, merging.fuse_young_tracks, docs/tracking.md)
    fusion_mahalanobis: bool = True  # a young track consistent with an older one's pose within their covariances is fused
    fusion_young_max_seen: int = 10  # young: seen in at most this many frames
    fusion_chi2_prob: float = 0.999  # d^T (S_a + S_b)^-1 d <= the chi-square (3 dof) quantile of this probability ...
    fusion_min_checks: int = 1  # ... in this many consecutive frames of the young track ...
    fusion_extent_ratio: float = 2.0  # ... sorted sides within this factor of each other ...
    fusion_min_similarity: float = 0.6  # ... and embeddings' cosine similarity at least this
    fusion_sigma_floor_m: float = 0.01  # floor on a track's centre sigma from its observations' sigma_t (their bias does not average out)
    # OSNOM-style Lift-Match-Keep baseline (pipeline.tracker = "osnom"): one 3D point per object
    osnom_lambda_dist: float = 1.0  # cost per metre between the object's point and the detection's
    osnom_lambda_feat: float = 0.5  # cost weight of (1 - cosine similarity)
    osnom_gate_m: float = 0.5  # detections farther than this never match
    osnom_max_cost: float = 0.6  # pairs above this cost are never assigned


@dataclass
class BackendConfig:
    trusted_poses: bool = True  # cameras are constants (online / offline without camera refinement)
    robust_kernel: str = "huber"  # "huber" | "cauchy" | "tukey" | "none"
    robust_k: float = 1.345  # the kernel's threshold, in sigmas
    camera_prior_sigma_t: float = 0.02  # metres, input trajectory prior (online-slam / offline)
    camera_prior_sigma_r: float = 0.01  # radians
    odometry_sigma_t: float = 0.005  # metres per frame, relative-pose (odometry) factors
    odometry_sigma_r: float = 0.002  # radians per frame
    motion_sigma_t: float = 0.5  # random walk of moving (hand-held) objects, metres per sqrt(second)
    motion_sigma_r: float = 2.0  # radians per sqrt(second)
    fusion_sigma: float = 1e-3  # tight Between for landmark fusion
    lag_frames: int = 30  # window of the fixed-lag smoother (online-slam), frames
    static_obs_every: int = 10  # trusted cameras: summarise a still static object's observations into one factor per k
    slam_obs_every: int = 3  # camera variables: a factor for every k-th observation of a still static object
    online_bounded: bool = True  # online: one combined prior per landmark, past retired (graph the size of the map)
    retire_after: int = 30  # online_bounded: frames at rest after which an object's past leaves the graph
    online_prior_window: int = 4  # online_bounded: robust summaries per landmark before they fold into its combined prior
    trajectory_preset: str = ""  # "" (use the sigmas above) | "aria_mps" | "tum" | "kitti" | "vo" | "vio" (docs/backend.md)
    relinearize_threshold: float = 0.01  # iSAM2 relinearizes variables whose update exceeds this
    covariances: bool = True  # report each object's pose covariance (marginals)
    slam_covariances_per_frame: int = 0  # online-slam: exact marginals per frame (stalest first); else conditional on cameras
    optimize_cameras_offline: bool = False  # offline: the batch solve refines the cameras too
    offline_relative_tol: float = 1e-4  # batch LM stops when the error drops by less than this fraction


@dataclass
class LoopsConfig:
    """Input-chosen camera trust, the keyframe pose graph and object-level loop
    closure (docs/backend.md, "Loop closure"). ``pose_source = "auto"`` reads
    ``meta.json``'s ``pose_source`` (missing: ``ground_truth``)."""

    pose_source: str = "auto"  # auto | ground_truth | closed_loop | open_loop
    closure: str = "auto"  # auto (on for open_loop) | on | off: keyframe graph + re-identification in online-slam/offline
    # ground_truth: cameras trusted, tight priors (m, rad) so the graph cannot drag them
    trusted_prior_sigma_t: float = 0.001  # ground_truth poses: 1-sigma camera prior, metres
    trusted_prior_sigma_r: float = 0.0005  # ground_truth poses: 1-sigma camera prior, radians
    closed_loop_preset: str = "tum"  # closed-loop SLAM output: a factors/noise.py trajectory preset
    # open_loop: VIO noise per frame, white jitter + random walk (m, rad; walk per sqrt(frame))
    vio_jitter_t_m: float = 0.0015  # open_loop odometry: white jitter per frame, metres
    vio_jitter_r_rad: float = 0.001  # open_loop odometry: white jitter per frame, radians
    vio_walk_t_m: float = 0.002  # open_loop odometry: random walk, metres per sqrt(frame)
    vio_walk_r_rad: float = 0.0005  # open_loop odometry: random walk, radians per sqrt(frame)
    drift_fraction: float = 0.02  # open-loop VIO drifts by about this fraction of the distance walked (published: 1-3 %)
    drift_rad_per_m: float = 0.002  # ... and turns (yaw) by about this per metre walked
    vio_prior_sigma_t: float = 2.0  # fixed-lag window on open-loop poses (closure off): weak absolute prior, metres
    vio_prior_sigma_r: float = 0.3  # ... radians
    vio_tilt_sigma_rad: float = 0.003  # keyframe graph: gravity prior on each keyframe's up (roll/pitch; VIO ~0.1-0.2 deg), rad
    up_axis: str = "auto"  # gravity "up" of the input's world: auto (ADT: y, else z) | z | y | -y | -z
    # keyframe selection (backend/keyframes.py): never sooner than keyframe_min_gap frames after the last
    # one; then a keyframe at keyframe_every frames, or after keyframe_distance_m / keyframe_angle_rad of
    # input motion, or when the view changed (keyframe_min_covisible_fraction)
    keyframe_every: int = 10  # frames between keyframes at most
    keyframe_min_gap: int = 2  # frames between keyframes at least (a fast walk must not make every frame one)
    keyframe_distance_m: float = 0.3  # ... or this far travelled (after keyframe_min_gap frames)
    keyframe_angle_rad: float = 0.26  # ... or turned by this much (radians, after keyframe_min_gap frames)
    keyframe_min_covisible_fraction: float = 0.5  # ... or when fewer of the objects seen now were seen at the keyframe
    batch_updates: bool = True  # keyframe graph: a frame's factors wait for the next keyframe's one iSAM2 update
    relinearize_skip: int = 1  # keyframe graph: iSAM2 relinearizes every this many updates (and at a loop closure)
    relinearize_threshold_rad: float = 0.01  # keyframe graph: iSAM2 relinearizes a pose whose update turns it by more than this
    relinearize_threshold_m: float = 0.05  # ... or moves it by more than this (metres; [backend] relinearize_threshold is the window's)
    # bounded memory (online-slam; offline keeps every keyframe): while the graph holds more than
    # keyframe_budget keyframes, a keyframe older than keyframe_cull_age_frames whose objects all have
    # keyframe_cull_observers other keyframes observing them is culled (its odometry composed)
    keyframe_budget: int = 300  # keyframes kept before redundant ones are culled (0: never cull)
    keyframe_cull_observers: int = 3  # ... every object it observes has this many other observing keyframes
    keyframe_cull_age_frames: int = 300  # ... and it is this many frames old (recent keyframes anchor re-identification)
    reid_every: int = 5  # frames between re-identification tries
    query_age_frames: int = 90  # tracks younger than this (not yet linked) are queries
    min_query_observations: int = 3  # ... seen at least this often (never moving)
    min_landmark_observations: int = 5  # candidates seen at least this often (never moving)
    min_absence_frames: int = 150  # a landmark unseen for this long is a candidate ("out of view")
    max_landmarks: int = 400  # nearest candidates considered per try
    loop_sigma_t: float = 0.02  # m, the loop-closure Between between the two landmarks
    loop_sigma_r: float = 0.05  # rad
    pcm_chi2: float = 12.59  # pairwise consistency gate (chi2, 6 dof, 95 %)
    single_pair_support: int = 2  # a one-object closure needs this many other consistent closures
    lone_closure_min_pairs: int = 4  # a closure no other closure agrees with needs this many objects
    reid_min_similarity: float = 0.8  # appearance gate of re-identification (cosine; reid.ReidParams)
    reid_min_extent_ratio: float = 0.6  # extent gate (per sorted axis, smaller / larger)
    reid_yaw_only: bool = True  # loop-closure corrections: yaw about up_axis + translation (4-DoF: VIO's drift)
    pcm_reference_m: float = 30.0  # PCM's drift between two closures: f d at d = this, as a random walk in distance
    predict_cameras: bool = True  # the front end lifts with the graph's current camera (so revisits match old tracks)
    max_correction_step_m: float = 0.01  # ... changing by at most this per frame (no jump for the motion detector)
    max_correction_step_rad: float = 0.003  # ... and by at most this rotation per frame (radians)
    offline_gnc: bool = True  # offline: GNC with TLS over the loop closures
    second_pass: bool = True  # offline: re-associate landmarks over the smoothed map, fuse duplicates
    second_pass_radius_m: float = 0.15  # offline second pass: landmarks this close (after smoothing) are candidates
    second_pass_min_similarity: float = 0.8  # offline second pass: minimum appearance cosine similarity
    second_pass_extent_ratio: float = 0.7  # offline second pass: minimum ratio of sorted box extents


@dataclass
class PipelineConfig:
    mode: str = "online"  # "heuristic" (the tracker's boxes, no graph) | "online" (iSAM2) | "online-slam" (fixed lag, cameras refined) | "offline" (online, then batch)
    tracker: str = "egotrack3d"  # "egotrack3d" (the paper's tracker) | "osnom" (Lift-Match-Keep baseline)
    variant: str = "dense"  # "dense" (masks + depth, Sec. 3.1) | "sparse" (predicted masks + sparse points, Sec. 3.2)
    mask_dir: str = "masks"  # the sequence's folder of instance masks (masks_pred: predicted ones)
    seed: int = 0  # not read by the pipeline (it is deterministic); kept so configs that set it load
    write_points: bool = True  # write each object's points (RUN/objects/N.ply) beside its box
    frontend_process: str = "auto"  # "auto" (the dense front end in a worker process when this process has >= 2 cores) | "on" | "off" (one process; `egograph run --sequential`); same outputs either way


@dataclass
class Config:
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    mask_filter: MaskFilterConfig = field(default_factory=MaskFilterConfig)
    lifting: LiftingConfig = field(default_factory=LiftingConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    loops: LoopsConfig = field(default_factory=LoopsConfig)
    extra: dict[str, Any] = field(default_factory=dict)  # tables owned by optional variants (e.g. [sparse])

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        extra = d.pop("extra")
        d.update(extra)
        return d


# --------------------------------------------------------------------------- sections

#: Tables of optional variants: kept as dicts in ``Config.extra`` (their modules read them),
#: checked at load time by their dataclass and then by their module's own checker.
OPTIONAL_TABLES: dict[str, tuple[str, str, str]] = {
    "sparse": ("egograph.sparse.config", "SparseConfig", "sparse_config"),
}


def sections() -> dict[str, type]:
    """Every table a config file may have -> its dataclass (core tables, then optional ones)."""
    out = {f.name: f.default_factory for f in dataclasses.fields(Config) if f.name != "extra"}  # type: ignore[misc]
    for name, (module, cls, _) in OPTIONAL_TABLES.items():
        out[name] = getattr(importlib.import_module(module), cls)
    return out


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _unknown(kind: str, names: list[str], valid: list[str]) -> str:
    parts = []
    for n in names:
        close = difflib.get_close_matches(n, valid, n=1)
        parts.append(f"{n} (did you mean {close[0]}?)" if close else n)
    return f"unknown {kind}(s): {', '.join(parts)}; valid: {', '.join(valid)}"


def check_value(cls: type, section: str, key: str, value: Any) -> Any:
    """``value`` of ``section.key`` (a field of ``cls``) checked against the field's type and
    rule; ints given for floats become floats. Raises a ConfigError ``[section] key ...``."""
    kind = _field_types(cls)[key]
    given = value

    def fail(msg: str) -> ConfigError:
        return ConfigError(f"[{section}] {key} {msg}")

    if kind is bool:
        if not isinstance(value, bool):
            raise fail(f"must be true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail(f"must be an integer, got {value!r}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise fail(f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise fail(f"must be a finite number, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise fail(f"must be a string, got {value!r}")
    else:  # another annotation (e.g. a list): the default's type
        default = _default(cls, key)
        if not isinstance(value, type(default)):
            raise fail(f"must be a {type(default).__name__}, got {value!r}")
        return value
    rule = rule_for(section, key, kind)
    problem = None if rule is None else rule.problem(given)
    if problem:
        raise fail(problem)
    return value


def _default(cls: type, key: str) -> Any:
    f = {f.name: f for f in dataclasses.fields(cls)}[key]
    return f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[misc]


def _check_table(cls: type, section: str, table: Any) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ConfigError(f"[{section}] must be a table, got {table!r}")
    valid = list(_field_types(cls))
    unknown = [k for k in table if k not in valid]
    if unknown:
        raise ConfigError(f"[{section}] {_unknown('key', unknown, valid)}")
    return {k: check_value(cls, section, k, v) for k, v in table.items()}


def _check_sections(data: dict[str, Any], known: dict[str, type]) -> None:
    unknown = [s for s in data if s not in known]
    if unknown:
        raise ConfigError(_unknown("section", unknown, list(known)))


def _build(cls, table: dict[str, Any], where: str):
    """``cls(**table)`` with every key and value checked (``where``: the section's name)."""
    return cls(**_check_table(cls, where, table))


def _check_cross(cfg: Config) -> None:
    for small, large in ORDERED:
        (s1, k1), (s2, k2) = small.split("."), large.split(".")
        a, b = getattr(getattr(cfg, s1), k1), getattr(getattr(cfg, s2), k2)
        if not a < b:
            raise ConfigError(f"{small} ({a}) must be smaller than {large} ({b})")


def config_from_dict(data: dict[str, Any]) -> Config:
    """A :class:`Config` from parsed TOML ``data``; every section, key and value is checked."""
    known = sections()
    _check_sections(data, known)
    kwargs: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    for name, table in data.items():
        checked = _check_table(known[name], name, table)
        if name in OPTIONAL_TABLES:
            module, _, checker = OPTIONAL_TABLES[name]
            getattr(importlib.import_module(module), checker)(checked)
            extra[name] = checked
        else:
            kwargs[name] = known[name](**checked)
    cfg = Config(**kwargs, extra=extra)
    _check_cross(cfg)
    return cfg


def validate(cfg: Config) -> None:
    """Check an already built :class:`Config` (e.g. one edited in code) by the same rules."""
    config_from_dict(cfg.to_dict())


# --------------------------------------------------------------------------- files

#: The configs shipped with the package (``egograph/configs``, a link to the repository's ``configs/``).
PACKAGED_DIR = Path(__file__).resolve().parent / "configs"


def packaged_configs() -> list[str]:
    """Names of the packaged configs (``dense``, ``sparse``, ...)."""
    return sorted(p.stem for p in PACKAGED_DIR.glob("*.toml"))


def config_path(path: str | Path | None = None) -> Path:
    """The file ``path`` names: ``None`` is the packaged ``dense.toml``; a bare name such as
    ``"dense"`` or ``"sparse"`` (no folder, no suffix, not a file in the working directory) is
    that packaged config; anything else is a path."""
    if path is None:
        return PACKAGED_DIR / "dense.toml"
    p = Path(path)
    if p.suffix == "" and len(p.parts) == 1 and not p.exists():
        q = PACKAGED_DIR / f"{path}.toml"
        if not q.is_file():
            raise ConfigError(f"{path}: no such config file, nor a packaged config ({', '.join(packaged_configs())})")
        return q
    return p


def read_toml(path: str | Path, what: str = "config") -> dict[str, Any]:
    """Parse a UTF-8 TOML file; every problem is a ConfigError naming the file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: {what} file does not exist" if not p.exists() else f"{p}: not a {what} file (a folder?)")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the {what} file ({e.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark (some editors write one) is not an error
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: not UTF-8 text (byte {e.start}: {e.reason}); TOML files must be UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: invalid TOML ({e})") from None


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Load a TOML config, then apply ``overrides`` of the form ``{"section.key": value}``.

    ``path``: a file, a packaged config's name (``"dense"``, ``"sparse"``) or ``None``
    (the packaged ``dense.toml``: the paper's defaults). Unknown sections and keys, values
    of the wrong type and out-of-range values are ConfigErrors that name the file or the
    override, the key and the allowed values (``docs/config.md``)."""
    p = config_path(path)
    data = read_toml(p)
    known = sections()
    try:
        _check_sections(data, known)
        for name, table in data.items():
            _check_table(known[name], name, table)
    except ConfigError as e:
        raise ConfigError(f"{p}: {e}") from None
    applied = []
    for dotted, value in (overrides or {}).items():
        where = f"override {dotted} = {value!r}"
        applied.append(where)
        section, _, key = dotted.partition(".")
        if not key:
            raise ConfigError(f"{where}: must be section.key")
        try:
            _check_sections({section: None}, known)
            _check_table(known[section], section, {key: value})
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{p}: [{section}] must be a table")
        table[key] = value
    try:
        return config_from_dict(data)
    except ConfigError as e:  # cross-key and variant checks, after the overrides
        raise ConfigError(f"{p}{' with ' + ', '.join(applied) if applied else ''}: {e}") from None


def dump_config(cfg: Config) -> str:
    import tomli_w

    return tomli_w.dumps(cfg.to_dict())
