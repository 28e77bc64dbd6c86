"""Careless and hostile input at the command line: one test per item of issue 16, each a clear error
(exit 2 and a message naming the problem), never a traceback."""
from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from neo_flight.calibration_file import read_calibration
from neo_flight.cli import main
from neo_flight.errors import PerceptionError
from neo_flight.run_dir import FINISHED_MARKER, is_finished, mark_finished

sys.path.insert(0, str(Path(__file__).parent))
from test_calibrate_cli import make_set  # noqa: E402  (the synthetic labelled set)

BINARY = b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x00binary"


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    assert "Traceback" not in out.out + out.err
    return rc, out.out, out.err


@pytest.fixture
def binary(tmp_path):
    p = tmp_path / "file.yaml"
    p.write_bytes(BINARY)
    return p


# ---------------------------------------------------------------------- binary / non-UTF-8 files

@pytest.mark.parametrize("argv", [
    ("sim", "--config", "{bin}", "--out", "{tmp}/o"),
    ("sim", "--scenario", "{bin}", "--out", "{tmp}/o"),
    ("calibrate", "{bin}", "--out", "{tmp}/c.yaml"),
    ("calibrate", "--show", "{bin}"),
    ("replay", "{bin}"),
])
def test_binary_files_are_clear_errors(capsys, tmp_path, binary, argv):
    argv = [a.format(bin=binary, tmp=tmp_path) for a in argv]
    rc, out, err = _run(capsys, *argv)
    assert rc == 2 and "not a text file" in err, err
    assert not (tmp_path / "o").exists()  # nothing was started


def test_replay_lines_that_are_not_objects(capsys, tmp_path):
    log = tmp_path / "flight.jsonl"
    log.write_text('{"type": "header"}\n[1, 2, 3]\n', encoding="utf-8")
    rc, _, err = _run(capsys, "replay", log)
    assert rc == 2 and "line 2: expected a JSON object" in err


def test_replay_records_of_the_wrong_shape(capsys, tmp_path):
    log = tmp_path / "flight.jsonl"
    log.write_text('{"type": "frame", "t": 0, "cues": 5, "state": "follow"}\n', encoding="utf-8")
    rc, _, err = _run(capsys, "replay", log, "--no-plots")
    assert rc == 2 and "unexpected shape" in err


def test_replay_of_a_killed_run_says_it_was_cut_short(capsys, tmp_path):
    log = tmp_path / "flight.jsonl"
    recs = [{"type": "header", "schema": 1}] + [
        {"type": "frame", "t": 0.1 * i, "state": "follow" if i else "takeoff", "reason": "following",
         "telemetry": {"armed": True, "altitude": 1.5}} for i in range(5)]
    log.write_text("\n".join(json.dumps(r) for r in recs) + '\n{"type": "frame", "t": 0.5, "st', encoding="utf-8")
    rc, out, _ = _run(capsys, "replay", log, "--no-plots")
    assert rc == 0
    assert "the log ends in flight (state follow): the run was cut short" in out
    assert json.loads((tmp_path / "summary.json").read_text())["ends_in_flight"] is True


# ---------------------------------------------------------------------- --out

def _foreign(tmp_path) -> Path:
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("precious")
    return d


@pytest.mark.parametrize("cmd", [("sim",), ("sim", "dataset"), ("eval", "{tmp}")])
def test_out_refuses_a_foreign_folder_and_an_existing_file(capsys, tmp_path, cmd):
    cmd = [c.format(tmp=tmp_path) for c in cmd]
    d = _foreign(tmp_path)
    rc, _, err = _run(capsys, *cmd, "--out", d)
    assert rc == 2 and "holds no finished" in err and "--force" in err
    assert (d / "thesis.tex").read_text() == "precious"
    rc, _, err = _run(capsys, *cmd, "--out", d / "thesis.tex")
    assert rc == 2 and "is an existing file" in err
    rc, _, err = _run(capsys, *cmd, "--out", d / "thesis.tex" / "sub")
    assert rc == 2 and "cannot write there" in err


def test_out_unwritable_place(capsys):
    rc, _, err = _run(capsys, "sim", "--out", "/proc/neo-flight-cannot-be-here")
    assert rc == 2 and "cannot write there" in err


def test_calibrate_out_rules(capsys, tmp_path):
    data, _ = make_set(tmp_path, with_npy=False)
    rc, _, err = _run(capsys, "calibrate", data, "--out", tmp_path)
    assert rc == 2 and "is a folder; give a file path" in err
    other = tmp_path / "notes.txt"
    other.write_text("not a calibration")
    rc, _, err = _run(capsys, "calibrate", data, "--out", other)
    assert rc == 2 and "is not a calibration file" in err and other.read_text() == "not a calibration"
    out = tmp_path / "calib.yaml"
    assert _run(capsys, "calibrate", data, "--out", out)[0] == 0
    assert _run(capsys, "calibrate", data, "--out", out)[0] == 0  # our own file: replaced
    assert _run(capsys, "calibrate", data, "--out", other, "--force")[0] == 0


@pytest.mark.parametrize("value", ["nan", "inf", "-5", "0", "soon"])
def test_duration_must_be_finite_and_positive(capsys, value):
    with pytest.raises(SystemExit) as ex:
        main(["sim", "--duration", value])
    assert ex.value.code == 2
    assert "--duration" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["fly", "--config", "x.yaml", "--max-seconds", value])


