"""Procedural indoor layouts: rooms with walls and doorways, furniture
against the walls and in the middle, and small objects on every surface.

World frame: z up (gravity -z), floor at z = 0, metres. Rooms are
axis-aligned rectangles on a grid; neighbouring rooms share a wall with a
doorway. Furniture yaw is a multiple of 90 degrees, so footprints are
axis-aligned rectangles (cheap, exact overlap tests).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from egograph.synth.models import FURNITURE, SMALL_OBJECTS, SMALL_WEIGHTS, Furniture, Model
from egograph.synth.shapes import Mesh, box, concat, tiled_floor

WALL_HEIGHT = 2.6
WALL_THICKNESS = 0.1
DOOR_WIDTH = 1.0
DOOR_HEIGHT = 2.1
STAND_OFFSET = 0.5  # metres from a surface's front edge to where the camera stands


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose_xy_yaw(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = yaw_matrix(yaw)
    T[:3, 3] = (x, y, z)
    return T


@dataclass
class Room:
    name: str
    lo: np.ndarray  # (2,) inner min corner
    hi: np.ndarray  # (2,) inner max corner
    kinds: list[str]  # furniture kinds to place


@dataclass
class Surface:
    """A horizontal support: a rectangle of ``size`` at height ``z`` centred at
    ``center`` with yaw ``yaw``; the camera stands at ``stand`` to look at it."""

    id: int
    furniture_id: int
    z: float
    center: np.ndarray  # (2,)
    yaw: float
    size: np.ndarray  # (2,) along the furniture's local x, y
    clearance: float
    stand: np.ndarray  # (2,)
    room: int

    def local_to_world(self, xy: np.ndarray) -> np.ndarray:
        return self.center + xy @ yaw_matrix(self.yaw)[:2, :2].T


@dataclass
class SceneObject:
    """One GT instance: its model and its pose at frame 0 (world, base centre)."""

    id: int
    name: str
    model: Model
    T_world: np.ndarray
    surface: int | None = None  # the surface it rests on (small objects)
    model_key: int = -1  # equal keys = look-alikes


@dataclass
class Layout:
    rooms: list[Room]
    background: Mesh  # floor, walls, ceiling (instance 0)
    objects: list[SceneObject]  # furniture and small objects, ids 1..N
    surfaces: list[Surface]
    free: np.ndarray  # (H, W) bool occupancy grid: True = a person can stand here
    grid_origin: np.ndarray  # (2,) world xy of cell (0, 0)
    grid_res: float
    doors: list[np.ndarray] = field(default_factory=list)

    def object(self, iid: int) -> SceneObject:
        return self.objects[iid - 1]


# --------------------------------------------------------------------------- background


def _walls(xs: np.ndarray, ys: np.ndarray, doors_v: dict, doors_h: dict) -> list[Mesh]:
    """Wall boxes on the grid lines ``xs`` (vertical) and ``ys`` (horizontal);
    ``doors_v[(i, j)]`` is the y of a door in the wall x = xs[i] within row j."""
    color = (0.86, 0.84, 0.8)
    t, H = WALL_THICKNESS, WALL_HEIGHT
    parts: list[Mesh] = []

    def segment(a0, a1, fixed, along_x, door):
        spans = [(a0, a1)] if door is None else [(a0, door - DOOR_WIDTH / 2), (door + DOOR_WIDTH / 2, a1)]
        for s0, s1 in spans:
            L = s1 - s0 + (t if door is None else 0.0)
            c = (s0 + s1) / 2
            if along_x:
                parts.append(box((L, t, H), (c, fixed, H / 2), color))
            else:
                parts.append(box((t, L, H), (fixed, c, H / 2), color))
        if door is not None:
            lh = H - DOOR_HEIGHT
            if along_x:
                parts.append(box((DOOR_WIDTH, t, lh), (door, fixed, DOOR_HEIGHT + lh / 2), color))
            else:
                parts.append(box((t, DOOR_WIDTH, lh), (fixed, door, DOOR_HEIGHT + lh / 2), color))

    for i, x in enumerate(xs):
        for j in range(len(ys) - 1):
            segment(ys[j], ys[j + 1], x, False, doors_v.get((i, j)))
    for j, y in enumerate(ys):
        for i in range(len(xs) - 1):
            segment(xs[i], xs[i + 1], y, True, doors_h.get((i, j)))
    return parts


# --------------------------------------------------------------------------- layout


@dataclass
class LayoutSpec:
    col_widths: list[float]
    row_depths: list[float]
    room_kinds: list[list[str]]  # per room (row-major), furniture kinds
    objects_total: int  # small objects to place over all surfaces
    unique_models: int  # size of the model pool (fewer = more look-alikes)
    room_names: list[str] | None = None
    keep_clear: np.ndarray | None = None  # (K, 2) xy points furniture must stay 0.6 m away from


def _rect_overlap(a_lo, a_hi, b_lo, b_hi) -> bool:
    return bool(np.all(a_lo < b_hi) and np.all(b_lo < a_hi))


def build_layout(spec: LayoutSpec, rng: np.random.Generator) -> Layout:
    xs = np.concatenate([[0.0], np.cumsum(spec.col_widths)])
    ys = np.concatenate([[0.0], np.cumsum(spec.row_depths)])
    ncol, nrow = len(spec.col_widths), len(spec.row_depths)
    rooms: list[Room] = []
    for j in range(nrow):
        for i in range(ncol):
            k = j * ncol + i
            name = spec.room_names[k] if spec.room_names else f"room{k}"
            lo = np.array([xs[i] + WALL_THICKNESS / 2, ys[j] + WALL_THICKNESS / 2])
            hi = np.array([xs[i + 1] - WALL_THICKNESS / 2, ys[j + 1] - WALL_THICKNESS / 2])
            rooms.append(Room(name, lo, hi, list(spec.room_kinds[k])))
    # a doorway in every interior wall segment (rooms form a connected grid)
    doors_v, doors_h, doors = {}, {}, []
    for i in range(1, ncol):
        for j in range(nrow):
            y = rng.uniform(ys[j] + 0.9, ys[j + 1] - 0.9)
            doors_v[(i, j)] = y
            doors.append(np.array([xs[i], y, 0.0]))  # passage along x
    for j in range(1, nrow):
        for i in range(ncol):
            x = rng.uniform(xs[i] + 0.9, xs[i + 1] - 0.9)
            doors_h[(i, j)] = x
            doors.append(np.array([x, ys[j], 1.0]))  # passage along y
    floor_cols = np.array([[0.62, 0.6, 0.56], [0.5, 0.42, 0.34], [0.7, 0.68, 0.66], [0.45, 0.47, 0.5]], np.float32)
    bg: list[Mesh] = []
    for k, r in enumerate(rooms):
        c = (r.lo + r.hi) / 2
        e = r.hi - r.lo + WALL_THICKNESS
        bg.append(tiled_floor(c - e / 2, c + e / 2, floor_cols[k % len(floor_cols)]))
    W, D = xs[-1], ys[-1]
    bg.append(box((W + 0.2, D + 0.2, 0.02), (W / 2, D / 2, WALL_HEIGHT + 0.01), (0.93, 0.93, 0.92)))
    bg += _walls(xs, ys, doors_v, doors_h)
    background = concat(bg)

    objects: list[SceneObject] = []
    surfaces: list[Surface] = []
    footprints: list[tuple[np.ndarray, np.ndarray]] = []  # occupied rects incl. stand spots

    def free_rect(lo, hi, room: Room, margin=0.0) -> bool:
        if np.any(lo < room.lo - 1e-9) or np.any(hi > room.hi + 1e-9):
            return False
        for d in doors:
            if _rect_overlap(lo, hi, d[:2] - 0.8, d[:2] + 0.8):
                return False
        if spec.keep_clear is not None and len(spec.keep_clear):
            q = np.clip(spec.keep_clear, lo, hi)
            if np.min(np.linalg.norm(q - spec.keep_clear, axis=1)) < 0.6:
                return False
        return not any(_rect_overlap(lo - margin, hi + margin, a, b) for a, b in footprints)

    for ri, room in enumerate(rooms):
        for kind in room.kinds:
            for _ in range(40):  # rejection sampling of a free spot
                fur: Furniture = FURNITURE[kind](rng)
                w, d = fur.footprint
                if kind in ("table", "coffee_table", "chair"):
                    yaw = float(rng.choice([0.0, np.pi / 2]))
                    ex = np.array([w, d]) if yaw == 0.0 else np.array([d, w])
                    lo_ok, hi_ok = room.lo + ex / 2 + 0.7, room.hi - ex / 2 - 0.7
                    if np.any(lo_ok > hi_ok):
                        continue
                    c = rng.uniform(lo_ok, hi_ok)
                    front = np.array([-np.sin(yaw), np.cos(yaw)]) * (1 if rng.random() < 0.5 else -1)
                else:  # against a wall, front (+y local) facing the room
                    side = int(rng.integers(4))
                    yaw = [0.0, np.pi / 2, np.pi, -np.pi / 2][side]
                    ex = np.array([w, d]) if side in (0, 2) else np.array([d, w])
                    front = np.array([-np.sin(yaw), np.cos(yaw)])
                    c = np.empty(2)
                    ax = 0 if side in (0, 2) else 1  # the axis along the wall
                    lo_a, hi_a = room.lo[ax] + ex[ax] / 2, room.hi[ax] - ex[ax] / 2
                    if lo_a > hi_a:
                        continue
                    c[ax] = rng.uniform(lo_a, hi_a)
                    other = 1 - ax
                    c[other] = (room.lo[other] + ex[other] / 2 + 0.01) if front[other] > 0 else (room.hi[other] - ex[other] / 2 - 0.01)
                lo, hi = c - ex / 2, c + ex / 2
                if not free_rect(lo, hi, room, margin=0.05):
                    continue
                stand = None
                if fur.surfaces:
                    half_depth = d / 2
                    stand = c + front * (half_depth + STAND_OFFSET)
                    slo, shi = stand - 0.3, stand + 0.3
                    if np.any(slo < room.lo) or np.any(shi > room.hi) or not free_rect(slo, shi, room):
                        continue
                footprints.append((lo, hi))
                if stand is not None:
                    footprints.append((stand - 0.3, stand + 0.3))
                iid = len(objects) + 1
                objects.append(SceneObject(iid, f"{kind}_{iid:03d}", fur.model, pose_xy_yaw(c[0], c[1], 0.0, yaw)))
                for z, size, clear in fur.surfaces:
                    surfaces.append(Surface(len(surfaces), iid, z, c.copy(), yaw, size, clear, stand.copy(), ri))
                break

    # small objects: a pool of models (look-alikes share one) spread over the surfaces
    cats = sorted(SMALL_OBJECTS)
    p = np.array([SMALL_WEIGHTS[c] for c in cats], float)
    pool = [SMALL_OBJECTS[cats[rng.choice(len(cats), p=p / p.sum())]](rng) for _ in range(spec.unique_models)]
    areas = np.array([s.size.prod() for s in surfaces])
    placed: dict[int, list[tuple[np.ndarray, float]]] = {s.id: [] for s in surfaces}
    n_fail = 0
    while sum(len(v) for v in placed.values()) < spec.objects_total and n_fail < 20 * spec.objects_total:
        si = int(rng.choice(len(surfaces), p=areas / areas.sum()))
        s = surfaces[si]
        mk = int(rng.integers(len(pool)))
        m = pool[mk]
        r = m.footprint_radius
        if m.height > s.clearance or 2 * r > s.size.min():
            n_fail += 1
            continue
        xy = rng.uniform(-s.size / 2 + r, s.size / 2 - r)
        if any(np.linalg.norm(xy - q) < r + rq + 0.01 for q, rq in placed[si]):
            n_fail += 1
            continue
        placed[si].append((xy, r))
        w = s.local_to_world(xy)
        iid = len(objects) + 1
        T = pose_xy_yaw(w[0], w[1], s.z, float(rng.uniform(-np.pi, np.pi)))
        objects.append(SceneObject(iid, f"{m.category}_m{mk:02d}_{iid:03d}", m, T, surface=si, model_key=mk))

    res = 0.1
    free, origin = _occupancy(rooms, doors, objects, np.array([xs[-1], ys[-1]]), res)
    return Layout(rooms, background, objects, surfaces, free, origin, res, doors)


def _occupancy(rooms, doors, objects, size, res, radius=0.25):
    """Cells where a person of ``radius`` can stand: inside a room (or a
    doorway), away from walls and furniture footprints."""
    origin = np.array([-0.5, -0.5])
    nx, ny = int(np.ceil((size[0] + 1) / res)), int(np.ceil((size[1] + 1) / res))
    gx = origin[0] + (np.arange(nx) + 0.5) * res
    gy = origin[1] + (np.arange(ny) + 0.5) * res
    X, Y = np.meshgrid(gx, gy)
    free = np.zeros((ny, nx), bool)
    for r in rooms:
        free |= (X > r.lo[0] + radius) & (X < r.hi[0] - radius) & (Y > r.lo[1] + radius) & (Y < r.hi[1] - radius)
    for d in doors:
        half = DOOR_WIDTH / 2 - radius
        along, across = (np.abs(X - d[0]), np.abs(Y - d[1])) if d[2] == 0 else (np.abs(Y - d[1]), np.abs(X - d[0]))
        free |= (along < radius + WALL_THICKNESS) & (across < half)
    for o in objects:
        if o.surface is not None:
            continue
        lo, hi = o.model.mesh.aabb()
        corners = np.array([[lo[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [hi[0], lo[1]]])
        wc = corners @ o.T_world[:2, :2].T + o.T_world[:2, 3]
        a, b = wc.min(0) - radius, wc.max(0) + radius
        free &= ~((X > a[0]) & (X < b[0]) & (Y > a[1]) & (Y < b[1]))
    return free, origin
