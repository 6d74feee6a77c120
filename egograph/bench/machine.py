"""What machine and code produced a benchmark (for results.json and RESULTS.md)."""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

_PACKAGES = ("egograph", "numpy", "scipy", "gtsam", "open3d", "opencv-python-headless", "onnxruntime", "ray")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _mem_total_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _git(repo: Path) -> dict[str, Any] | None:
    try:
        commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if commit.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)
        return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return None


def machine_info() -> dict[str, Any]:
    """CPU, cores available to this process, memory, OS, Python, the versions
    of the numeric packages, and the git commit of the egograph checkout."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    versions = {}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return {
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "memory_gib": _mem_total_gib(),
        "os": platform.platform(),
        "python": platform.python_version(),
        "packages": versions,
        "git": _git(Path(__file__).resolve().parents[2]),
    }


def describe_machine(info: dict[str, Any]) -> str:
    """One line: ``<cpu>, <n> cores, <m> GiB, <os>, Python <v>``."""
    mem = info.get("memory_gib")
    parts = [str(info.get("cpu", "?")), f"{info.get('cpus_usable', '?')} cores"]
    if mem is not None:
        parts.append(f"{mem} GiB RAM")
    parts += [str(info.get("os", "?")), f"Python {info.get('python', '?')}"]
    git = info.get("git")
    if git:
        parts.append(f"egograph {git['commit'][:10]}{' (dirty)' if git['dirty'] else ''}")
    return ", ".join(parts)
