"""YAML -> typed config: defaults, every problem at once, key paths in messages, the CLI check."""
import math
import subprocess
import sys

import pytest
import yaml

from neo_flight.config import (
    FlightConfig, config_from_mapping, default_config_path, load_config,
)
from neo_flight.errors import ConfigError
from neo_flight.geometry import camera_vfov_rad, offset_band


def test_shipped_default_config_is_the_defaults():
    assert load_config(default_config_path()) == FlightConfig()
    assert load_config(None) == FlightConfig()


def test_all_problems_reported_with_key_paths():
    data = {
        "camera": {"width": "wide", "fov_deg": 500},
        "follow": {"d_min": 1.0, "unknown_gain": 3},
        "link": {"kind": "carrier-pigeon"},
        "bogus_section": {},
    }
    with pytest.raises(ConfigError) as ei:
        config_from_mapping(data, "test.yaml")
    msgs = ei.value.problems
    text = "\n".join(msgs)
    assert "camera.width: got 'wide', expected an integer" in text
    assert "camera.fov_deg: got 500" in text and "<= 179" in text
    assert "follow.d_min: got 1.0, expected >= 2.0" in text
    assert "follow.unknown_gain: unknown key" in text
    assert "link.kind: got 'carrier-pigeon', expected one of mavlink, tello" in text
    assert "bogus_section: unknown key" in text
    assert len(msgs) == 6


def test_cross_field_follow_rules():
    with pytest.raises(ConfigError, match="d_min .* must be below d_max"):
        config_from_mapping({"follow": {"d_min": 3.5, "d_max": 3.0, "d_target": 3.2}})
    with pytest.raises(ConfigError, match="d_target"):
        config_from_mapping({"follow": {"d_target": 3.9, "d_max": 3.5}})


def test_follow_line_outside_fov_band_rejected_with_numbers():
    # the paper's own endpoint h' = h'' = 1.7 m at d_max is impossible with a level Tello camera
    with pytest.raises(ConfigError) as ei:
        config_from_mapping({"follow": {"h_far": 1.7}})
    text = str(ei.value)
    assert "follow.h_far" in text and "d = 4.0 m" in text and "[-2.1" in text


def test_default_follow_line_inside_band():
    cfg = FlightConfig()
    vfov = camera_vfov_rad(cfg.camera)
    lo2, hi2 = offset_band(2.0, vfov, 0.0, 1.7)
    assert lo2 == pytest.approx(-1.05, abs=0.01) and hi2 == pytest.approx(-0.08, abs=0.01)
    lo4, hi4 = offset_band(4.0, vfov, 0.0, 1.7)
    assert lo4 == pytest.approx(-2.1, abs=0.01) and hi4 == pytest.approx(0.98, abs=0.01)


def test_invalid_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path / "missing.yaml")


def test_nonfinite_and_bool_rejected():
    with pytest.raises(ConfigError, match="finite"):
        config_from_mapping({"filter": {"accel_psd": math.inf}})
    with pytest.raises(ConfigError, match="expected an integer"):
        config_from_mapping({"camera": {"width": True}})


def test_config_check_cli(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump({"follow": {"d_target": 2.5}}))
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"follow": {"d_max": 5.0}, "camera": {"fps": -1}}))
    ok = subprocess.run([sys.executable, "-m", "neo_flight.cli", "config", "check", str(good)],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and "OK" in ok.stdout
    no = subprocess.run([sys.executable, "-m", "neo_flight.cli", "config", "check", str(bad)],
                        capture_output=True, text=True)
    assert no.returncode == 1
    assert "2 problem(s)" in no.stdout and "follow.d_max" in no.stdout and "camera.fps" in no.stdout


def _missing_keys(cls, data, path=""):
    import dataclasses
    import typing

    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        where = f"{path}{f.name}"
        if not isinstance(data, dict) or f.name not in data:
            out.append(where)
        elif dataclasses.is_dataclass(hints[f.name]):
            out += _missing_keys(hints[f.name], data[f.name], where + ".")
    return out


def test_shipped_default_config_documents_every_key():
    data = yaml.safe_load(default_config_path().read_text())
    assert _missing_keys(FlightConfig, data) == []
