"""The benchmark table, shaped like the paper's Table 1 (pure functions).

A row is read from one ``metrics.json`` (or a mean over sequences) by
:func:`metrics_row`; :func:`format_table` lays rows out as Markdown with the
best value of each quality column in bold, as the paper does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

#: PCL radii of the paper's Table 1 (metres).
PCL_RADII = ("0.1", "0.2", "0.3", "0.6", "0.9", "1.2")


@dataclass(frozen=True)
class Column:
    key: str
    header: str
    higher_is_better: bool = True
    bold_best: bool = True


COLUMNS: tuple[Column, ...] = (
    *(Column(f"pcl_{r}", f"PCL<sub>{r}</sub>") for r in PCL_RADII),
    Column("pcl_avg", "Average"),
    Column("ap", "AP"),
    Column("f1", "F1"),
    Column("motion_p", "Motion P"),
    Column("motion_r", "Motion R"),
    Column("fps", "fps", bold_best=False),
)


def _num(v: Any) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(f) else f


def _pcl(pcl: Mapping[str, Any], r: str) -> float | None:
    if r in pcl:
        return _num(pcl[r])
    for k, v in pcl.items():  # tolerate "0.10" / 0.1 keys
        try:
            if abs(float(k) - float(r)) < 1e-9:
                return _num(v)
        except ValueError:
            continue
    return None


def metrics_row(metrics: Mapping[str, Any] | None, fps: float | None = None) -> dict[str, float | None]:
    """The table's columns from a ``metrics.json`` dict (scores in percent):
    ``pcl[R]`` for each R, ``pcl["avg"]``, ``ap``, ``f1``,
    ``motion.precision``, ``motion.recall``, and ``fps`` (from the run summary)."""
    m = metrics or {}
    pcl = m.get("pcl") or {}
    motion = m.get("motion") or {}
    row: dict[str, float | None] = {f"pcl_{r}": _pcl(pcl, r) for r in PCL_RADII}
    row["pcl_avg"] = _num(pcl.get("avg"))
    row["ap"] = _num(m.get("ap"))
    row["f1"] = _num(m.get("f1"))
    row["motion_p"] = _num(motion.get("precision"))
    row["motion_r"] = _num(motion.get("recall"))
    row["fps"] = _num(fps)
    return row


def _fmt(v: float | None, digits: int) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def format_table(rows: Sequence[tuple[str, Mapping[str, float | None]]], digits: int = 2, fps_digits: int = 1) -> str:
    """A Markdown table: one line per ``(label, row)``, columns :data:`COLUMNS`.
    The best value of every quality column is bold (ties: all of them); a
    missing value prints as an en dash."""
    header = "| Method | " + " | ".join(c.header for c in COLUMNS) + " |"
    rule = "|:--|" + "|".join("--:" for _ in COLUMNS) + "|"
    best: dict[str, float] = {}
    for c in COLUMNS:
        vals = [round(v, digits) for _, r in rows if (v := r.get(c.key)) is not None]
        if c.bold_best and len(vals) > 1:
            best[c.key] = max(vals) if c.higher_is_better else min(vals)
    lines = [header, rule]
    for label, r in rows:
        cells = []
        for c in COLUMNS:
            v = r.get(c.key)
            text = _fmt(v, fps_digits if c.key == "fps" else digits)
            if v is not None and c.key in best and round(v, digits) == best[c.key]:
                text = f"**{text}**"
            cells.append(text)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
