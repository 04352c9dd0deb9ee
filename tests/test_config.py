"""Typed config: defaults, TOML loading, overrides, and every kind of bad key named by its dotted path."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import pytest

from b14d.config import (
    Config,
    ConfigError,
    ModelOverrides,
    config_to_dict,
    iter_settings,
    load_config,
    parse_config,
    wander_params,
)


def test_defaults_run_the_simulator() -> None:
    cfg = load_config(None)
    assert cfg == Config()
    assert cfg.base.url == "sim://bu-lab?speed=1"
    assert cfg.zmq.pub == "tcp://127.0.0.1:5555"
    assert cfg.zmq.rpc == "tcp://127.0.0.1:5556"
    assert cfg.camera.url == ""
    assert cfg.behavior.initial == "idle"


def test_load_file_and_overrides(tmp_path: Path) -> None:
    path = tmp_path / "b14d.toml"
    path.write_text(
        '[base]\nurl = "serial:///dev/ttyUSB0?baud=115200"\nmax_v_mps = 1\nreconnect_backoff_s = [1, 2]\n'
        '[base.constants]\ntrans_counts_per_m = 90000.0\n'
        '[zmq]\npub = "ipc:///tmp/x"\nodom_hz = 5\n'
    )
    cfg = load_config(path, {"zmq.rpc": "tcp://*:0", "base.url": None})
    assert cfg.base.url == "serial:///dev/ttyUSB0?baud=115200"  # a None override is "not given"
    assert cfg.base.max_v_mps == 1.0 and isinstance(cfg.base.max_v_mps, float)
    assert cfg.base.reconnect_backoff_s == (1.0, 2.0)
    assert cfg.base.constants.trans_counts_per_m == 90000.0
    assert cfg.base.constants.rot_counts_per_rad is None
    assert cfg.zmq.pub == "ipc:///tmp/x"
    assert cfg.zmq.rpc == "tcp://*:0"
    assert cfg.zmq.rates_hz()["odom"] == 5.0
    override = load_config(path, {"base.url": "pty:///dev/pts/7"})
    assert override.base.url == "pty:///dev/pts/7"


@pytest.mark.parametrize(
    ("data", "key", "fragment"),
    [
        ({"zmq": {"pub": "localhost:5555"}}, "zmq.pub", "ZeroMQ endpoint"),
        ({"zmq": {"pub": "tcp://127.0.0.1:99999"}}, "zmq.pub", "0..65535"),
        ({"zmq": {"rpc": 5556}}, "zmq.rpc", "must be a string"),
        ({"zmq": {"odom_hz": -1}}, "zmq.odom_hz", ">= 0"),
        ({"zmq": {"odom_hz": "fast"}}, "zmq.odom_hz", "must be a number"),
        ({"zmq": {"odom_hz": float("nan")}}, "zmq.odom_hz", "finite"),
        ({"zmq": {"sndhwm": 1.5}}, "zmq.sndhwm", "integer"),
        ({"zmq": {"pub": "tcp://127.0.0.1:5555", "rpc": "tcp://127.0.0.1:5555"}}, "zmq.rpc", "differ"),
        ({"zmq": {"puub": "tcp://x:1"}}, "zmq.puub", "unknown key"),
        ({"bse": {}}, "bse", "unknown section"),
        ({"base": "sim://x"}, "base", "must be a table"),
        ({"base": {"url": "not a url"}}, "base.url", "malformed"),
        ({"base": {"model": "B99"}}, "base.model", "one of B14r, B21r"),
        ({"base": {"max_v_mps": 0}}, "base.max_v_mps", "> 0"),
        ({"base": {"max_v_mps": True}}, "base.max_v_mps", "must be a number"),
        ({"base": {"stuff_host_frames": 1}}, "base.stuff_host_frames", "true or false"),
        ({"base": {"sonar_banks": [8, -1]}}, "base.sonar_banks", "element 1"),
        ({"base": {"sonar_banks": 8}}, "base.sonar_banks", "must be an array"),
        ({"base": {"reconnect_backoff_s": [1.0]}}, "base.reconnect_backoff_s", "array of 2"),
        ({"base": {"reconnect_backoff_s": [5.0, 1.0]}}, "base.reconnect_backoff_s", "must not exceed"),
        ({"base": {"constants": {"trans_counts_per_m": 0}}}, "base.constants.trans_counts_per_m", "> 0"),
        ({"base": {"constants": {"wheel": 1}}}, "base.constants.wheel", "unknown key"),
        ({"behavior": {"initial": "Not A Name"}}, "behavior.initial", "malformed"),
        ({"behavior": {"teleop_ttl_s": 20.0}}, "behavior.teleop_ttl_s", "teleop_max_ttl_s"),
        ({"vsonar": {"tilt_deg": 95.0}}, "vsonar", "tilt_deg"),
        ({"vsonar": {"colour": 1}}, "vsonar", "colour"),
        ({"vsonar": 3}, "vsonar", "must be a table"),
        ({"wander": {"speed": 0.3}}, "wander", "unknown key 'speed'"),
        ({"wander": {"speed_mps": "fast"}}, "wander", "speed_mps"),
        ({"wander": {"speed_mps": -1.0}}, "wander", "speed_mps"),
        ({"collect": {"dataset": 3}}, "collect.dataset", ""),
        ({"mapping": {"virtual_sonar_gate": -0.5}}, "mapping.virtual_sonar_gate", ">= 0"),
    ],
)
def test_bad_keys_are_named(data: dict[str, object], key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_config(data)
    assert exc.value.key == key
    assert fragment in str(exc.value)
    assert key in str(exc.value)


def test_all_problems_reported_at_once(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[zmq]\npub = 1\n[base]\nmax_w_radps = -2\ncolour = "red"\n')
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    keys = {k for k, _ in exc.value.problems}
    assert keys == {"zmq.pub", "base.max_w_radps", "base.colour"}
    assert str(path) in str(exc.value)


def test_override_is_validated_like_a_file_value() -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(None, {"zmq.pub": "nonsense"})
    assert exc.value.key == "zmq.pub"


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[base\nurl = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_round_trip_and_settings_documented() -> None:
    cfg = Config()
    assert parse_config(config_to_dict(cfg)) == cfg
    keys = [k for k, _, _ in iter_settings()]
    assert "base.url" in keys and "zmq.pub" in keys and "base.constants.trans_counts_per_m" in keys
    assert all(doc for _, _, doc in iter_settings())


def test_sample_config_is_valid_and_complete() -> None:
    """The shipped sample (systemd/b14d.toml) parses, and names every setting (commented)."""
    sample = Path(__file__).resolve().parent.parent / "systemd" / "b14d.toml"
    text = sample.read_text()
    assert load_config(sample) == Config()
    for key, _, _ in iter_settings():
        assert f"# {key.rsplit('.', 1)[-1]} =" in text, key
    # Uncommented, the sample's values are exactly the defaults (the preset's, for [base.constants]).
    uncommented = re.sub(r"^# ([a-z_]+ = )", r"\1", text, flags=re.MULTILINE)
    cfg = parse_config(tomllib.loads(uncommented))
    reset = dataclasses.replace(cfg, base=dataclasses.replace(cfg.base, constants=ModelOverrides()), vsonar={},
                                wander={})
    assert reset == Config()
    from behaviors.wander_collect import WanderCollectParams
    from drivers.vsonar import VisualSonarParams, params_from_mapping

    assert params_from_mapping(cfg.vsonar) == VisualSonarParams()
    assert wander_params(cfg.wander) == WanderCollectParams()
    assert cfg.base.constants.trans_counts_per_m == 84157.1


def test_maps_into_driver_config() -> None:
    base = pytest.importorskip("drivers.base")
    if not hasattr(base, "BaseConfig"):
        pytest.skip("drivers.base is not complete yet")
    cfg = parse_config({"base": {"model": "B21r", "max_v_mps": 0.3, "constants": {"rot_counts_per_rad": 1234.0}}})
    bc = cfg.base.to_base_config()
    assert bc.max_v_mps == 0.3
    assert bc.model.name == "B21r"
    assert bc.model.trans_counts_per_m == 103000
    assert bc.model.rot_counts_per_rad == 1234.0
