"""FrameSet (a track's seen frames as intervals) behaves as a set of ints."""

import numpy as np

from egograph.tracking.frameset import FrameSet


def test_frameset_matches_python_set_on_random_operations():
    rng = np.random.default_rng(0)
    for trial in range(50):
        a_frames = np.sort(rng.choice(200, size=rng.integers(0, 80), replace=False))
        b_frames = rng.choice(200, size=rng.integers(0, 80), replace=False)  # any order
        a, b = FrameSet(), FrameSet()
        for f in a_frames:
            a.add(int(f))
        for f in b_frames:
            b.add(int(f))
        sa, sb = set(a_frames.tolist()), set(b_frames.tolist())
        assert a == sa and b == sb and len(a) == len(sa) and sorted(b) == sorted(sb)
        assert a.isdisjoint(b) == sa.isdisjoint(sb) == b.isdisjoint(a)
        probe = rng.integers(-5, 205, 30)
        assert [int(p) in a for p in probe] == [int(p) in sa for p in probe]
        a |= b
        assert a == sa | sb and len(a) == len(sa | sb)
        iv = a.intervals()
        assert np.all(iv[1:, 0] > iv[:-1, 1] + 1)  # disjoint and not adjacent


def test_frameset_runs_are_intervals():
    s = FrameSet()
    for f in list(range(0, 1000)) + list(range(5000, 7000)):
        s.add(f)
    assert s.intervals().tolist() == [[0, 999], [5000, 6999]] and len(s) == 3000
    assert 999 in s and 1000 not in s and 4999 not in s and 6999 in s
    assert not s.isdisjoint(FrameSet([6999])) and s.isdisjoint(FrameSet(range(1000, 5000)))
