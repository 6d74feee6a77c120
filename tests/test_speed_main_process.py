"""The main process's fast paths of issue 16, end to end: a run with every one
of them is byte for byte the run with the plain computations they replace
(BOX_PCA's tail selection, the one-pass box/centroid/radius, the centroid
Chamfer bound, mask_links' small-array set routines and cached centroids,
the column-wise inside-box test, the chi2 quantile without scipy.stats)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from run_helpers import run_outputs

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from egograph.synth import generate

    root = tmp_path_factory.mktemp("mp") / "seq"
    generate("tiny", 2, root, frames=24, size=(96, 96), progress=False)
    return root


def _plain(monkeypatch) -> None:
    """Swap every fast path for the computation it replaces."""
    from scipy.stats import chi2

    import egograph.frontend.boxes as boxes
    import egograph.frontend.mask_links as ml
    import egograph.tracking.association as assoc
    import egograph.tracking.fragments as fragments
    import egograph.tracking.track as track
    import egograph.tracking.tracker as tracker

    monkeypatch.setattr(boxes, "SELECT_MIN_POINTS", 1 << 60)  # always the full partition

    def sphere(P, q=0.02, e=0.005):
        m = P.mean(axis=0)
        return boxes.box_pca(P, q, e), m, float(np.sqrt(np.max(np.sum((P - m) ** 2, axis=1))))

    monkeypatch.setattr(track, "box_pca_sphere", sphere)
    monkeypatch.setattr(assoc, "centroid_box_bounds", lambda ca, cb, ia, ib: np.zeros(len(ia)))

    def unique(a, index=False, inverse=False, counts=False):
        out = np.unique(np.asarray(a).ravel(), return_index=index, return_inverse=inverse, return_counts=counts)
        return out

    monkeypatch.setattr(ml, "_unique", unique)
    monkeypatch.setattr(ml, "_isin", np.isin)
    monkeypatch.setattr("egograph.frontend.motion.cached_centroids", lambda r: ml.mask_centroids(r.own, r.P))

    def inside(points, box, margin=0.0):
        local = (np.asarray(points, dtype=np.float64) - np.asarray(box.center)) @ np.asarray(box.rotation)
        return np.all(np.abs(local) <= np.asarray(box.extent) / 2.0 + margin, axis=1)

    monkeypatch.setattr(fragments, "inside_box", inside)
    monkeypatch.setattr(tracker.Tracker, "_chi2_threshold",
                        property(lambda self: float(chi2.ppf(self.cfg.tracker.fusion_chi2_prob, 3))))


def _run(seq, out: Path, mode: str) -> dict[str, bytes]:
    from egograph.config import load_config
    from egograph.pipeline import run_sequence

    cfg = load_config(REPO / "configs" / "dense.toml", {"appearance.embedder": "histhog", "pipeline.mode": mode,
                                                        "pipeline.frontend_process": "off"})
    run_sequence(seq, cfg, out, progress=False)
    return run_outputs(out, ("log.txt",))


@pytest.mark.parametrize("mode", ["online", "heuristic"])
def test_fast_paths_give_the_plain_runs_outputs_byte_for_byte(seq, tmp_path, monkeypatch, mode):
    import egograph.frontend.boxes as boxes

    tails = []
    real = boxes._order_stats
    monkeypatch.setattr(boxes, "SELECT_MIN_POINTS", 64)  # the tail selection on this small scene's clouds too
    monkeypatch.setattr(boxes, "_order_stats", lambda x, r: tails.append(len(x)) or real(x, r))
    fast = _run(seq, tmp_path / "fast", mode)
    assert tails, "the tail selection never ran"
    with monkeypatch.context() as m:
        _plain(m)
        plain = _run(seq, tmp_path / "plain", mode)
    assert sorted(fast) == sorted(plain)
    for name in fast:
        assert fast[name] == plain[name], name
