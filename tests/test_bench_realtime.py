"""`neo-flight bench` with a real detector and PyDNet: overhead without inference, and the real-time run."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from neo_flight.cli import main

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
PYDNET = SHARED / "models" / "pydnet_kitti" / "pydnet_kitti.onnx"
FASTEST = SHARED / "models" / "fastestdet" / "FastestDet.onnx"
STREET = SHARED / "data" / "images" / "street_persons.jpg"


@pytest.mark.skipif(not (PYDNET.is_file() and FASTEST.is_file() and STREET.is_file()),
                    reason=f"PyDNet, FastestDet or street_persons.jpg not found under {SHARED}")
def test_bench_reports_overhead_and_realtime_rates(tmp_path, capsys):
    out = tmp_path / "b.json"
    rc = main(["bench", "--stage", "perception", "--n", "5", "--detector", str(FASTEST), "--depth", str(PYDNET),
               "--depth-kind", "pydnet", "--image", str(STREET), "--seconds", "2.5", "--repeat", "1",
               "--json", str(out)])
    assert rc == 0, capsys.readouterr().err
    stages = {s["name"]: s for s in json.loads(out.read_text())["stages"]}
    cpu = stages["perception.pipeline_overhead_cpu"]
    assert cpu["median"] > 0 and cpu["notes"]["obstacles"] > 0 and cpu["notes"]["vip_sources"] > 0
    rt = stages["perception.realtime"]["notes"]
    # the worker ran the detector on fresh frames and the depth thread made maps (rates are measured
    # by `neo-flight bench`, not asserted here: the CPU is shared)
    assert rt["vip_hz"] > 0 and rt["obstacle_hz"] > 0 and rt["depth_hz"] > 0 and rt["depth_age_s"] >= 0
