"""`neo-flight calibrate` on a synthetic labelled set (score rows and depth_npy rows)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from neo_flight.calibration_file import read_calibration
from neo_flight.cli import main
from neo_flight.types import Box

F_PX, VEST, M, S = 900.0, 0.63, 0.8, 0.4
FRAME = (960, 720)


def make_set(tmp_path, with_npy: bool = True):
    rng = np.random.default_rng(0)
    rows = []
    (tmp_path / "maps").mkdir()
    for d in (2.0, 2.5, 3.0, 3.5, 4.0):
        for i in range(12):
            h = F_PX * VEST / d * (1 + rng.normal(0, 0.01))
            w = h / rng.uniform(1.4, 1.6)
            box = [480 - w / 2, 300, 480 + w / 2, 300 + h]
            score = (d - S) / M + rng.normal(0, 0.005)
            row = {"box": box, "distance_m": d, "t": i / 30}
            if with_npy and i % 3 == 0:
                depth = np.full((160, 320), 50.0, np.float32)  # a map at a third of the frame size
                mb = Box(*box).scaled(320 / FRAME[0], 160 / FRAME[1])
                depth[int(mb.y1):int(np.ceil(mb.y2)), int(mb.x1):int(np.ceil(mb.x2))] = score
                name = f"maps/{d}_{i}.npy"
                np.save(tmp_path / name, depth)
                row.update(depth_npy=name, frame_size=list(FRAME))
            else:
                row["score"] = score
            rows.append(row)
    path = tmp_path / "calib.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return path, rows


def test_calibrate_writes_every_model(tmp_path, capsys):
    data, rows = make_set(tmp_path)
    out = tmp_path / "calib.yaml"
    assert main(["calibrate", str(data), "--out", str(out)]) == 0
    cal = read_calibration(out)
    assert cal.focal.focal_px == pytest.approx(F_PX, rel=0.01)
    assert cal.focal.q1 <= cal.focal.focal_px <= cal.focal.q3
    assert (cal.neo.m, cal.neo.s) == pytest.approx((M, S), rel=0.05, abs=0.05)
    assert cal.neo.pair in {(2.0, 3.0), (2.0, 3.5), (2.0, 4.0), (2.5, 3.5), (2.5, 4.0), (3.0, 4.0)}
    assert len(cal.neo.scores) == sum(r["distance_m"] in cal.neo.pair for r in rows) == 24
    assert len(cal.neo.pairs) == 6
    reg = cal.regression.estimator()
    errs = [abs(reg.distance(Box(*r["box"])) - r["distance_m"]) for r in rows]
    assert np.median(errs) < 0.1
    assert cal.regression.fit_range.d_min == 2.0 and cal.regression.fit_range.d_max == 4.0
    assert "wrote" in capsys.readouterr().out
    assert main(["calibrate", "--show", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "focal" in shown and "neo" in shown and "regression" in shown


def test_vest_height_scales_the_focal_length(tmp_path):
    data, _ = make_set(tmp_path, with_npy=False)
    out = tmp_path / "c.yaml"
    assert main(["calibrate", str(data), "--out", str(out), "--vest-height", str(2 * VEST)]) == 0
    assert read_calibration(out).focal.focal_px == pytest.approx(F_PX / 2, rel=0.01)


def test_bad_rows_are_reported_with_their_line(tmp_path, capsys):
    p = tmp_path / "bad.jsonl"
    p.write_text(json.dumps({"box": [0, 0, 10, 20], "distance_m": 2.0, "score": 1.0}) + "\n"
                 + "{not json\n"
                 + json.dumps({"box": [0, 0, 10, 20], "distance_m": -1, "score": 1.0}) + "\n"
                 + json.dumps({"box": [0, 0, 10, 20], "distance_m": 2.0}) + "\n"
                 + json.dumps({"box": [0, 0, 10, 20], "distance_m": 2.0, "depth_npy": "missing.npy"}) + "\n")
    assert main(["calibrate", str(p), "--out", str(tmp_path / "x.yaml")]) == 2
    err = capsys.readouterr().err
    for line in (2, 3, 4, 5):
        assert f"bad.jsonl:{line}" in err
    assert not (tmp_path / "x.yaml").exists()


def test_one_distance_cannot_calibrate(tmp_path, capsys):
    p = tmp_path / "one.jsonl"
    p.write_text("\n".join(json.dumps({"box": [0, 0, 10 + i, 20 + i], "distance_m": 3.0, "score": 1.0 + i})
                           for i in range(6)))
    assert main(["calibrate", str(p), "--out", str(tmp_path / "x.yaml")]) == 2
    assert "distinct distances" in capsys.readouterr().err
