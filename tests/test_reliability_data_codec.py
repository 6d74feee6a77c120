"""data_codec: the benchmarks' caches (recorded FrameResults, a front end's output) are data-only
blobs read back as data, never pickles."""

import pickle
from dataclasses import dataclass, field

import numpy as np
import pytest

from egograph.observations import FrameResult, Observation
from egograph.reliability.checkpoint import data_codec
from egograph.reliability.state import Malformed


@dataclass
class _Cache:
    frames: list = field(default_factory=list)
    kept: dict = field(default_factory=dict)


def _result(t: int) -> FrameResult:
    ob = Observation(3, t, 1000 * t, np.eye(4), np.ones(3), 0.01, 0.1, False, 120, embedding=np.arange(4.0))
    return FrameResult(t, 1000 * t, np.eye(4), [], [ob], [], 1, {"backend": 1.5})


def test_frame_results_and_an_extra_class_round_trip():
    rs = [_result(t) for t in range(3)]
    back = data_codec().decode(data_codec().encode(rs))
    assert [r.frame_index for r in back] == [0, 1, 2]
    np.testing.assert_array_equal(back[2].observations[0].embedding, np.arange(4.0))
    c = _Cache(frames=rs, kept={0: [1, 2]})
    out = data_codec((_Cache,)).decode(data_codec((_Cache,)).encode(c))
    assert isinstance(out, _Cache) and out.kept == {0: [1, 2]} and out.frames[1].timings_ms == {"backend": 1.5}


def test_a_pickle_or_an_unknown_class_is_refused():
    with pytest.raises(Malformed):
        data_codec().decode(pickle.dumps([_result(0)]))
    blob = data_codec((_Cache,)).encode(_Cache())
    with pytest.raises(Malformed):
        data_codec().decode(blob)  # _Cache is not in the table it is read with
