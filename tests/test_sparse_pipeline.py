"""End to end on the tiny synthetic preset: ``egograph run`` with configs/sparse.toml
produces tracks from predicted masks and sparse points; bad input names file and frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from egograph.config import load_config
from egograph.errors import InputError
from egograph.io.sequence import open_sequence
from egograph.pipeline import run_sequence
from egograph.sparse.frontend import SparseFrontEnd
from egograph.synth import generate


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("sparse") / "tiny"
    generate("tiny", 0, out, frames=20, size=(160, 120), progress=False, points_per_frame=600)
    return out


def test_sparse_run_on_tiny(tiny, tmp_path):
    cfg = load_config("configs/sparse.toml", {"appearance.embedder": "histhog"})
    s = run_sequence(tiny, cfg, tmp_path / "run", progress=False)
    assert s.num_frames == 20 and s.num_objects >= 3
    lines = (tmp_path / "run" / "tracks.jsonl").read_text().splitlines()
    assert len(lines) == 20 and len(json.loads(lines[-1])["objects"]) == s.num_objects


def test_missing_points_is_an_input_error(tiny):
    seq = open_sequence(tiny, mask_dir="masks_pred")
    cfg = load_config("configs/sparse.toml", {"appearance.embedder": "histhog"})
    fe = SparseFrontEnd(cfg, seq.intrinsics, source=tiny, meta=seq.meta)
    f = seq.frame(3)
    f.points_world = None
    with pytest.raises(InputError) as e:
        list(fe.push(f))
    assert "points" in str(e.value) and "3" in str(e.value)
    f = seq.frame(4)
    f.points_world = np.full((5, 3), np.nan)
    with pytest.raises(InputError, match="non-finite"):
        list(fe.push(f))
