"""`neo-flight campaign`: a real 2 × 2 campaign (5 s scenarios) on 2 local workers and on a local Ray, kill -9
and resume, failing runs, bad specs, the report."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from neo_flight.cli import main
from neo_flight.run_dir import FINISHED_MARKER, OutDirError, read_marker
from sim_sitl.campaign.executor import WALL_CLOCK_KEYS
from sim_sitl.campaign.run import run_campaign
from sim_sitl.campaign.spec import CampaignSpecError, load_spec, parse_spec
from sim_sitl.campaign.stats import wilson

SPEC = {"scenarios": ["default", "obstacles"], "seeds": [0, 1], "duration_s": 5.0, "run_timeout_s": 300,
        "profiles": [{"name": "base"}, {"name": "far", "drone": {"behind_m": 4.0}}]}
#: 2 scenarios x 1 profile x 2 seeds: the 2 x 2 campaign
SPEC_2X2 = {**SPEC, "profiles": [{"name": "base"}]}


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def _metrics(outcomes) -> dict:
    out = {}
    for o in outcomes:
        m = dict(o["metrics"])
        for k in WALL_CLOCK_KEYS:
            m.pop(k)
        out[o["dir"]] = m
    return out


def _descendants(pid: int) -> set[int]:
    """Every live process below `pid` (from /proc: the campaign's forkserver and its workers)."""
    parent = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(stat.parent.name)] = int(fields[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    spec = _write(root / "spec.yaml", SPEC_2X2)
    out = root / "out"
    rc = main(["campaign", str(spec), "--out", str(out), "--workers", "2"])
    assert rc == 0
    return spec, out, json.loads((out / "campaign.json").read_text())


def test_2x2_campaign_on_two_local_workers(local_campaign):
    _spec, out, body = local_campaign
    runs = body["runs"]
    assert sorted((r["scenario"], r["seed"]) for r in runs) == [("default", 0), ("default", 1),
                                                                 ("obstacles", 0), ("obstacles", 1)]
    assert {r["status"] for r in runs} == {"ok"}
    assert len({r["worker"]["pid"] for r in runs}) == 4  # one worker process per run
    for r in runs:
        d = out / r["dir"]
        assert d.name.startswith(f"{r['scenario']}-base-{r['seed']}-") and len(d.name.rsplit("-", 1)[1]) == 8
        assert {"metrics.json", "flight.jsonl", "report.md", "run.log"} <= {p.name for p in d.iterdir()}
        assert not list(d.glob("*.png"))  # plots off in campaigns
        assert read_marker(d)["command"] == "campaign-run"
        assert json.loads((d / "metrics.json").read_text())["seed"] == r["seed"] == r["metrics"]["seed"]
        assert r["expect"] is not None and isinstance(r["expect"]["passed"], bool)
    assert not [p for p in (out / "runs").iterdir() if p.name.startswith(".tmp-")]


def test_ray_local_gives_identical_per_run_metrics(local_campaign, tmp_path):
    ray = pytest.importorskip("ray", reason="the Ray backend needs ray (pip install 'neo-flight[cluster]')")
    spec, _out, body = local_campaign
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        result = run_campaign(load_spec(spec), tmp_path / "ray", workers=2, ray="local")
    finally:
        ray.shutdown()
    assert [o["status"] for o in result.outcomes] == ["ok"] * 4
    assert _metrics(result.outcomes) == _metrics(body["runs"])
    assert (tmp_path / "ray" / result.outcomes[0]["dir"] / "flight.jsonl").stat().st_size > 0  # written on the worker


def test_kill_9_and_resume_loses_nothing_and_redoes_nothing(local_campaign, tmp_path):
    spec, _out, body = local_campaign
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "neo_flight.cli", "campaign", str(spec), "--out", str(out),
                             "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = out / "runs"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if runs.is_dir() and any((p / FINISHED_MARKER).exists() for p in runs.iterdir() if not p.name.startswith(".")):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the campaign ended before it could be killed"
    workers = _descendants(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 60
    while any(Path(f"/proc/{pid}").exists() for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)  # its forkserver and workers die with it (PR_SET_PDEATHSIG)
    assert not [pid for pid in workers if Path(f"/proc/{pid}").exists()], "workers outlived the campaign"
    before = {p.name: (p / FINISHED_MARKER).read_text() for p in runs.iterdir() if (p / FINISHED_MARKER).exists()}
    assert 1 <= len(before) < 4
    result = run_campaign(load_spec(spec), out, workers=2)
    assert result.resumed == len(before) and result.flown == 4 - len(before)
    for name, marker in before.items():
        assert (runs / name / FINISHED_MARKER).read_text() == marker  # not redone
    assert sorted(p.name for p in runs.iterdir()) == sorted(Path(r["dir"]).name for r in body["runs"])
    assert _metrics(result.outcomes) == _metrics(body["runs"])  # nothing lost, same numbers
    with pytest.raises(OutDirError, match="different campaign"):
        run_campaign(parse_spec({**SPEC_2X2, "seeds": [0]}), out, workers=1)


def test_failing_and_timed_out_runs_are_recorded_not_fatal(tmp_path):
    doomed = tmp_path / "doomed.yaml"
    doomed.write_text("extends: default\nname: doomed\n", encoding="utf-8")
    spec = parse_spec({"scenarios": [str(doomed), "default"], "seeds": [0], "run_timeout_s": 1.0})
    doomed.unlink()  # the file vanishes between the check and the run: the worker's load fails
    result = run_campaign(spec, tmp_path / "out", workers=2)
    by = {o["scenario"]: o for o in result.outcomes}
    assert by["doomed"]["status"] == "failed" and "doomed.yaml" in by["doomed"]["error"]
    assert by["default"]["status"] == "timeout" and "1 s" in by["default"]["error"]
    assert (tmp_path / "out" / by["doomed"]["dir"] / "error.txt").exists()
    assert read_marker(tmp_path / "out" / by["default"]["dir"])["status"] == "timeout"


def test_bad_spec_lists_every_problem(tmp_path, capsys):
    bad = _write(tmp_path / "bad.yaml", {
        "scenarios": ["default", "no_such_scenario"], "seeds": {"from": 0, "count": 0}, "duration_s": -1,
        "colour": "red",
        "profiles": [{"name": "late", "drone": {"behind_m": -2}}, {"name": "late"},
                     {"name": "x", "perception": {"no_such_key": 1}}]})
    assert main(["campaign", "--check", str(bad)]) != 0
    text = capsys.readouterr().out
    for expected in ("colour: unknown key", "scenarios[1] (no_such_scenario)", "seeds.count", "duration_s: got -1",
                     "profiles[1].name: 'late' is used", "profiles[0] (late) on scenario default",
                     "drone.behind_m", "profiles[2] (x) on scenario default", "perception.no_such_key"):
        assert expected in text, expected
    with pytest.raises(CampaignSpecError) as exc:
        parse_spec({"scenarios": [], "seeds": []})
    assert {p.split(":")[0] for p in exc.value.problems} == {"scenarios", "seeds"}


def test_report_written_and_readable(local_campaign):
    _spec, out, body = local_campaign
    text = (out / "report.md").read_text()
    assert "## Pass rate per scenario × profile" in text and "Wilson" in text
    for r in body["runs"]:
        assert f"]({r['dir']}/report.md)" in text and f"neo-flight replay {out / r['dir'] / 'flight.jsonl'}" in text
    cells = {(c["scenario"], c["profile"]): c for c in body["summary"]["pass_rates"]}
    assert set(cells) == {("default", "base"), ("obstacles", "base")}
    for c in cells.values():
        k = sum(1 for r in body["runs"] if r["scenario"] == c["scenario"] and r["expect"]["passed"])
        assert c["pass"]["k"] == k and c["pass"]["n"] == 2
        assert c["pass"]["ci95"] == pytest.approx([wilson(k, 2).lo, wilson(k, 2).hi])
    pytest.importorskip("matplotlib")
    import matplotlib.image as mpimg

    for name in ("pass_rates.png", "distributions.png"):
        assert f"]({name})" in text
        assert mpimg.imread(out / name).shape[0] > 100


def test_wilson_interval_matches_the_formula():
    r = wilson(8, 10)  # Wilson 1927: 0.8 of 10 -> [0.490, 0.943]
    assert (round(r.lo, 3), round(r.hi, 3)) == (0.49, 0.943)
    assert wilson(0, 5).lo == 0.0 and wilson(5, 5).hi == 1.0 and wilson(0, 0).p is None


def test_compare_flags_a_regression(local_campaign, capsys):
    _spec, out, body = local_campaign
    worse = json.loads(json.dumps(body))
    for r in worse["runs"]:
        r["expect"] = {"passed": False, "failures": ["made worse for the test"]}
    from sim_sitl.campaign.compare import compare_campaigns
    from sim_sitl.campaign.stats import summarize

    worse["summary"] = summarize(worse["runs"])
    cmp = compare_campaigns(body, worse)
    passed = [r for r in body["runs"] if r["expect"]["passed"]]
    assert len([x for x in cmp.regressions if "fails in B" in x]) == len(passed)
    assert main(["campaign", "--compare", str(out), str(out)]) == 0
    assert "regressions: 0" in capsys.readouterr().out
