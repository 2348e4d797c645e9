"""EnvConfig: defaults, dict/TOML/JSON round trips, files, and errors naming the field."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any, Dict

import pytest

import mcqr_env
from mcqr_env import ConfigError, EnvConfig


def test_paper_defaults() -> None:
    c = EnvConfig()
    assert c == EnvConfig.paper() == EnvConfig.preset("paper") == mcqr_env.PAPER
    assert (c.grid, c.devices, c.uavs, c.episode_len) == (10, 10, 2, 100)
    assert (c.num_actions, c.obs_dim, c.state_dim) == (55, 12, 14)
    assert c.p_risk == 0.1 and c.penalty == 300.0 and c.fading == "none"
    assert repr(c) == "EnvConfig()"


def test_kwargs_replace_and_repr() -> None:
    c = EnvConfig(uavs=3, fading="rayleigh")
    assert c.uavs == 3 and c.fading == "rayleigh" and c.grid == 10
    assert repr(c) == "EnvConfig(uavs=3, fading='rayleigh')"
    d = c.replace(devices=4)
    assert d.devices == 4 and d.uavs == 3 and c.devices == 10
    assert d.num_actions == 25


def test_round_trips(tmp_path: Path) -> None:
    c = EnvConfig(uavs=4, p_risk=0.5, fading="rayleigh")
    assert EnvConfig.from_dict(c.to_dict()) == c
    assert EnvConfig.from_toml(c.to_toml()) == c
    assert EnvConfig.from_json(c.to_json()) == c
    assert json.loads(c.to_json())["uavs"] == 4
    for name in ["c.toml", "c.json"]:
        c.save(tmp_path / name)
        assert EnvConfig.from_file(tmp_path / name) == c
        assert EnvConfig.from_file(str(tmp_path / name)) == c
    assert pickle.loads(pickle.dumps(c)) == c
    assert set(EnvConfig.fields()) == set(c.to_dict())


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"grid": 0}, "grid"),
        ({"grid": -1}, "grid"),
        ({"grid": 2.5}, "grid"),
        ({"grid": "10"}, "grid"),
        ({"devices": 0}, "devices"),
        ({"uavs": 0}, "uavs"),
        ({"risk_w": 11}, "risk_w"),
        ({"p_risk": 1.5}, "p_risk"),
        ({"p_risk": "high"}, "p_risk"),
        ({"cell_m": -1.0}, "cell_m"),
        ({"altitude_m": float("nan")}, "altitude_m"),
        ({"episode_len": 0}, "episode_len"),
        ({"penalty": -300}, "penalty"),
        ({"fading": "rician"}, "fading"),
        ({"gird": 3}, "gird"),
        ({"uavs": True}, "uavs"),
    ],
)
def test_bad_values_name_the_field(kwargs: Dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError) as e:
        EnvConfig(**kwargs)
    assert e.value.field == field
    assert field in str(e.value)
    assert isinstance(e.value, ValueError)
    with pytest.raises(ConfigError):
        EnvConfig.from_dict(kwargs)
    with pytest.raises(ConfigError):
        EnvConfig().replace(**kwargs)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(mcqr_env.FileError) as fe:
        EnvConfig.from_file(tmp_path / "missing.toml")
    assert fe.value.path is not None and "missing.toml" in fe.value.path
    bad = tmp_path / "bad.toml"
    bad.write_text("gird = 3\n")
    with pytest.raises(mcqr_env.ParseError):
        EnvConfig.from_file(bad)
    bad.write_text("p_risk = 3.0\n")
    with pytest.raises(ConfigError) as ce:
        EnvConfig.from_file(bad)
    assert ce.value.field == "p_risk"
    with pytest.raises(mcqr_env.ParseError):
        EnvConfig.from_json("{not json")
    with pytest.raises(ConfigError):
        EnvConfig.preset("huge")
    with pytest.raises(ConfigError) as pe:
        EnvConfig.from_file(123)  # type: ignore[arg-type]
    assert pe.value.field == "path"


def test_immutable() -> None:
    c = EnvConfig()
    with pytest.raises(AttributeError):
        c.grid = 5  # type: ignore[misc]
