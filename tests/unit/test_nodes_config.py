"""Zenoh configuration: AATC defaults, json5 files, ZENOH_CONFIG, flags."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aatc.config import ConfigError, free_port, zenoh_config


def _get(config, key: str):
    return json.loads(config.get_json(key))


def test_defaults_turn_multicast_scouting_off_and_set_the_endpoints() -> None:
    c = zenoh_config("router", listen=["tcp/127.0.0.1:7999"])
    assert _get(c, "mode") == "router"
    assert _get(c, "scouting/multicast/enabled") is False
    assert _get(c, "listen/endpoints") == ["tcp/127.0.0.1:7999"]
    c = zenoh_config("client", connect=["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"])
    assert _get(c, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]


def test_a_json5_file_is_honoured_and_flags_override_it(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text(
        "// a comment, as json5 allows\n"
        "{ scouting: { multicast: { enabled: true } },\n"
        "  listen: { endpoints: ['tcp/127.0.0.1:7001'] },\n"
        "  transport: { link: { tx: { lease: 500 } } }, }\n"
    )
    c = zenoh_config("router", config_file=str(f))
    assert _get(c, "scouting/multicast/enabled") is True  # the file wins over our default
    assert _get(c, "listen/endpoints") == ["tcp/127.0.0.1:7001"]
    assert _get(c, "transport/link/tx/lease") == 500
    c = zenoh_config("router", listen=["tcp/127.0.0.1:7002"], config_file=str(f))
    assert _get(c, "listen/endpoints") == ["tcp/127.0.0.1:7002"]  # the flag wins over the file


def test_zenoh_config_environment_variable_is_honoured(tmp_path: Path, monkeypatch) -> None:
    f = tmp_path / "env.json5"
    f.write_text("{ transport: { link: { tx: { lease: 700 } } } }")
    monkeypatch.setenv("ZENOH_CONFIG", str(f))
    assert (
        _get(zenoh_config("client", connect=["tcp/127.0.0.1:1"]), "transport/link/tx/lease") == 700
    )


def test_bad_config_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        zenoh_config("router", config_file=str(tmp_path / "missing.json5"))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError, match=r"bad\.json5: invalid json5"):
        zenoh_config("router", config_file=str(bad))
    arr = tmp_path / "arr.json5"
    arr.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="must hold an object"):
        zenoh_config("router", config_file=str(arr))
    with pytest.raises(ConfigError, match="mode"):
        zenoh_config("satellite")
    with pytest.raises(ConfigError, match="invalid Zenoh configuration"):
        zenoh_config("router", listen=["not an endpoint"])


def test_free_port_is_a_loopback_port() -> None:
    assert 0 < free_port() < 65536
