"""Property-based fuzzing of every reader of outside input: each ends in a typed error or a valid value.

Readers: the flight-config loader, the scenario loader, the calibration JSONL (`neo-flight calibrate`) and YAML,
the flight-log reader (through `neo-flight replay`), and the Tello state parser (through the link's handler).
Inputs are arbitrary bytes, arbitrary YAML-shaped values, and the shipped defaults with one value replaced by an
arbitrary one (what a careless edit does). A valid result is checked too: a config round-trips, an accepted Tello
state passes the SDK range check.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.tello import TelloLink
from drivers.tello_state import format_state, parse_state, state_problems
from neo_flight.calibration_file import calibration_from_mapping, calibration_to_mapping, read_calibration
from neo_flight.cli import main
from neo_flight.app.commands.calibrate import calibrate
from neo_flight.config import FlightConfig, config_from_mapping, config_to_mapping, load_config
from neo_flight.errors import CalibrationError, ConfigError, InvalidInputError, ScenarioError
from neo_flight.recorder import read_log
from sim_sitl.scenario import load_scenario, scenario_from_mapping

FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True),
                    st.text(max_size=12))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                      max_leaves=12)
DEFAULTS = config_to_mapping(FlightConfig())


def _paths(tree, prefix=()):
    for k, v in tree.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


CONFIG_PATHS = sorted(_paths(DEFAULTS))


def _replaced(tree: dict, path: tuple, value) -> dict:
    out = json.loads(json.dumps(tree))
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


def _tmp_file(data: bytes, name: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="neo-fuzz-"))
    p = d / name
    p.write_bytes(data)
    return p


# ---------------------------------------------------------------------- flight config

@FUZZ
@given(path=st.sampled_from(CONFIG_PATHS), value=values)
def test_config_one_careless_value(path, value):
    try:
        cfg = config_from_mapping(_replaced(DEFAULTS, path, value))
    except ConfigError as exc:
        assert exc.problems and all(isinstance(p, str) and p for p in exc.problems)
        return
    assert config_from_mapping(config_to_mapping(cfg)) == cfg  # a valid value is a stable one


@FUZZ
@given(data=values)
def test_config_arbitrary_document(data):
    try:
        config_from_mapping(data)
    except ConfigError:
        pass


@FUZZ
@given(raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode)))
def test_config_arbitrary_file_bytes(raw):
    try:
        load_config(_tmp_file(raw, "flight.yaml"))
    except ConfigError:
        pass


# ---------------------------------------------------------------------- scenario

SCENARIO = yaml.safe_load(Path("sim_sitl/scenarios/default.yaml").read_text(encoding="utf-8"))


@FUZZ
@given(key=st.sampled_from(sorted(k for k in SCENARIO if k != "extends")), value=values)
def test_scenario_one_careless_value(key, value):
    try:
        scenario_from_mapping({**SCENARIO, key: value})
    except ScenarioError as exc:
        assert str(exc)


@FUZZ
@given(raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode)))
def test_scenario_arbitrary_file_bytes(raw):
    try:
        load_scenario(_tmp_file(raw, "scn.yaml"))
    except ScenarioError:
        pass


# ---------------------------------------------------------------------- calibration

rows = st.fixed_dictionaries(
    {"box": st.one_of(st.lists(st.floats(-50, 2000), min_size=4, max_size=4), values),
     "distance_m": st.one_of(st.floats(0.5, 12), values)},
    optional={"score": st.one_of(st.floats(), values), "t": st.floats()})


@FUZZ
@given(lines=st.lists(st.one_of(rows.map(json.dumps), st.text(max_size=30)), min_size=1, max_size=8))
def test_calibration_jsonl(lines):
    p = _tmp_file("\n".join(lines).encode("utf-8", "surrogatepass"), "calib.jsonl")
    try:
        cal = calibrate(p)
    except (CalibrationError, InvalidInputError):
        return
    if cal.neo is not None:
        assert math.isfinite(cal.neo.m) and math.isfinite(cal.neo.s)


CAL_BASE = {"version": 1, "vest_height_m": 0.63,
            "regression": {"a": -0.01, "b": -0.02, "c": 0.0, "intercept": 6.0, "features": ["w", "h", "area"]},
            "focal": {"focal_px": 700.0}, "neo": {"m": 1.2, "s": 0.4, "method": "lt"}}


@FUZZ
@given(section=st.sampled_from(["regression", "focal", "neo", "vest_height_m", "version"]),
       key=st.sampled_from(["a", "b", "c", "m", "s", "focal_px", "method", "samples", "features", "fit_range"]),
       value=values)
def test_calibration_yaml_one_careless_value(section, key, value):
    data = json.loads(json.dumps(CAL_BASE))
    if isinstance(data[section], dict):
        data[section][key] = value
    else:
        data[section] = value
    try:
        cal = calibration_from_mapping(data)
    except CalibrationError:
        return
    if cal.neo is not None:
        assert cal.neo.m > 0  # never a constant-distance Neo
    assert calibration_from_mapping(calibration_to_mapping(cal)) == cal


@FUZZ
@given(raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode)))
def test_calibration_yaml_file_bytes(raw):
    try:
        read_calibration(_tmp_file(raw, "calib.yaml"))
    except CalibrationError:
        pass


# ---------------------------------------------------------------------- flight log (through `replay`)

records = st.one_of(values, st.fixed_dictionaries({"type": st.sampled_from(["frame", "header", "x"])},
                                                  optional={"t": values, "state": values, "telemetry": values,
                                                            "cues": values, "errors": values, "track": values,
                                                            "estimates": values}))


@FUZZ
@given(lines=st.lists(st.one_of(records.map(lambda r: json.dumps(r, allow_nan=True)), st.text(max_size=20)),
                      max_size=6))
def test_flight_log_through_replay(lines):
    p = _tmp_file("\n".join(lines).encode("utf-8", "surrogatepass"), "flight.jsonl")
    try:
        recs = list(read_log(p))
    except InvalidInputError:
        recs = None
    if recs is not None:
        assert all(isinstance(r, dict) for r in recs)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["replay", str(p), "--no-plots"])  # any other exception fails the test
    assert rc in (0, 2)


@FUZZ
@given(raw=st.binary(max_size=200))
def test_flight_log_arbitrary_bytes(raw):
    try:
        list(read_log(_tmp_file(raw, "flight.jsonl")))
    except InvalidInputError:
        pass


# ---------------------------------------------------------------------- Tello state

GOOD_STATE = {"pitch": 0, "roll": 0, "yaw": 0, "vgx": 0, "vgy": 0, "vgz": 0, "templ": 60, "temph": 62,
              "tof": 10, "h": 0, "bat": 87, "baro": 12.3, "time": 0, "agx": 0.0, "agy": 0.0, "agz": -1000.0}
_LINK: list[TelloLink] = []


def _link() -> TelloLink:
    if not _LINK:
        _LINK.append(TelloLink("127.0.0.1", 9, 0, "127.0.0.1"))
    return _LINK[0]


def teardown_module(module) -> None:
    for link in _LINK:
        link.close()


@FUZZ
@given(raw=st.one_of(st.binary(max_size=120),
                     st.dictionaries(st.sampled_from(sorted(GOOD_STATE) + ["mpry", "mid", "zz"]),
                                     st.one_of(st.integers(-10**6, 10**6), st.floats(), st.text(max_size=5)),
                                     max_size=8).map(lambda d: format_state({**GOOD_STATE, **d}).encode(
                                         "ascii", "replace"))))
def test_tello_state_parser_and_link(raw):
    fields, bad = parse_state(raw)
    assert isinstance(fields, dict) and bad >= 0
    state_problems(fields)
    link = _link()
    before = link.stats["state_packets"]
    link._on_state(raw, ("127.0.0.1", 8889))  # what the receive thread does with a datagram from the drone
    if link.stats["state_packets"] > before:  # accepted: it must be a state a Tello can report
        st_ = link.state
        assert state_problems(dict(st_.raw)) == []
        assert 0 <= st_.battery <= 100 and -5.0 <= st_.height <= 30.0
        assert all(abs(v) <= 8.0 for v in st_.velocity)