@pytest.mark.parametrize("url", ["nonsense", "udpout:256.1.1.1:5", "tcp:127.0.0.1:99999"])
def test_sim_link_url_that_does_not_parse(capsys, tmp_path, url):
    rc, _, err = _run(capsys, "sim", "--vehicle", "external", "--link", url, "--out", tmp_path / "o")
    assert rc == 2 and f"link URL {url!r}" in err and not (tmp_path / "o").exists()


def test_sim_config_with_zero_person_height_fails_at_load(capsys, tmp_path):
    cfg = tmp_path / "flight.yaml"
    cfg.write_text(yaml.safe_dump({"estimation": {"class_heights": {"person": 0}}}))
    rc, _, err = _run(capsys, "sim", "--config", cfg, "--out", tmp_path / "o")
    assert rc == 2 and "class_heights.person: got 0" in err


def test_sim_replaces_its_finished_run_writes_the_marker_and_says_it_calibrates_itself(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "distance.png").write_bytes(b"stale plot of an earlier run")
    mark_finished(out, "sim")
    cal = tmp_path / "calib.yaml"
    cal.write_text("version: 1\n")
    cfg = tmp_path / "flight.yaml"
    cfg.write_text(yaml.safe_dump({"estimation": {"calibration_file": str(cal)}}))
    rc, stdout, _ = _run(capsys, "sim", "--duration", "2", "--no-plots", "--out", out, "--config", cfg)
    assert rc == 0
    assert not (out / "distance.png").exists() and (out / "metrics.json").is_file()
    assert is_finished(out, "sim") and (out / FINISHED_MARKER).is_file()
    assert "sim calibrates itself" in stdout and "is not used here" in stdout


# ---------------------------------------------------------------------- calibration files

def _show(capsys, tmp_path, data: dict):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return _run(capsys, "calibrate", "--show", p)


def test_calibration_neo_m_zero_refused(capsys, tmp_path):
    rc, _, err = _show(capsys, tmp_path, {"version": 1, "neo": {"m": 0, "s": 3.0}})
    assert rc == 2 and "neo.m: got 0.0, expected > 0" in err


def test_calibration_all_zero_regression_refused(capsys, tmp_path):
    rc, _, err = _show(capsys, tmp_path, {"version": 1, "regression": {"a": 0, "b": 0, "c": 0, "intercept": 3}})
    assert rc == 2 and "a, b and c are all 0" in err


def test_calibration_one_sample_says_recalibration_is_disabled(capsys, tmp_path, caplog):
    data = {"version": 1, "neo": {"m": 1.0, "s": 0.5, "samples": {"scores": [2.0], "distances_m": [2.5]}}}
    with caplog.at_level(logging.WARNING):
        rc, out, _ = _show(capsys, tmp_path, data)
    assert rc == 0 and "recalibration needs at least 2, so it is disabled" in out
    assert any("disabled" in r.getMessage() for r in caplog.records)  # also logged whenever it is loaded


def test_nonmonotonic_regression_refused_unless_allowed(capsys, tmp_path):
    rows = [{"box": [400, 300, 460, 400], "distance_m": d, "score": d} for d in (2.0, 2.5, 3.0, 3.5, 4.0)]
    data = tmp_path / "same.jsonl"
    data.write_text("\n".join(json.dumps(r) for r in rows))
    out = tmp_path / "c.yaml"
    rc, _, err = _run(capsys, "calibrate", data, "--out", out)
    assert rc == 2 and "not monotonic" in err and "--allow-nonmonotonic" in err and not out.exists()
    rc, stdout, _ = _run(capsys, "calibrate", data, "--out", out, "--allow-nonmonotonic")
    assert rc == 0 and read_calibration(out).regression.monotonic is False
    assert "warning: regression is not monotonic" in stdout


# ---------------------------------------------------------------------- models

def _nan_detector(path: Path, size: int = 64, nc: int = 80) -> Path:
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    anchors = sum((size // s) ** 2 for s in (8, 16, 32))
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, size, size])
    y = helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 4 + nc, anchors])
    nanv = numpy_helper.from_array(np.full((1, 4 + nc, anchors), np.nan, np.float32), "nanv")
    zero = numpy_helper.from_array(np.zeros((1,), np.float32), "zero")
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("Add", ["nanv", "z"], ["output0"])]
    model = helper.make_model(helper.make_graph(nodes, "nan", [x], [y], [nanv, zero]),
                              opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def test_nan_detector_fails_models_check_and_counts_as_perception_failure(capsys, tmp_path, caplog):
    from neo_flight.perception.yolo import OnnxYoloDetector

    path = _nan_detector(tmp_path / "nan.onnx")
    rc, out, _ = _run(capsys, "models", "check", path, "--kind", "detector")
    assert rc == 1 and "NaN/inf" in out
    det = OnnxYoloDetector(str(path))
    frame = np.full((120, 160, 3), 114, np.uint8)
    caplog.clear()  # models check above warned for its own detector
    with caplog.at_level(logging.WARNING):
        for _ in range(3):
            with pytest.raises(PerceptionError):
                det.detect(frame)
    assert det.nonfinite_outputs == 3
    assert sum("NaN/inf" in r.getMessage() for r in caplog.records) == 1  # warned once, counted always


def test_models_check_on_a_folder(capsys, tmp_path):
    rc, _, err = _run(capsys, "models", "check", tmp_path)
    assert rc == 2 and "is a folder, not a model file" in err
