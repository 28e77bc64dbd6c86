"""The vest-width source (neo_flight/estimation/vest_width.py): learned while the VIP stands, right when
the VIP bends, and in closed loop it keeps the 2 m rule through the bend that broke it under the
realistic profile (`adversarial` seed 8: 1.87 m true minimum with the height sources alone)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import controllers.kalman as kalman

from neo_flight.config import FlightConfig
from neo_flight.errors import EstimationError
from neo_flight.estimation.vest_width import VestWidthEstimator
from neo_flight.types import Box
from sim_sitl.rule_check import check_rule
from sim_sitl.runner import RunOptions, SimRunner

#: A pinhole camera and a vest, for the unit tests only (the estimator never sees these numbers).
F_PX, W_FRAME = 683.0, 960
VEST_W_M, VEST_H_M = 0.42, 0.63


def _vest_box(d: float, h_frac: float = 1.0, w_frac: float = 1.0, cx: float = 480.0) -> Box:
    w, h = F_PX * VEST_W_M * w_frac / d, F_PX * VEST_H_M * h_frac / d
    return Box(cx - w / 2, 300.0, cx + w / 2, 300.0 + h)


def _height_reference(box: Box) -> float:
    """What a height-based estimator (Geometric on the 0.63 m vest) reads from this box."""
    return F_PX * VEST_H_M / box.height


def _learned(rng: np.random.Generator, frames: int = 120) -> VestWidthEstimator:
    est = VestWidthEstimator(window=450, min_samples=30, aspect_tol=0.08)
    for _ in range(frames):
        d = float(rng.uniform(2.5, 4.0))
        box = _vest_box(d, 1.0 + rng.normal(0, 0.01), 1.0 + rng.normal(0, 0.01))
        est.observe(box, _height_reference(box), W_FRAME, reliable=True)
    return est


def test_reads_nothing_until_it_has_learned_the_width():
    est = VestWidthEstimator(window=450, min_samples=30)
    box = _vest_box(3.0)
    for _ in range(29):
        est.observe(box, _height_reference(box), W_FRAME, reliable=True)
    with pytest.raises(EstimationError, match="not learned"):
        est.distance(box, W_FRAME)
    est.observe(box, _height_reference(box), W_FRAME, reliable=True)
    assert est.distance(box, W_FRAME) == pytest.approx(3.0, rel=1e-9)


def test_learns_the_width_from_height_references_and_reads_distance_from_width():
    est = _learned(np.random.default_rng(0))
    for d in (2.0, 3.0, 5.0):
        assert est.distance(_vest_box(d), W_FRAME) == pytest.approx(d, rel=0.03)


def test_a_bend_fools_the_height_reference_but_not_the_width():
    est = _learned(np.random.default_rng(1))
    bent = _vest_box(2.2, h_frac=0.85)  # foreshortened: the box is 15 % shorter, as wide
    assert _height_reference(bent) == pytest.approx(2.2 / 0.85)  # reads 0.39 m far
    assert est.posture(bent) == "foreshortened"
    assert est.distance(bent, W_FRAME) == pytest.approx(2.2, rel=0.03)
    # the bend's frames do not become width samples, however long it lasts
    taken = [est.observe(bent, _height_reference(bent), W_FRAME, reliable=True) for _ in range(100)]
    assert not any(taken)
    assert est.distance(_vest_box(3.0), W_FRAME) == pytest.approx(3.0, rel=0.03)


def test_a_turned_vest_is_narrowed_and_a_side_cut_box_is_refused():
    est = _learned(np.random.default_rng(2))
    turned = _vest_box(3.0, w_frac=0.7)
    assert est.posture(turned) == "narrowed"
    assert est.distance(turned, W_FRAME) > 3.0 * 1.3  # reads far: the filter flags it (pipeline_scene)
    cut = Box(0.0, 300.0, 60.0, 450.0)
    assert not est.observe(cut, 3.0, W_FRAME, reliable=True)
    with pytest.raises(EstimationError, match="side of the frame"):
        est.distance(cut, W_FRAME)


def test_unreliable_frames_and_missing_references_are_not_samples():
    est = VestWidthEstimator(window=450, min_samples=1)
    box = _vest_box(3.0)
    assert not est.observe(box, 3.0, W_FRAME, reliable=False)
    assert not est.observe(box, None, W_FRAME, reliable=True)
    assert not est.observe(box, float("nan"), W_FRAME, reliable=True)
    assert est.width_times_focal is None
    with pytest.raises(ValueError):
        VestWidthEstimator(window=10, min_samples=11)


def _adversarial_bend(config=None):
    runner = SimRunner(RunOptions(scenario="adversarial", seed=8, duration=14.0, errors="realistic", plots=False,
                                  config=config))
    m = runner.run()
    return m, check_rule(runner.records, 2.0)


def test_the_bend_keeps_2m_with_the_vest_width_source():
    """`adversarial` seed 8, realistic: the VIP stops and bends; the vest box shrinks and the height
    sources and Neo read 20-60 % far. The vest-width source reads the bent VIP right and holds the rule."""
    m, rep = _adversarial_bend()
    assert m["follow"]["min_vip_distance_m"] >= 2.0 and rep.true_min_m >= 2.0, rep.true_min_m
    assert not rep.violations, rep.violations[:5]
    assert m["vip_distance_error_m"]["vest_width"]["count"] > 0


def _sources(methods, posture_check=True):
    """The flight config with these VIP sources; `posture_check=False` turns the vest's posture check off (the
    aspect tolerance and the doubt's foreshortening threshold at 100 %: no aspect change reaches them)."""
    cfg = FlightConfig()
    off = {} if posture_check else {"vest_width_aspect_tol": 1.0, "doubt_foreshortening": 1.0}
    return dataclasses.replace(cfg, estimation=dataclasses.replace(cfg.estimation, vip_methods=methods, **off))


def test_the_height_sources_alone_keep_the_bend_through_the_posture_check():
    """Regression and Geometric only. The vest's posture check (its aspect against its standing baseline) needs
    the vest box alone, so it runs without the width source too: it doubts the heights at the bend's onset and
    flags them, and the stopped-VIP witness holds the rule (2.08 m; 1.86 m when the check ran only with the width
    source)."""
    _, rep = _adversarial_bend(_sources(["regression", "geometric"]))
    assert rep.true_min_m >= 2.0 and not rep.violations, rep.true_min_m


def test_without_the_posture_check_the_height_sources_alone_break_the_rule():
    """The same flight with the posture check off: the two tests above can fail, and this is why."""
    _, rep = _adversarial_bend(_sources(["regression", "geometric"], posture_check=False))
    assert rep.true_min_m < 2.0


def test_without_the_width_neo_holds_the_bend_only_if_disagreeing_readings_are_not_moved_away(monkeypatch):
    """Height sources and Neo, the posture check off: `nearest` keeps the rule because, with the sources
    disagreeing, it no longer moves the near readings to the command time at the far sources' drift
    (controllers/kalman.py)."""
    cfg = _sources(["regression", "neo", "geometric"], posture_check=False)
    _, rep = _adversarial_bend(cfg)
    assert rep.true_min_m >= 2.0 and not rep.violations, rep.true_min_m
    monkeypatch.setattr(kalman, "NEAREST_DISAGREE_M", float("inf"))  # the filter's speed always: the old rule
    _, old = _adversarial_bend(cfg)
    assert old.true_min_m < 2.0
