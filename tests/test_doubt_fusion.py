"""The VIP filter's state through a doubt (controllers/kalman.py, `doubt_variance_scale`).

Through a bend the height sources read 0.5-2 m far for seconds, flagged `may_read_far`, while the vest width reads
the VIP to +-0.2 m (`adversarial` seed 5, realistic). Fused at the unreliable scale alone they pulled the state far,
and when the VIP stood up and walked off the state's rate turned negative and the drone held back. These tests
drive the real VipFilter with hand-made readings: the VIP stands 3 m away while the drone hovers.
"""
from __future__ import annotations

import dataclasses

import pytest

from controllers.kalman import VipFilter
from neo_flight.config import FilterConfig
from neo_flight.errors import ConfigError
from neo_flight.types import VipMeasurement

DT = 1.0 / 30.0
TRUE_M = 3.0
FAR = 1.25  # the bent VIP's height readings: 25 % far, within the filter's gate


def _frame(t: float, d: float, *, bent: bool, width: bool = True) -> list[VipMeasurement]:
    heights = d * FAR if bent else d
    ms = [VipMeasurement(t, heights, "regression", 0.0, reliable=not bent, may_read_far=bent),
          VipMeasurement(t, heights, "geometric", 0.0, reliable=not bent, may_read_far=bent)]
    if width:
        ms.append(VipMeasurement(t, d, "vest_width", 0.0, reliable=True, may_read_far=bent))
    return ms


def _fly(f: VipFilter, t0: float, seconds: float, *, bent, speed: float = 0.0, width: bool = True) -> list:
    """Frames every DT for `seconds`; `bent(k)` says whether frame k is flagged; the VIP walks off at `speed`."""
    out = []
    k = 0
    while k * DT < seconds:
        t = t0 + k * DT
        out.append(f.update_measurements(t, _frame(t, TRUE_M + speed * k * DT, bent=bent(k), width=width)))
        k += 1
    return out


def _bend_and_walk_off(cfg: FilterConfig) -> tuple[list, list]:
    f = VipFilter(cfg)
    _fly(f, 0.0, 2.0, bent=lambda k: False)
    bend = _fly(f, 2.0, 4.0, bent=lambda k: True)
    walk = _fly(f, 6.0, 0.5, bent=lambda k: False, speed=1.0)
    return bend, walk


def test_far_reading_heights_in_doubt_hardly_move_the_state_beside_the_width():
    bend, walk = _bend_and_walk_off(FilterConfig())
    # the frames before the doubt stands (its run of `neo_doubt_consecutive`) move it 0.1 m; then it settles back
    assert max(abs(tr.distance - TRUE_M) for tr in bend) < 0.15
    assert abs(bend[-1].distance - TRUE_M) < 0.05
    # the VIP walks off at 1 m/s: the state's rate says so within half a second, never that they approach
    assert min(tr.rate for tr in walk) > -0.1
    # the rule is what keeps it: at the unreliable scale alone the bend pulls the state 0.2 m far and more, and
    # the stand-up reads as the VIP approaching
    bend1, walk1 = _bend_and_walk_off(FilterConfig(doubt_variance_scale=1.0))
    assert max(tr.distance - TRUE_M for tr in bend1) > 0.2
    assert min(tr.rate for tr in walk1) < -0.3


def test_single_flagged_frames_outside_a_doubt_are_fused_as_before():
    """Box jitter flags one frame now and then; no doubt stands, and the state is the same with or without the rule."""
    jitter = lambda k: k % 9 == 4  # noqa: E731 - never the doubt's run of frames in a row
    a = _fly(VipFilter(FilterConfig()), 0.0, 3.0, bent=jitter)
    b = _fly(VipFilter(FilterConfig(doubt_variance_scale=1.0)), 0.0, 3.0, bent=jitter)
    assert [tr.distance for tr in a] == [tr.distance for tr in b]
    assert max(abs(tr.distance - TRUE_M) for tr in a) > 0.01  # the flagged frames did move it: the test can tell


def test_heights_alone_are_fused_at_the_unreliable_scale_only():
    """Without the width or Neo in the frame the heights are all there is: the rule does not silence them."""
    def fly(scale: float) -> list:
        f = VipFilter(FilterConfig(doubt_variance_scale=scale))
        _fly(f, 0.0, 2.0, bent=lambda k: False, width=False)
        return _fly(f, 2.0, 2.0, bent=lambda k: True, width=False)

    assert [tr.distance for tr in fly(100.0)] == [tr.distance for tr in fly(1.0)]


def test_doubt_variance_scale_is_checked():
    with pytest.raises(ConfigError):
        VipFilter(dataclasses.replace(FilterConfig(), doubt_variance_scale=0.5))
