"""The benchmark harness: every method on every sequence of a suite, one table.

``egograph bench --suite configs/bench/default.toml`` calls :func:`run_suite`;
suite files are described in :mod:`egograph.bench.suite`, the results folder
in :mod:`egograph.bench.runner`.
"""

from egograph.bench.runner import (
    RunJob,
    RunRecord,
    SuiteResult,
    cached_sequence,
    execute_run,
    prepare_sequence,
    run_suite,
)
from egograph.bench.suite import MethodSpec, SequenceSpec, Suite, load_suite, parse_suite
from egograph.bench.table import COLUMNS, PCL_RADII, format_table, metrics_row

__all__ = [
    "COLUMNS",
    "PCL_RADII",
    "MethodSpec",
    "RunJob",
    "RunRecord",
    "SequenceSpec",
    "Suite",
    "SuiteResult",
    "cached_sequence",
    "execute_run",
    "format_table",
    "load_suite",
    "metrics_row",
    "parse_suite",
    "prepare_sequence",
    "run_suite",
]
