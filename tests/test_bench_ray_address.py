"""`egograph bench --ray ADDRESS` with a wrong address: a clear error within
seconds, not a hang (issue 14). Loopback addresses only."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytest.importorskip("ray")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bench_with_an_address_where_nothing_listens_fails_fast(tmp_path):
    suite = tmp_path / "suite.toml"
    suite.write_text(f'[suite]\nname = "x"\nconfig = "{REPO / "configs" / "dense.toml"}"\n\n'
                     '[[sequences]]\nname = "A"\npreset = "tiny"\nseed = 0\nframes = 5\n\n'
                     '[methods.heur]\nlabel = "Heuristic"\noverrides = { pipeline.mode = "heuristic" }\n')
    port = _free_port()
    code = "import sys; from egograph.cli import main; sys.exit(main(sys.argv[1:]))"
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", code, "-q", "bench", "--suite", str(suite), "--out", str(tmp_path / "out"),
                        "--ray", f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=100, cwd=tmp_path)
    took = time.monotonic() - t0
    assert p.returncode == 2, p.stderr
    assert f"--ray 127.0.0.1:{port}: no Ray cluster reachable there" in p.stderr, p.stderr
    assert took < 60, f"took {took:.0f} s"  # generous: it is the import of ray plus one refused connect


def test_ray_init_that_never_answers_times_out(monkeypatch):
    """A listener that is not a Ray head (accepts, never answers): ray.init
    would retry for minutes; the bench gives up at RAY_INIT_TIMEOUT_S."""
    from egograph.bench import executors
    from egograph.errors import ConfigError

    class NeverAnswers:
        def init(self, **kwargs):
            time.sleep(30)

        def is_initialized(self):
            return False

    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        address = f"127.0.0.1:{srv.getsockname()[1]}"
        executors._probe_ray_address(address)  # something listens: the probe passes
        monkeypatch.setattr(executors, "RAY_INIT_TIMEOUT_S", 0.5)
        t0 = time.monotonic()
        with pytest.raises(ConfigError, match=r"could not join the Ray cluster within 0.5 s"):
            executors._ray_init(NeverAnswers(), {"address": address}, address)
        assert time.monotonic() - t0 < 5
