"""Object and furniture models composed from primitives.

Each builder takes a seeded ``numpy.random.Generator`` and returns a
:class:`Model` in its own frame: origin at the centre of the base, z up,
x along the long side. Sizes are drawn from ranges typical of household
objects (metres). A model can be placed at several places to make
look-alikes (same shape and colour).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egograph.synth.shapes import (
    Mesh,
    box,
    concat,
    cylinder,
    ellipsoid,
    lathe,
    torus,
    wood_slab,
)


@dataclass
class Model:
    category: str
    mesh: Mesh
    graspable: bool = True

    @property
    def box_local(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, full extent) of the axis-aligned box in the model frame."""
        lo, hi = self.mesh.aabb()
        return (lo + hi) / 2.0, hi - lo

    @property
    def footprint_radius(self) -> float:
        lo, hi = self.mesh.aabb()
        return float(np.hypot(*np.maximum(np.abs(lo[:2]), np.abs(hi[:2]))))

    @property
    def height(self) -> float:
        lo, hi = self.mesh.aabb()
        return float(hi[2] - lo[2])


PALETTE = np.array(
    [
        [0.85, 0.20, 0.18], [0.15, 0.45, 0.80], [0.95, 0.75, 0.15], [0.20, 0.65, 0.30],
        [0.92, 0.92, 0.90], [0.12, 0.12, 0.14], [0.60, 0.30, 0.65], [0.95, 0.50, 0.15],
        [0.35, 0.75, 0.80], [0.75, 0.55, 0.40], [0.90, 0.45, 0.60], [0.50, 0.52, 0.55],
    ],
    dtype=np.float32,
)
WOODS = np.array([[0.55, 0.38, 0.22], [0.72, 0.55, 0.36], [0.40, 0.27, 0.16], [0.82, 0.70, 0.52]], np.float32)
FABRICS = np.array([[0.30, 0.35, 0.45], [0.55, 0.22, 0.20], [0.45, 0.50, 0.40], [0.62, 0.60, 0.58]], np.float32)


def _color(rng: np.random.Generator) -> np.ndarray:
    c = PALETTE[rng.integers(len(PALETTE))]
    return np.clip(c * rng.uniform(0.85, 1.1), 0.0, 1.0).astype(np.float32)


# --------------------------------------------------------------------------- small objects


def mug(rng):
    r, h = rng.uniform(0.035, 0.048), rng.uniform(0.085, 0.11)
    c, band = _color(rng), _color(rng)
    prof = [[r, 0.0], [r, 0.35 * h], [r, 0.6 * h], [r, h], [0.85 * r, h], [0.85 * r, 0.08 * h]]
    body = lathe(np.array(prof), [c, band, c, c, c * 0.6], closed_top=False)
    handle = torus(0.26 * h, 0.008, center=(r + 0.08 * h, 0.0, 0.52 * h), color=c)
    return Model("mug", concat([body, handle]))


def bottle(rng):
    r, h = rng.uniform(0.028, 0.042), rng.uniform(0.18, 0.28)
    c, label, cap = _color(rng), _color(rng), _color(rng)
    prof = [[r, 0.0], [r, 0.3 * h], [r, 0.6 * h], [r, 0.7 * h], [0.35 * r, 0.85 * h], [0.35 * r, 0.93 * h],
            [0.4 * r, 0.93 * h], [0.4 * r, h]]
    return Model("bottle", lathe(np.array(prof), [c, label, c, c, c, cap, cap]))


def bowl(rng):
    r, h = rng.uniform(0.06, 0.1), rng.uniform(0.045, 0.07)
    c = _color(rng)
    prof = [[0.5 * r, 0.0], [0.8 * r, 0.35 * h], [r, h], [0.93 * r, h], [0.72 * r, 0.4 * h], [0.0, 0.12 * h]]
    return Model("bowl", lathe(np.array(prof), [c, c, c, c * 0.8, c * 0.8], closed_top=False))


def can(rng):
    r, h = rng.uniform(0.032, 0.036), rng.uniform(0.11, 0.125)
    c, label = _color(rng), _color(rng)
    prof = [[0.9 * r, 0.0], [r, 0.05 * h], [r, 0.3 * h], [r, 0.75 * h], [r, 0.95 * h], [0.9 * r, h]]
    return Model("can", lathe(np.array(prof), [c * 0.7, c, label, c, c * 0.7]))


def vase(rng):
    r, h = rng.uniform(0.05, 0.08), rng.uniform(0.18, 0.3)
    c = _color(rng)
    prof = [[0.6 * r, 0.0], [r, 0.3 * h], [0.9 * r, 0.6 * h], [0.45 * r, 0.85 * h], [0.6 * r, h]]
    return Model("vase", lathe(np.array(prof), [c, c, c * 0.9, c]))


