"""The labelled-dataset format: round trip and clear errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from neo_flight.evaluation.dataset import (
    DatasetError,
    DatasetWriter,
    FrameLabel,
    ObjectLabel,
    read_dataset,
    write_dataset,
)
from neo_flight.types import Box, CameraIntrinsics

K = CameraIntrinsics(640, 360, 500.0, 500.0, 320.0, 180.0)


def _frame(i: int, **kw) -> FrameLabel:
    objs = (
        ObjectLabel("vip", Box(300, 100, 340, 180), 3.0, is_vip=True, height=0.63, object_id="vip1"),
        ObjectLabel("car", Box(10, 150, 200, 300), 4.5, height=1.56, adversarial=("truncated",), occluded=1),
    )
    return FrameLabel(index=i, t=i / 30, intrinsics=K, objects=objs, sequence="s", kind="static_vip",
                      scene="AM_Simple", tags=("sunny",), **kw)


def test_round_trip_with_depth(tmp_path):
    rng = np.random.default_rng(0)
    depths = {i: rng.uniform(1, 9, (36, 64)).astype(np.float32) for i in range(3)}
    write_dataset(tmp_path, [_frame(i) for i in range(3)], depths, meta={"seed": 7})
    ds = read_dataset(tmp_path)
    assert ds.meta["seed"] == 7 and ds.meta["format"] == "neo-flight-labels"
    assert len(ds) == 3
    f = ds.frames[1]
    assert f.intrinsics == K and f.tags == ("sunny",) and f.vip.object_id == "vip1"
    assert f.objects[1].adversarial == ("truncated",) and f.objects[1].occluded == 1
    assert f.objects[0].box == Box(300, 100, 340, 180)
    np.testing.assert_allclose(ds.load_depth(f), depths[1], rtol=1e-3)  # stored as float16


def test_raw_disparity_becomes_depth_like_score(tmp_path):
    w = DatasetWriter(tmp_path)
    disp = np.array([[0.5, 0.25], [0.0, 2.0]])
    (tmp_path / "raw.npy").parent.mkdir(exist_ok=True)
    np.save(tmp_path / "raw.npy", disp)
    w.add(_frame(0, depth_raw="raw.npy", depth_raw_kind="disparity"))
    w.close()
    ds = read_dataset(tmp_path / "labels.jsonl")
    s = ds.load_depth(ds.frames[0])
    assert s[0, 0] == 2.0 and s[0, 1] == 4.0 and np.isnan(s[1, 0]) and s[1, 1] == 0.5


def _write_lines(tmp_path, lines):
    (tmp_path / "labels.jsonl").write_text("\n".join(lines) + "\n")


def test_errors_name_line_and_field(tmp_path):
    good = json.dumps(_frame(0).to_json())
    _write_lines(tmp_path, [good, "{not json"])
    with pytest.raises(DatasetError, match=r"labels.jsonl:2: not valid JSON"):
        read_dataset(tmp_path)
    bad = _frame(1).to_json()
    del bad["objects"][0]["distance"]
    _write_lines(tmp_path, [good, json.dumps(bad)])
    with pytest.raises(DatasetError, match=r"labels.jsonl:2\.objects\[0\]: .*'distance'"):
        read_dataset(tmp_path)
    bad = _frame(1).to_json()
    bad["objects"][0]["box"] = [10, 10, 5, 20]
    _write_lines(tmp_path, [json.dumps(bad)])
    with pytest.raises(DatasetError, match=r"objects\[0\]\.box"):
        read_dataset(tmp_path)
    bad = _frame(1).to_json()
    bad["intrinsics"]["fx"] = "wide"
    _write_lines(tmp_path, [json.dumps(bad)])
    with pytest.raises(DatasetError, match=r"intrinsics\.fx"):
        read_dataset(tmp_path)
    _write_lines(tmp_path, [good, good])
    with pytest.raises(DatasetError, match="appears twice"):
        read_dataset(tmp_path)
    bad = _frame(1).to_json()
    bad["kind"] = "weird"
    _write_lines(tmp_path, [json.dumps(bad)])
    with pytest.raises(DatasetError, match="kind must be one of"):
        read_dataset(tmp_path)


def test_missing_things(tmp_path):
    with pytest.raises(DatasetError, match="no labels.jsonl"):
        read_dataset(tmp_path)
    _write_lines(tmp_path, [json.dumps({"format": "neo-flight-labels", "version": 1})])
    with pytest.raises(DatasetError, match="no frames"):
        read_dataset(tmp_path)
    _write_lines(tmp_path, [json.dumps(_frame(0, depth="depth/missing.npy").to_json())])
    ds = read_dataset(tmp_path)
    with pytest.raises(DatasetError, match="does not exist"):
        ds.load_depth(ds.frames[0])
    _write_lines(tmp_path, [json.dumps(_frame(0).to_json())])
    ds = read_dataset(tmp_path)
    with pytest.raises(DatasetError, match="no depth map"):
        ds.load_depth(ds.frames[0])
