"""The synthetic renderer's back ends: z-buffer rasteriser (hand-computed
coverage and depth) and its agreement with open3d ray casting."""

from __future__ import annotations

import numpy as np
import pytest

from egograph.errors import ConfigError
from egograph.synth.render import HAND_ID, Renderer, resolve_renderer
from egograph.synth.shapes import box
from egograph.types import CameraIntrinsics

from egograph.synth.raster import rasterize

FX = 100.0
C = 49.5  # 100 x 100 image, principal point at the centre


def _quad(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def _draw(P, T, zbuf=None, ids=None, offset=0):
    zbuf = np.full((100, 100), np.inf) if zbuf is None else zbuf
    ids = np.full((100, 100), -1, np.int32) if ids is None else ids
    rasterize(np.ascontiguousarray(P, float), T, FX, FX, C, C, zbuf, ids, offset)
    return zbuf, ids


def _pixel_rays():
    v, u = np.mgrid[0:100, 0:100].astype(float)
    return (u - C) / FX, (v - C) / FX


def test_fronto_parallel_square_covers_the_hand_computed_pixels_at_its_depth():
    # x, y in [-0.5, 0.5] at z = 2: u = 100 x / 2 + 49.5 in [24.5, 74.5] -> pixel centres 25..74
    P, T = _quad([[-0.5, -0.5, 2], [0.5, -0.5, 2], [0.5, 0.5, 2], [-0.5, 0.5, 2]])
    zbuf, ids = _draw(P, T)
    inside = np.zeros((100, 100), bool)
    inside[25:75, 25:75] = True
    assert np.array_equal(np.isfinite(zbuf), inside)
    np.testing.assert_allclose(zbuf[inside], 2.0, rtol=1e-12)
    assert set(np.unique(ids[inside])) == {0, 1} and np.all(ids[~inside] == -1)


def test_tilted_plane_depth_is_exact_perspective_depth():
    # plane z = 2 + 0.5 x: on the ray (a, b, 1) s, s = 2 / (1 - 0.5 a)
    P, T = _quad([[-1, -1, 1.5], [1, -1, 2.5], [1, 1, 2.5], [-1, 1, 1.5]])
    zbuf, _ = _draw(P, T)
    a, b = _pixel_rays()
    s = 2.0 / (1.0 - 0.5 * a)
    x, y = a * s, b * s
    inside = (np.abs(x) < 0.999) & (np.abs(y) < 0.999)
    assert inside.sum() > 1000
    np.testing.assert_allclose(zbuf[inside], s[inside], rtol=1e-10)


def test_floor_reaching_behind_the_camera_is_clipped_at_the_near_plane():
    # the plane y = 1 (1 m below the eye, y down) from z = -5 to z = 10, x in [-50, 50]:
    # a pixel row v sees it at z = FX * 1 / (v - C), visible while z <= 10
    P, T = _quad([[-50, 1, -5], [50, 1, -5], [50, 1, 10], [-50, 1, 10]])
    zbuf, _ = _draw(P, T)
    v = np.arange(100)
    expect = np.where(v - C > 0, FX / np.maximum(v - C, 1e-9), np.inf)
    expect[expect > 10] = np.inf
    for row in (0, 49, 55, 60, 80, 99):
        if np.isfinite(expect[row]):
            np.testing.assert_allclose(zbuf[row], expect[row], rtol=1e-10)
        else:
            assert np.all(np.isinf(zbuf[row])), row
    assert np.isfinite(zbuf[60]).all() and np.isinf(zbuf[59]).all()  # z(60) = 100 / 10.5 < 10, z(59) = 10.53 > 10


def test_nearest_wins_in_either_order_and_coplanar_keeps_the_first():
    near, T = _quad([[-0.5, -0.5, 2], [0.5, -0.5, 2], [0.5, 0.5, 2], [-0.5, 0.5, 2]])
    far = near * [2, 2, 1.5]  # larger square at z = 3
    for first, second, want in ((near, far, 0), (far, near, 10)):
        zbuf, ids = _draw(first, T, offset=0)
        zbuf, ids = _draw(second, T, zbuf, ids, offset=10)
        # the near square's pixels show the near square whichever was drawn first
        centre = ids[40:60, 40:60]
        assert np.all((centre >= want) & (centre < want + 2))
        np.testing.assert_allclose(zbuf[40:60, 40:60], 2.0, rtol=1e-12)
    zbuf, ids = _draw(near, T, offset=0)
    zbuf, ids = _draw(near, T, zbuf, ids, offset=10)  # the same face again: no speckle, the first stays
    assert np.all(ids[np.isfinite(zbuf)] < 2)


def test_triangles_behind_the_camera_or_edge_on_draw_nothing():
    P, T = _quad([[-0.5, -0.5, -2], [0.5, -0.5, -2], [0.5, 0.5, -2], [-0.5, 0.5, -2]])
    assert np.all(np.isinf(_draw(P, T)[0]))
    P, T = _quad([[0, -0.5, 1], [0, -0.5, 3], [0, 0.5, 3], [0, 0.5, 1]])  # the plane x = 0 holds the eye
    assert np.all(np.isinf(_draw(P, T)[0]))


def _scene():
    room = box((6, 6, 3), center=(0, 0, 1.5), color=(0.8, 0.7, 0.6))
    table = box((1.0, 0.8, 0.05), center=(1.5, 0.2, 0.75), color=(0.5, 0.3, 0.2))
    mug = box((0.1, 0.1, 0.12), center=(1.4, 0.1, 0.84), color=(0.9, 0.1, 0.1))
    hand = box((0.09, 0.03, 0.09), center=(1.0, -0.1, 1.0), color=(0.9, 0.7, 0.6))
    T = np.eye(4)
    # at (0, 0, 1.6) looking along +x, pitched down 30 deg: columns x right, y down, z forward
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    fwd = np.array([c, 0, -s])
    right = np.array([0, -1.0, 0])
    T[:3, :3] = np.stack([right, np.cross(fwd, right), fwd], 1)
    T[:3, 3] = [0, 0, 1.6]
    return [(0, room), (1, table)], [(2, mug), (HAND_ID, hand)], T


def test_raster_and_raycast_back_ends_agree():
    intr = CameraIntrinsics(fx=80.0, fy=80.0, cx=79.5, cy=59.5, width=160, height=120)
    static, dynamic, T = _scene()
    out = {}
    for backend in ("raster", "raycast"):
        r = Renderer(intr, backend=backend)
        r.set_static(static)
        out[backend] = r.render(T, dynamic)
    a, b = out["raster"], out["raycast"]
    assert {int(i) for i in np.unique(a.instance)} == {0, 1, 2} and a.hand.any()
    assert np.mean(a.instance == b.instance) > 0.998
    assert np.mean(a.hand == b.hand) > 0.998
    assert np.mean(np.all(a.rgb == b.rgb, -1)) > 0.995
    both = (a.depth > 0) & (b.depth > 0) & (a.instance == b.instance)
    np.testing.assert_allclose(a.depth[both], b.depth[both], rtol=1e-5)
    assert a.depth.dtype == np.float32 and a.instance.dtype == np.int32 and a.hand.dtype == np.uint8


def test_unknown_renderer_is_a_config_error():
    with pytest.raises(ConfigError, match="raster, raycast"):
        resolve_renderer("opengl")
    assert resolve_renderer("auto") == "raster"  # numba is installed


def test_a_vertex_far_outside_the_image_still_draws_the_visible_part():
    # one vertex projects to u ~ 1e20 px (beyond int64): the triangle still covers the right half
    P = np.array([[0.0, -1.0, 1.0], [1e18, 0.0, 1.0], [0.0, 1.0, 1.0]])
    zbuf, _ = _draw(P, np.array([[0, 1, 2]], np.int32))
    assert np.isfinite(zbuf[50, 50:]).all() and np.isinf(zbuf[50, :49]).all()
    np.testing.assert_allclose(zbuf[np.isfinite(zbuf)], 1.0)