def plate(rng):
    r = rng.uniform(0.1, 0.14)
    c = _color(rng)
    prof = [[0.7 * r, 0.0], [0.8 * r, 0.012], [r, 0.022], [0.0, 0.022]]
    return Model("plate", lathe(np.array(prof), [c, c, c * 0.92], closed_top=False))


def small_box(rng):
    e = np.array([rng.uniform(0.08, 0.25), rng.uniform(0.06, 0.18), rng.uniform(0.04, 0.18)])
    c, lid = _color(rng), _color(rng)
    body = box(e * [1, 1, 0.85], center=(0, 0, e[2] * 0.425), color=c)
    top = box(e * [1.01, 1.01, 0.15], center=(0, 0, e[2] * 0.925), color=lid)
    return Model("box", concat([body, top]))


def book(rng):
    e = np.array([rng.uniform(0.15, 0.25), rng.uniform(0.11, 0.17), rng.uniform(0.015, 0.05)])
    cover = _color(rng)
    pages = box(e * [0.97, 0.95, 0.9], center=(0.005, 0, e[2] / 2), color=(0.93, 0.91, 0.85))
    spine = box((0.006, e[1], e[2]), center=(-e[0] / 2 + 0.003, 0, e[2] / 2), color=cover)
    lo = box((e[0], e[1], 0.003), center=(0, 0, 0.0015), color=cover)
    hi = box((e[0], e[1], 0.003), center=(0, 0, e[2] - 0.0015), color=cover)
    return Model("book", concat([pages, spine, lo, hi]))


def utensil(rng):
    L = rng.uniform(0.15, 0.2)
    c = np.array([0.78, 0.78, 0.8], np.float32) if rng.random() < 0.6 else WOODS[rng.integers(len(WOODS))]
    handle = box((0.65 * L, 0.014, 0.006), center=(-0.175 * L, 0, 0.003), color=c)
    head = ellipsoid((0.18 * L, 0.022, 0.006), center=(0.32 * L, 0, 0.006), color=c)
    return Model("utensil", concat([handle, head]))


def plant(rng):
    r, h = rng.uniform(0.05, 0.08), rng.uniform(0.07, 0.11)
    pot = lathe(np.array([[0.75 * r, 0.0], [r, h], [0.9 * r, h]]), [(0.7, 0.35, 0.22), (0.35, 0.22, 0.12)])
    green = np.array([0.18, rng.uniform(0.45, 0.6), 0.2], np.float32)
    leaves = [ellipsoid((1.3 * r, 1.3 * r, 1.1 * r), center=(0, 0, h + r), color=green)]
    for k in range(3):
        a = 2 * np.pi * k / 3 + rng.uniform(0, 1)
        leaves.append(ellipsoid((0.7 * r,) * 3, center=(0.7 * r * np.cos(a), 0.7 * r * np.sin(a), h + 1.8 * r),
                                color=green * 1.15))
    return Model("plant", concat([pot] + leaves))


SMALL_OBJECTS = {
    "mug": mug, "bottle": bottle, "bowl": bowl, "can": can, "vase": vase, "plate": plate,
    "box": small_box, "book": book, "utensil": utensil, "plant": plant,
}
# relative frequency of each category on surfaces
SMALL_WEIGHTS = {"mug": 3, "bottle": 3, "bowl": 2, "can": 2, "vase": 1, "plate": 1,
                 "box": 3, "book": 3, "utensil": 2, "plant": 1}

# --------------------------------------------------------------------------- furniture


@dataclass
class Furniture:
    model: Model
    footprint: np.ndarray  # (2,) full size along local x, y
    surfaces: list[tuple[float, np.ndarray, float]]  # (height, (2,) usable size, clearance above)


def _legs(w, d, h, r, color, inset=0.05):
    return [cylinder(r, h, base=(sx * (w / 2 - inset), sy * (d / 2 - inset), 0.0), color=color, resolution=8)
            for sx in (-1, 1) for sy in (-1, 1)]


def table(rng, low: bool = False):
    w, d = rng.uniform(0.9, 1.6), rng.uniform(0.6, 0.9)
    h = rng.uniform(0.42, 0.48) if low else rng.uniform(0.72, 0.77)
    wood = WOODS[rng.integers(len(WOODS))]
    top = wood_slab((w, d, 0.04), center=(0, 0, h - 0.02), color=wood)
    m = Model("coffee_table" if low else "table", concat([top] + _legs(w, d, h - 0.04, 0.025, wood * 0.8)), False)
    return Furniture(m, np.array([w, d]), [(h, np.array([w - 0.08, d - 0.08]), 1.0)])


