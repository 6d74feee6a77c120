"""Configuration: paper defaults, strict keys, overrides, round trip."""

from pathlib import Path

import pytest

from egograph.config import Config, dump_config, load_config
from egograph.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_dense_toml_carries_the_paper_defaults():
    cfg = load_config(ROOT / "configs" / "dense.toml")
    m = cfg.motion
    assert (m.grid_size, m.window, m.tau_m, m.tau_d, m.max_point_depth_m) == (60, 10, 0.1, 0.1, 1.0)


def test_dense_toml_matches_the_builtin_defaults():
    # every key of configs/dense.toml is a real field, and the file states the defaults
    assert load_config(ROOT / "configs" / "dense.toml").to_dict() == Config().to_dict()


def test_unknown_key_is_an_error_naming_it():
    with pytest.raises(ConfigError, match=r"\[motion\] unknown key\(s\): tau_x"):
        load_config(overrides={"motion.tau_x": 1.0})


def test_wrong_type_is_an_error():
    with pytest.raises(ConfigError, match="must be a number"):
        load_config(overrides={"motion.tau_m": "high"})
    with pytest.raises(ConfigError, match="true or false"):
        load_config(overrides={"tracker.merge": 1})


def test_overrides_and_dump_round_trip(tmp_path):
    cfg = load_config(overrides={"tracker.merge": False, "motion.window": 5})
    assert cfg.tracker.merge is False and cfg.motion.window == 5
    p = tmp_path / "c.toml"
    p.write_text(dump_config(cfg))
    assert load_config(p).to_dict() == cfg.to_dict()


def test_missing_or_broken_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[motion\nwindow = 3")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(bad)
