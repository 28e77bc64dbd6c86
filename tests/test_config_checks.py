"""`neo-flight config check` refuses what would fail or misbehave in flight, with a line per problem."""
from __future__ import annotations

import onnxruntime as ort
import pytest
import yaml

from neo_flight.cli import main
from neo_flight.config import config_from_mapping
from neo_flight.config_checks import REGRESSION_FEATURES
from neo_flight.errors import ConfigError
from neo_flight.estimation import regression


def _check(tmp_path, capsys, data, name="flight.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    rc = main(["config", "check", str(path)])
    return rc, capsys.readouterr().out


@pytest.mark.parametrize("data, says", [
    ({"estimation": {"class_heights": {"person": 0}}}, "class_heights.person: got 0"),
    ({"estimation": {"class_heights": {"car": -1.5}}}, "class_heights.car"),
    ({"estimation": {"neo_m": 0.0, "neo_s": 3.0}}, "neo_m: got 0.0"),
    ({"estimation": {"neo_m": -2.0, "neo_s": 3.0}}, "neo_m: got -2.0"),
    ({"estimation": {"vip_methods": ["neo", "sonar"]}}, "vip_methods: unknown name(s) 'sonar'"),
    ({"estimation": {"obstacle_methods": ["regression"]}}, "obstacle_methods: unknown name(s) 'regression'"),
    ({"estimation": {"regression_features": ["w", "perimeter"]}}, "regression_features: unknown name(s) 'perimeter'"),
    ({"estimation": {"regression": {"a": 0, "b": 0, "c": 0, "intercept": 3}}}, "all 0"),
    ({"estimation": {"regression": {"a": 0.1, "slope": 2}}}, "unknown coefficient(s) 'slope'"),
    ({"models": {"detector": "no/such/yolo.onnx"}}, "models.detector: no/such/yolo.onnx does not exist"),
    ({"models": {"depth": "missing-depth.onnx"}}, "models.depth: missing-depth.onnx does not exist"),
    ({"estimation": {"calibration_file": "nope.yaml"}}, "estimation.calibration_file: nope.yaml does not exist"),
    ({"models": {"providers": ["NoSuchExecutionProvider"]}}, "none of NoSuchExecutionProvider is available"),
    ({"safety": {"supervisor": {"stop_endpoint": "udp:h:70000"}}}, "stop_endpoint: 'udp:h:70000' does not parse"),
    ({"safety": {"supervisor": {"stop_endpoint": "tcp:127.0.0.1:14650"}}}, "scheme must be udp"),
    ({"safety": {"supervisor": {"stop_endpoint": "udp::5"}}}, "host is missing"),
    ({"link": {"url": "nonsense"}}, "link: url: link URL 'nonsense'"),
    ({"link": {"url": "udpout:256.1.1.1:5"}}, "not an IPv4 address"),
])
def test_config_check_refuses(tmp_path, capsys, data, says):
    rc, out = _check(tmp_path, capsys, data)
    assert rc == 1, out
    assert "problem(s)" in out and says in out, out


def test_config_check_folder_as_model_says_folder(tmp_path, capsys):
    rc, out = _check(tmp_path, capsys, {"models": {"detector": str(tmp_path)}})
    assert rc == 1 and "is a folder, not a file" in out


def test_unavailable_provider_beside_an_available_one_only_warns(tmp_path, capsys):
    rc, out = _check(tmp_path, capsys, {"models": {"providers": ["TensorrtExecutionProviderX", "CPUExecutionProvider"]}})
    assert rc == 0, out
    assert "warning: models.providers: TensorrtExecutionProviderX is not available" in out
    assert "OK (1 warning(s))" in out


def test_existing_model_file_and_good_link_pass(tmp_path, capsys):
    model = tmp_path / "det.onnx"
    model.write_bytes(b"x")
    data = {"models": {"detector": str(model)}, "link": {"url": "/dev/ttyUSB0,57600"},
            "safety": {"supervisor": {"stop_endpoint": None}}}
    rc, out = _check(tmp_path, capsys, data)
    assert rc == 0 and out.strip().endswith(": OK"), out


def test_tello_link_does_not_need_a_mavlink_url():
    config_from_mapping({"link": {"kind": "tello", "url": "unused"}})


def test_the_same_checks_run_at_load_for_every_command():
    with pytest.raises(ConfigError) as err:
        config_from_mapping({"estimation": {"class_heights": {"person": 0}}})
    assert "estimation: class_heights.person: got 0" in str(err.value)


def test_feature_names_match_the_estimator():
    assert REGRESSION_FEATURES == regression.REGRESSION_FEATURES
    assert "CPUExecutionProvider" in ort.get_available_providers()


@pytest.mark.parametrize("content", [b"\xff\xfe\x00bin\x89PNG", b"camera: {width: \xe9}\n"])
def test_binary_config_is_a_clear_error(tmp_path, capsys, content):
    path = tmp_path / "flight.yaml"
    path.write_bytes(content)
    rc = main(["config", "check", str(path)])
    out = capsys.readouterr().out
    assert rc == 1 and "not a text file" in out and "Traceback" not in out


def test_config_check_on_a_folder(tmp_path, capsys):
    rc = main(["config", "check", str(tmp_path)])
    assert rc == 1 and "is a folder" in capsys.readouterr().out


def test_config_check_loads_the_calibration_file(tmp_path, capsys):
    cal = tmp_path / "calib.yaml"
    cal.write_text(yaml.safe_dump({"version": 1, "neo": {"m": 0, "s": 3.0}}))
    rc, out = _check(tmp_path, capsys, {"estimation": {"calibration_file": str(cal)}})
    assert rc == 1 and "estimation.calibration_file: neo.m: got 0.0, expected > 0" in out, out
