"""The boats' ``[link]`` keys: accepted, validated by key path, dumped with their comments."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from cslam_hil.cli.main import main
from cslam_hil.config import ConfigError, dump_toml, parse_config


def _errors(data: dict[str, object]) -> dict[str, str]:
    with pytest.raises(ConfigError) as info:
        parse_config({"vehicle_id": 3, **data})
    return {i.path: i.message for i in info.value.issues}


def test_link_enabled_is_accepted_and_dumped_with_every_key(key_file: Path) -> None:
    cfg = parse_config(
        {
            "vehicle_id": 3,
            "link": {
                "enabled": True,
                "url": "udpout:10.0.0.9:14600",
                "key_file": str(key_file),
                "rate_bytes_per_s": 2500.0,
            },
        }
    )
    assert cfg.link.enabled
    assert cfg.link.node_system_id == 250
    text = dump_toml(cfg)
    link = tomllib.loads(text)["link"]
    assert link["rate_bytes_per_s"] == 2500.0
    assert link["key_file"] == str(key_file)
    assert set(link) >= {
        "url", "component_id", "key_file", "require_signing", "payload_type",
        "rate_bytes_per_s", "burst_bytes", "ack_timeout_s", "max_retries",
        "reassembly_timeout_s", "heartbeat_hz", "enabled", "node_system_id", "fusion_node",
    }  # fmt: skip
    # The inherited keys keep their comments.
    assert "# Byte budget on the wire" in text
    assert "# File holding the 32-byte" in text
    assert parse_config(tomllib.loads(text)) == cfg


def test_link_errors_have_key_paths() -> None:
    errors = _errors(
        {
            "link": {
                "enabled": True,
                "url": "udpout:host",
                "payload_type": 1000,
                "rate_bytes_per_s": 0.0,
                "burst_bytes": 100,
                "ack_timeout_s": -1.0,
                "max_retries": -1,
                "node_system_id": 3,
                "fusion_node": True,
                "colour": "red",
            }
        }
    )
    assert set(errors) == {
        "link.url", "link.payload_type", "link.rate_bytes_per_s", "link.burst_bytes",
        "link.ack_timeout_s", "link.max_retries", "link.node_system_id", "link.fusion_node",
        "link.key_file", "link.colour",
    }  # fmt: skip
    assert "udpin:HOST:PORT" in errors["link.url"]
    assert "must differ from vehicle_id" in errors["link.node_system_id"]
    assert "cslam-hil fusion-node" in errors["link.fusion_node"]
    assert "require_signing = false" in errors["link.key_file"]
    assert "allowed keys" in errors["link.colour"]
    # A bench link may be unsigned, when the file says so.
    cfg = parse_config({"vehicle_id": 3, "link": {"enabled": True, "require_signing": False}})
    assert cfg.link.key_file == ""


def test_config_check_reads_the_key_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "boat.toml"
    path.write_text(f'vehicle_id = 3\n[link]\nenabled = true\nkey_file = "{tmp_path}/none.key"\n')
    # Checked where the key may not be (a workstation): a warning; `run` refuses.
    assert main(["config", "check", str(path)]) == 0
    assert "warning: link.key_file: cannot read key file" in capsys.readouterr().err
    assert main(["run", "--config", str(path), "--duration", "0.1"]) == 1
    assert "link.key_file: cannot read key file" in capsys.readouterr().err
    (tmp_path / "none.key").write_bytes(bytes(32))
    assert main(["config", "check", str(path)]) == 0
    assert "link to system 250 on udpout:127.0.0.1:14600 (signed)" in capsys.readouterr().out


def test_example_fleet_configs_agree_on_the_link() -> None:
    from cslam_hil.config import load_config, load_node_config

    examples = Path(__file__).resolve().parents[2] / "examples" / "fleet"
    node = load_node_config(examples.parent / "fusion-node" / "shore.toml")
    boats = [load_config(p) for p in sorted(examples.glob("boat*.toml"))]
    assert {v.vehicle_id for v in node.vehicles.values()} == {b.vehicle_id for b in boats}
    node_port = node.link.url.rsplit(":", 1)[1]
    for b in boats:
        assert b.link.enabled
        assert b.link.node_system_id == node.system_id
        assert b.link.payload_type == node.link.payload_type
        assert b.link.url.rsplit(":", 1)[1] == node_port
        assert b.link.key_file == node.link.key_file


def test_node_dump_is_every_key_and_loads_back(
    tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cslam_hil.config import load_node_config

    path = tmp_path / "node.toml"
    path.write_text(
        f'[vehicles.a]\nvehicle_id = 1\n[link]\nkey_file = "{key_file}"\n[fusion]\nfirst_s = 5.0\n'
    )
    assert main(["fusion-node", "--config", str(path), "--dump"]) == 0
    text = capsys.readouterr().out
    dumped = tomllib.loads(text)
    assert dumped["link"]["url"] == "udpin:0.0.0.0:14600"  # the node listens by default
    assert dumped["fusion"] == {
        "period_s": 5.0, "first_s": 5.0, "collect_timeout_s": 3.0, "association": "gated",
        "send_global_map": True,
    }  # fmt: skip
    assert "# After asking the boats to close their sub-maps" in text
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert load_node_config(again) == load_node_config(path)