def counter(rng, length: float | None = None):
    w = length if length is not None else rng.uniform(1.2, 2.4)
    d, h = 0.62, 0.9
    body_c = PALETTE[rng.integers(len(PALETTE))] * 0.5 + 0.45
    body = box((w, d - 0.03, h - 0.04), center=(0, -0.015, (h - 0.04) / 2), color=body_c)
    top = wood_slab((w, d, 0.04), center=(0, 0, h - 0.02), color=(0.35, 0.34, 0.33))
    m = Model("counter", concat([body, top]), False)
    return Furniture(m, np.array([w, d]), [(h, np.array([w - 0.06, d - 0.1]), 1.0)])


def shelf(rng):
    w, d, h = rng.uniform(0.8, 1.2), 0.36, rng.uniform(1.5, 1.9)
    wood = WOODS[rng.integers(len(WOODS))]
    n = int(rng.integers(3, 5))
    levels = np.linspace(0.35, h - 0.3, n)
    parts = [box((0.025, d, h), center=(sx * (w / 2 - 0.0125), 0, h / 2), color=wood * 0.85) for sx in (-1, 1)]
    parts.append(box((w, 0.015, h), center=(0, -d / 2 + 0.0075, h / 2), color=wood * 0.7))
    parts.append(wood_slab((w, d, 0.025), center=(0, 0, h - 0.0125), color=wood))
    surfaces = []
    gaps = np.diff(np.concatenate([levels, [h]]))
    for z, gap in zip(levels, gaps):
        parts.append(wood_slab((w - 0.05, d - 0.015, 0.025), center=(0, 0.0075, z - 0.0125), color=wood))
        surfaces.append((float(z), np.array([w - 0.1, d - 0.08]), float(gap - 0.05)))
    surfaces.append((h, np.array([w - 0.06, d - 0.06]), 0.4))
    return Furniture(Model("shelf", concat(parts), False), np.array([w, d]), surfaces)


def chair(rng):
    s, hs = rng.uniform(0.42, 0.48), rng.uniform(0.44, 0.47)
    wood = WOODS[rng.integers(len(WOODS))]
    parts = _legs(s, s, hs - 0.03, 0.018, wood * 0.8, inset=0.03)
    parts.append(box((s, s, 0.03), center=(0, 0, hs - 0.015), color=wood))
    parts.append(box((0.025, s, 0.42), center=(-s / 2 + 0.0125, 0, hs + 0.21), color=wood))
    return Furniture(Model("chair", concat(parts), False), np.array([s, s]), [])


def sofa(rng):
    w, d = rng.uniform(1.7, 2.2), 0.88
    c = FABRICS[rng.integers(len(FABRICS))]
    parts = [
        box((w, d, 0.42), center=(0, 0, 0.21), color=c),
        box((w, 0.2, 0.45), center=(0, -d / 2 + 0.1, 0.42 + 0.225), color=c * 0.9),
        box((0.18, d, 0.22), center=(-w / 2 + 0.09, 0, 0.53), color=c * 0.85),
        box((0.18, d, 0.22), center=(w / 2 - 0.09, 0, 0.53), color=c * 0.85),
    ]
    return Furniture(Model("sofa", concat(parts), False), np.array([w, d]), [])


def sideboard(rng):
    w, d, h = rng.uniform(0.9, 1.4), 0.45, rng.uniform(0.75, 0.85)
    wood = WOODS[rng.integers(len(WOODS))]
    parts = [wood_slab((w, d, h - 0.1), center=(0, 0, 0.1 + (h - 0.1) / 2), color=wood)]
    parts += _legs(w, d, 0.1, 0.02, wood * 0.6, inset=0.06)
    return Furniture(Model("sideboard", concat(parts), False), np.array([w, d]), [(h, np.array([w - 0.06, d - 0.06]), 1.0)])


FURNITURE = {"table": table, "coffee_table": lambda rng: table(rng, low=True), "counter": counter,
             "shelf": shelf, "chair": chair, "sofa": sofa, "sideboard": sideboard}


def hand_mesh() -> Mesh:
    """A right hand with forearm in the hand frame: palm centred at the
    origin, fingers along +x, the palm plane spanned by x and z (thin in y),
    the forearm along -x."""
    skin = np.array([0.86, 0.64, 0.52], np.float32)
    parts = [box((0.09, 0.028, 0.085), center=(0.0, 0.0, 0.0), color=skin)]
    for k, (zc, L) in enumerate(zip((0.03, 0.01, -0.01, -0.03), (0.07, 0.08, 0.075, 0.06))):
        parts.append(cylinder(0.0085, L, base=(0.045, 0.004, zc), axis="x", color=skin * 0.97, resolution=8))
    parts.append(cylinder(0.01, 0.06, base=(0.0, 0.02, 0.035), axis="y", color=skin * 0.95, resolution=8))
    parts.append(cylinder(0.032, 0.36, base=(-0.405, 0.0, 0.0), axis="x", color=skin * 0.9, resolution=12))
    parts.append(cylinder(0.042, 0.14, base=(-0.405, 0.0, 0.0), axis="x", color=(0.25, 0.3, 0.45), resolution=12))
    return concat(parts)
