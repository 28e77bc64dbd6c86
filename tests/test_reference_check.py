"""Which way a posture flag errs (neo_flight/pipeline_reliability.py, estimation/vest_width.py).

A box that got shorter or was cut makes the height sources read far and puts them in doubt for `nearest`; a
box that only got narrower (a turn, or standing up again after the baseline learned a sit) does not. The vest
width's standing baseline is the shorth median of the reliable frames, so a turn's side-on frames do not drag
it up. Real boxes from the `turns` scenario are not needed here: the geometry is the point.
"""
from __future__ import annotations

import numpy as np
import pytest

from neo_flight.estimation.vest_width import VestWidthEstimator, shorth_median
from neo_flight.pipeline_identity import VipTrack
from neo_flight.pipeline_reliability import reference_check, reference_reliability
from neo_flight.types import Box

W, H = 960, 720
JUMP = 0.25


def _track(vest: Box, person: Box) -> VipTrack:
    track = VipTrack(vest, person, 0.0)
    for _ in range(15):
        track.vest_aspects.append(vest.aspect)
        track.person_aspects.append(person.aspect)
    return track


VEST = Box(440.0, 300.0, 520.0, 420.0)  # h/w 1.5
PERSON = Box(430.0, 200.0, 530.0, 560.0)


def test_a_standing_frame_passes():
    check = reference_check(VEST, PERSON, W, H, _track(VEST, PERSON), JUMP)
    assert check.reliable and not check.may_read_far and check.why == ""


def test_a_bend_shortens_the_boxes_and_may_read_far():
    bent_vest = Box(440.0, 330.0, 520.0, 405.0)  # h/w 0.94: -37 %
    bent_person = Box(425.0, 330.0, 535.0, 560.0)
    check = reference_check(bent_vest, bent_person, W, H, _track(VEST, PERSON), JUMP)
    assert not check.reliable and check.may_read_far
    assert "bending or sitting" in check.why


def test_a_turn_narrows_the_boxes_fails_the_check_but_cannot_read_far():
    turned_vest = Box(460.0, 300.0, 500.0, 420.0)  # side-on: half as wide, as tall
    turned_person = Box(455.0, 200.0, 505.0, 560.0)
    check = reference_check(turned_vest, turned_person, W, H, _track(VEST, PERSON), JUMP)
    assert not check.reliable and not check.may_read_far
    assert "narrowed" in check.why
    # the tuple form keeps its contract
    assert reference_reliability(turned_vest, turned_person, W, H, _track(VEST, PERSON), JUMP) == (False, check.why)


def test_a_cut_box_or_a_height_jump_may_read_far():
    cut = Box(0.0, 300.0, 80.0, 420.0)
    assert reference_check(cut, None, W, H, None, JUMP).may_read_far
    taller = Box(430.0, 260.0, 530.0, 420.0)  # the vest's height jumped 120 -> 160 px
    check = reference_check(taller, None, W, H, _track(VEST, PERSON), JUMP)
    assert not check.reliable and check.may_read_far and "jumped" in check.why


def test_the_shorth_stays_on_the_standing_cluster_the_median_leaves():
    rng = np.random.default_rng(0)
    standing = rng.normal(1.5, 0.1, 300)  # the realistic profile's jitter: about 7 % in h/w
    turned = rng.uniform(1.8, 3.0, 130)  # 30 % of the window side-on
    both = np.concatenate([standing, turned])
    assert np.median(both) > 1.55  # the plain median is pulled up by 4 %
    assert shorth_median(both) == pytest.approx(1.5, abs=0.03)
    assert shorth_median(standing) == pytest.approx(float(np.median(standing)), abs=0.03)
    assert shorth_median([2.0]) == 2.0 and shorth_median([1.0, 3.0]) == 2.0


def test_after_turns_a_standing_vest_is_not_foreshortened():
    """`turns`, realistic, seed 9: with every frame in a plain median the baseline rose to 1.65-1.80 against a
    standing 1.50, and standing frames at -8 % looked foreshortened."""
    rng = np.random.default_rng(1)
    est = VestWidthEstimator(window=450, min_samples=30, aspect_tol=0.08)

    def vest(aspect: float) -> Box:
        return Box(440.0, 300.0, 520.0, 300.0 + 80.0 * aspect)

    for k in range(450):
        side_on = k % 120 < 40  # turns: a third of the window side-on
        a = float(rng.uniform(1.9, 2.8)) if side_on else float(rng.normal(1.5, 0.1))
        est.observe(vest(a), 3.0, W, reliable=True)
    assert est.posture(vest(1.5 * 0.95)) == "standing"
    assert est.posture(vest(1.5 * 0.85)) == "foreshortened"


def test_unreliable_frames_do_not_join_the_baseline():
    est = VestWidthEstimator(window=450, min_samples=1, aspect_tol=0.08)
    for _ in range(50):
        est.observe(Box(440.0, 300.0, 520.0, 420.0), 3.0, W, reliable=True)
    for _ in range(200):  # a long sit the reference check flags
        est.observe(Box(440.0, 330.0, 520.0, 405.0), None, W, reliable=False)
    assert est.posture(Box(440.0, 330.0, 520.0, 405.0)) == "foreshortened"


def test_the_zones_place_the_vip_by_the_vest_only_while_the_heights_cannot_read_far():
    from safety.zone_reference import vest_reference_reliable
    assert vest_reference_reliable(False, True)
    assert not vest_reference_reliable(True, True)  # a sit after the reference check rebased on it
    assert not vest_reference_reliable(False, False)  # a turn: Neo and the width, as before
    assert vest_reference_reliable(None, True) and not vest_reference_reliable(None, False)  # older logs
