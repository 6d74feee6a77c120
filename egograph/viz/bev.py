"""Bird's-eye view of a run's final scene, in the style of the paper's Fig. 5:
GT boxes blue, correctly placed predictions green, predictions displaced by
more than R (0.3 m) orange, duplicate tracks of one GT object red, the camera
path as a red line."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egograph.types import OrientedBox

CORRECT, DISPLACED, DUPLICATE, UNMATCHED = "correct", "displaced", "duplicate", "unmatched"

COLORS = {
    "gt": "#1f5fd6",
    CORRECT: "#2ca02c",
    DISPLACED: "#ff8c00",
    DUPLICATE: "#d62728",
    UNMATCHED: "#8c8c8c",
    "prediction": "#2ca02c",
    "camera": "#d62728",
}


def classify_predictions(
    track_ids: np.ndarray,
    track_gt: np.ndarray,
    track_centers: np.ndarray,
    gt_ids: np.ndarray,
    gt_centers: np.ndarray,
    track_visible: np.ndarray | None = None,
    radius: float = 0.3,
) -> np.ndarray:
    """Label each prediction of the final scene (paper Fig. 5 colours).

    A track stands for GT object ``track_gt[i]`` (its dominant mask id mapped
    to GT, -1 for none). Among the tracks standing for one GT object the first
    is the one PCL compares (egograph.eval's rule: a track visible in the last
    frame before an out-of-view one, then the smallest id); the others are
    ``"duplicate"``. The first is ``"correct"`` when ``||c_i - c_gt|| <= R``
    (``R = radius``), else ``"displaced"``. Tracks with no GT counterpart
    among ``gt_ids`` (or whose GT has no box, NaN centre) are ``"unmatched"``.

    Args:
        track_ids: (M,) track ids.
        track_gt: (M,) GT instance id per track, -1 for none.
        track_centers: (M, 3) final box centres.
        gt_ids: (G,) GT ids that count (e.g. those seen up to the final frame).
        gt_centers: (G, 3) their final box centres.
        track_visible: (M,) visible in the final frame (default: all).
    Returns:
        (M,) array of labels.
    """
    track_ids = np.asarray(track_ids, dtype=np.int64)
    track_gt = np.asarray(track_gt, dtype=np.int64)
    C = np.asarray(track_centers, dtype=np.float64).reshape(-1, 3)
    gt_ids = np.asarray(gt_ids, dtype=np.int64)
    G = np.asarray(gt_centers, dtype=np.float64).reshape(-1, 3)
    M = len(track_ids)
    vis = np.ones(M, bool) if track_visible is None else np.asarray(track_visible, bool)
    labels = np.full(M, UNMATCHED, dtype=object)
    order = np.argsort(gt_ids, kind="stable")
    sorted_ids = gt_ids[order]
    if len(sorted_ids):
        j = np.clip(np.searchsorted(sorted_ids, track_gt), 0, len(sorted_ids) - 1)
        col = np.where((sorted_ids[j] == track_gt) & (track_gt >= 0), order[j], -1)
    else:
        col = np.full(M, -1)
    matched = col >= 0
    matched[matched] = np.all(np.isfinite(G[col[matched]]), axis=1)
    idx = np.flatnonzero(matched)
    if len(idx):
        # first per GT object: by GT column, then visible first, then smallest id
        o = idx[np.lexsort((track_ids[idx], ~vis[idx], col[idx]))]
        first = np.ones(len(o), bool)
        first[1:] = col[o][1:] != col[o][:-1]
        labels[o[~first]] = DUPLICATE
        prim = o[first]
        d = np.linalg.norm(C[prim] - G[col[prim]], axis=1)
        labels[prim] = np.where(d <= radius, CORRECT, DISPLACED)
    return labels


def estimate_up(R_world_camera: np.ndarray, snap_cos: float = 0.9) -> np.ndarray:
    """The world's up direction from camera rotations (N, 3, 3): minus the
    mean camera y axis (OpenCV cameras have y pointing down; a head-worn
    camera is roughly upright). Snapped to the nearest signed world axis when
    within ``acos(snap_cos)`` of it."""
    R = np.asarray(R_world_camera, dtype=np.float64).reshape(-1, 3, 3)
    if len(R) == 0:
        return np.array([0.0, 0.0, 1.0])
    u = -R[:, :, 1].mean(axis=0)
    n = np.linalg.norm(u)
    if n < 1e-9:
        return np.array([0.0, 0.0, 1.0])
    u = u / n
    k = int(np.argmax(np.abs(u)))
    if abs(u[k]) >= snap_cos:
        snapped = np.zeros(3)
        snapped[k] = np.sign(u[k])
        return snapped
    return u


@dataclass(frozen=True)
class BevPlane:
    """Top-view plot axes: ``basis`` (3, 2) maps world points to plot (x, y),
    seen from above (``basis[:, 0] x basis[:, 1] = up``)."""

    basis: np.ndarray
    labels: tuple[str, str]

    def project(self, P: np.ndarray) -> np.ndarray:
        return np.asarray(P, dtype=np.float64) @ self.basis


def bev_plane(up: np.ndarray) -> BevPlane:
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    names = "xyz"
    k = int(np.argmax(np.abs(up)))
    if np.isclose(abs(up[k]), 1.0):
        a, b = (k + 1) % 3, (k + 2) % 3  # e_a x e_b = e_k
        ea, eb = np.eye(3)[a], np.eye(3)[b]
        if up[k] < 0:
            ea, eb, a, b = eb, ea, b, a
        return BevPlane(np.stack([ea, eb], axis=1), (f"{names[a]} [m]", f"{names[b]} [m]"))
    ref = np.eye(3)[int(np.argmin(np.abs(up)))]
    ea = np.cross(ref, up)
    ea /= np.linalg.norm(ea)
    eb = np.cross(up, ea)
    return BevPlane(np.stack([ea, eb], axis=1), ("a [m]", "b [m]"))


def footprints(boxes: list[OrientedBox], plane: BevPlane) -> list[np.ndarray]:
    """The top-view outline (convex hull of the 8 projected corners) of each box."""
    import cv2

    if not boxes:
        return []
    corners = np.stack([b.corners() for b in boxes]) @ plane.basis  # (N, 8, 2)
    return [cv2.convexHull(c.astype(np.float32)).reshape(-1, 2).astype(np.float64) for c in corners]


def render_bev(
    path: Path,
    pred_boxes: list[OrientedBox],
    pred_labels: np.ndarray | None,
    camera_path: np.ndarray,
    plane: BevPlane,
    gt_boxes: list[OrientedBox] | None = None,
    pred_ids: list[int] | None = None,
    gt_links: list[tuple[np.ndarray, np.ndarray]] | None = None,
    title: str = "",
    radius: float = 0.3,
) -> Path:
    """Draw the BEV (``pred_labels`` None: predictions in one colour)."""
    from matplotlib.collections import PolyCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from egograph.viz.plots import new_figure, save_figure

    fig, ax = new_figure((7.5, 7.5))
    handles = []
    if gt_boxes:
        ax.add_collection(PolyCollection(footprints(gt_boxes, plane), facecolors="none", edgecolors=COLORS["gt"], linewidths=1.2, zorder=2))
        handles.append(Patch(facecolor="none", edgecolor=COLORS["gt"], label=f"ground truth ({len(gt_boxes)})"))
    polys = footprints(pred_boxes, plane)
    if pred_labels is None:
        colors = [COLORS["prediction"]] * len(polys)
        if polys:
            handles.append(Patch(facecolor="none", edgecolor=COLORS["prediction"], label=f"prediction ({len(polys)})"))
    else:
        colors = [COLORS[str(l)] for l in pred_labels]
        names = {CORRECT: f"correct (<= {radius:g} m)", DISPLACED: f"displaced (> {radius:g} m)", DUPLICATE: "duplicate", UNMATCHED: "no GT counterpart"}
        for lab in (CORRECT, DISPLACED, DUPLICATE, UNMATCHED):
            n = int(np.sum(pred_labels == lab))
            if n:
                handles.append(Patch(facecolor="none", edgecolor=COLORS[lab], label=f"{names[lab]} ({n})"))
    if polys:
        ax.add_collection(PolyCollection(polys, facecolors="none", edgecolors=colors, linewidths=1.4, zorder=3))
    if gt_links:
        for a, b in gt_links:
            p = plane.project(np.stack([a, b]))
            ax.plot(p[:, 0], p[:, 1], ls=":", lw=0.8, color=COLORS[DISPLACED], zorder=2)
    if pred_ids is not None and len(pred_boxes) <= 150:
        cen = plane.project(np.array([b.center for b in pred_boxes])) if pred_boxes else np.zeros((0, 2))
        for (x, y), i, c in zip(cen, pred_ids, colors):
            ax.text(x, y, str(i), fontsize=6, color=c, ha="center", va="center", zorder=4)
    cam = np.asarray(camera_path, dtype=np.float64).reshape(-1, 3)
    if len(cam):
        c2 = plane.project(cam)
        ax.plot(c2[:, 0], c2[:, 1], color=COLORS["camera"], lw=1.2, zorder=5)
        ax.plot(c2[:1, 0], c2[:1, 1], "o", color=COLORS["camera"], ms=4, zorder=5)
        handles.append(Line2D([], [], color=COLORS["camera"], lw=1.2, label="camera path"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel(plane.labels[0])
    ax.set_ylabel(plane.labels[1])
    ax.grid(True, lw=0.3, alpha=0.5)
    if title:
        ax.set_title(title, fontsize=10)
    if handles:
        ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.85)
    return save_figure(fig, path)
