"""Fusion by pose consistency (issue 15, ``merging.fuse_young_tracks``): a young
track within its and an older track's centre covariance of that track's pose,
alike in extent and appearance, is fused into it; beside Eq. 6's voxel rule.

Objects are voxel cells as in ``test_tracking_fragments.py`` (1 cm cells)."""

import numpy as np

from egograph.config import Config, load_config
from egograph.tracking.merging import extent_agreement, fuse_young_tracks, mahalanobis_sq
from egograph.tracking.tracker import Tracker
from tracking_builders import det, frame, pts, shell

BOX = shell((0, 0, 0), (19, 9, 9))  # a 20 x 10 x 10 cm box
A = np.array([1.0, 0.0, 0.0])
B = np.array([0.0, 1.0, 0.0])


def _cfg(**tracker) -> Config:
    cfg = Config()
    cfg.tracker.merge_tau = 0.6  # above Eq. 6's largest ratio (1/2): only the fusion rule can merge
    cfg.tracker.fragment_absorb = False  # the re-detection must start a track, not update one as a fragment
    cfg.tracker.fusion_min_checks = 1
    for k, v in tracker.items():
        setattr(cfg.tracker, k, v)
    return cfg


def _respawned(cfg: Config, P_young, emb=A, seen=12) -> Tracker:
    """An object seen ``seen`` frames, then one frame whose detection of ``P_young``
    does not associate (Eq. 4 refuses every pair) and starts a young track."""
    tr = Tracker(cfg)
    for i in range(seen):
        tr.step(frame(i), [det(5, pts(BOX), emb=A)])
    max_cost = cfg.association.max_cost
    cfg.association.max_cost = -1.0
    tr.step(frame(seen), [det(6, P_young, emb=emb)])
    cfg.association.max_cost = max_cost
    return tr


def test_a_respawned_track_within_the_covariance_is_fused():
    tr = _respawned(_cfg(), pts(BOX) + [0.01, 0.0, 0.0])
    assert sorted(tr.tracks) == [1]  # without the rule: tracks 1 and 2 (see the next test)
    assert [(m.kept_id, m.removed_id, m.overlap) for m in tr.merges] == [(1, 2, 0.0)]
    assert tr.tracks[1].mask_id_counts[6] > 0


def test_without_the_rule_the_duplicate_stays():
    tr = _respawned(_cfg(fusion_mahalanobis=False), pts(BOX) + [0.01, 0.0, 0.0])
    assert sorted(tr.tracks) == [1, 2]


def test_outside_the_covariance_or_unlike_it_is_not_fused():
    far = _respawned(_cfg(), pts(BOX) + [0.15, 0.0, 0.0])  # 15 cm: d^2 = 0.0225 / 5e-4 = 45 > chi2_3(0.999) = 16.3
    assert sorted(far.tracks) == [1, 2]
    unlike = _respawned(_cfg(), pts(BOX) + [0.01, 0.0, 0.0], emb=B)
    assert sorted(unlike.tracks) == [1, 2]
    longer = _respawned(_cfg(), pts(shell((0, 0, 0), (59, 9, 9))))  # 3x as long: the extents disagree
    assert sorted(longer.tracks) == [1, 2]
    # with the extent test opened, the covariance decides: a 60 cm box seen once has sigma_t = 6 cm, 20 cm off is within
    assert sorted(_respawned(_cfg(fusion_extent_ratio=3.5), pts(shell((0, 0, 0), (59, 9, 9)))).tracks) == [1]
    a_bit = _respawned(_cfg(), pts(shell((0, 0, 0), (29, 9, 9))))  # 30 cm long, centre 5 cm off: d^2 ~ 2.5
    assert sorted(a_bit.tracks) == [1]
    strict = _respawned(_cfg(fusion_extent_ratio=1.2), pts(shell((0, 0, 0), (29, 9, 9))))
    assert sorted(strict.tracks) == [1, 2]


def test_the_covariance_comes_from_the_observations():
    tr = _respawned(_cfg(fusion_mahalanobis=False), pts(BOX) + [0.01, 0.0, 0.0])
    S_old, S_young = tr._centre_covariance(tr.tracks[1]), tr._centre_covariance(tr.tracks[2])
    assert np.allclose(S_old, 0.01 ** 2 * np.eye(3))  # 12 observations of sigma_t ~ 2 cm: the 1 cm floor
    assert np.isclose(S_young[0, 0], 1.0 / tr._obs_info[2]) and S_young[0, 0] > S_old[0, 0]


def test_pure_function_streak_and_helpers():
    cfg = _cfg(fusion_mahalanobis=False)
    tr = _respawned(cfg, pts(BOX) + [0.01, 0.0, 0.0])
    streak: dict = {}
    args = (tr._centre_covariance, 10, 11.34, 1.5, 0.7, lambda t: True, streak, 2)
    assert fuse_young_tracks(tr.tracks, {2}, 12, *args) == []  # first check: the streak is 1 of 2
    assert streak == {(2, 1): 1}
    m = fuse_young_tracks(tr.tracks, {2}, 13, *args)
    assert [(x.kept_id, x.removed_id) for x in m] == [(1, 2)] and sorted(tr.tracks) == [1] and streak == {}
    assert np.isclose(mahalanobis_sq(np.array([0.1, 0, 0]), 0.01 * np.eye(3)), 1.0)
    assert extent_agreement([0.1, 0.2, 0.3], [0.6, 0.1, 0.2]) == 2.0  # sorted sides: 0.3 vs 0.6


def test_moving_tracks_are_never_fused():
    tr = _respawned(_cfg(fusion_mahalanobis=False), pts(BOX) + [0.01, 0.0, 0.0])
    args = (tr._centre_covariance, 10, 11.34, 1.5, 0.7, lambda t: False)
    assert fuse_young_tracks(tr.tracks, {2}, 12, *args) == []


def test_config_keys_are_checked():
    import pytest

    from egograph.config import ConfigError

    with pytest.raises(ConfigError, match="fusion_chi2_prob"):
        load_config("dense", overrides={"tracker.fusion_chi2_prob": 1.0})


def test_a_protected_pair_is_never_fused():
    """The sparse tracker passes its anchor protection (distinct active dynamic-mask anchors)."""
    tr = _respawned(_cfg(fusion_mahalanobis=False), pts(BOX) + [0.01, 0.0, 0.0])
    args = (tr._centre_covariance, 10, 11.34, 1.5, 0.7, lambda t: True, None, 1)
    assert fuse_young_tracks(dict(tr.tracks), {2}, 12, *args, protected=lambda y, l: True) == []
    assert len(fuse_young_tracks(dict(tr.tracks), {2}, 12, *args, protected=lambda y, l: False)) == 1
