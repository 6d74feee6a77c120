"""The Table-1 layout on known numbers."""

from __future__ import annotations

from egograph.bench import COLUMNS, format_table, metrics_row


def row(**kw):
    r = {c.key: None for c in COLUMNS}
    r.update(kw)
    return r


def test_metrics_row_reads_the_metrics_schema():
    m = {
        "pcl": {"0.1": 10.0, "0.2": 20.0, "0.3": 30.0, "0.6": 60.0, "0.9": 90.0, "1.2": 100.0, "avg": 51.6667},
        "ap": 12.5, "f1": None,
        "motion": {"precision": 50.0, "recall": 25.0, "tp": 1, "fp": 1, "fn": 3},
    }
    r = metrics_row(m, fps=14.0)
    assert r == {"pcl_0.1": 10.0, "pcl_0.2": 20.0, "pcl_0.3": 30.0, "pcl_0.6": 60.0, "pcl_0.9": 90.0,
                 "pcl_1.2": 100.0, "pcl_avg": 51.6667, "ap": 12.5, "f1": None, "motion_p": 50.0,
                 "motion_r": 25.0, "fps": 14.0}
    # keys written as "0.10" and NaN are understood
    assert metrics_row({"pcl": {"0.10": 7.0, "avg": float("nan")}})["pcl_0.1"] == 7.0
    assert metrics_row({"pcl": {"avg": float("nan")}})["pcl_avg"] is None
    assert all(v is None for v in metrics_row(None).values())


def test_format_table_exact_text_bold_best_and_missing():
    a = row(**{"pcl_0.1": 8.344, "pcl_0.3": 16.5, "pcl_avg": 21.41, "ap": 3.0, "fps": 25.04})
    b = row(**{"pcl_0.1": 56.28, "pcl_0.3": 16.504, "pcl_avg": 63.014, "ap": None, "fps": 9.96})
    text = format_table([("OSNOM", a), ("EgoTrack3D (merge)", b)])
    lines = text.splitlines()
    assert lines[0] == ("| Method | PCL<sub>0.1</sub> | PCL<sub>0.2</sub> | PCL<sub>0.3</sub> | PCL<sub>0.6</sub> | "
                        "PCL<sub>0.9</sub> | PCL<sub>1.2</sub> | Average | AP | F1 | Motion P | Motion R | fps |")
    assert lines[1] == "|:--|" + "|".join(["--:"] * 12) + "|"
    # 16.5 and 16.504 both print as 16.50: a tie, both bold; AP has one value only: not bold;
    # fps is never bold; missing values are en dashes
    assert lines[2] == "| OSNOM | 8.34 | – | **16.50** | – | – | – | 21.41 | 3.00 | – | – | – | 25.0 |"
    assert lines[3] == "| EgoTrack3D (merge) | **56.28** | – | **16.50** | – | – | – | **63.01** | – | – | – | – | 10.0 |"
    assert len(lines) == 4


def test_single_row_has_no_bold():
    text = format_table([("only", row(**{"pcl_0.3": 1.0}))])
    assert "**" not in text
