"""`nearest` and Neo (controllers/kalman.py, `nearest_neo`), the stopped-VIP witness, and `nearest` when the
sources disagree.

A real monocular network reads 20-35 % short for seconds (issue 14); a bend or a sit fools the height sources
and the posture check sees it, and a turn fools only the width. With "corroborated" Neo is one vote in `nearest`
while the height sources are in doubt; with "unwitnessed" (the default) the stopped-VIP witness stands in for it
then. These tests drive the real VipFilter with hand-made readings; the thresholds are the config's own values.
"""
from __future__ import annotations

import dataclasses

import pytest

import controllers.kalman as kalman
from controllers.kalman import NEAREST_DISAGREE_M, VipFilter
from neo_flight.config import FilterConfig
from neo_flight.errors import ConfigError
from neo_flight.types import VipMeasurement

DT = 1.0 / 30.0
#: The mode in which Neo counts while the heights are in doubt (no witness stands in for it).
CORROBORATED = FilterConfig(nearest_neo="corroborated", stop_witness=False)
BOX_M = 3.8
NEO_SHORT_M = 2.9  # Neo 0.9 m short, as PyDNet-like drift reads it at 4 m for seconds


def _frame(t: float, *, neo: float = NEO_SHORT_M, box: float = BOX_M, reliable: bool = True,
           width: bool = True, width_reliable: bool | None = None,
           may_read_far: bool | None = None) -> list[VipMeasurement]:
    ms = [VipMeasurement(t, box, "regression", 0.0, reliable=reliable, may_read_far=may_read_far),
          VipMeasurement(t, box, "geometric", 0.0, reliable=reliable, may_read_far=may_read_far),
          VipMeasurement(t, neo, "neo", 0.0)]
    if width:
        ms.append(VipMeasurement(t, box, "vest_width", 0.0,
                                 reliable=reliable if width_reliable is None else width_reliable))
    return ms


def _fly(f: VipFilter, t0: float, seconds: float, **kw) -> list:
    tracks = []
    k = 0
    while k * DT < seconds:
        t = t0 + k * DT
        tracks.append(f.update_measurements(t, _frame(t, **kw)))
        k += 1
    return tracks


@pytest.mark.parametrize("cfg", [FilterConfig(), CORROBORATED], ids=["unwitnessed", "corroborated"])
def test_corroborated_box_sources_leave_a_lone_short_neo_out_of_nearest(cfg):
    f = VipFilter(cfg)
    track = _fly(f, 0.0, 2.0)[-1]
    assert track.nearest == pytest.approx(BOX_M, abs=0.02)
    assert track.governing_distance == pytest.approx(min(BOX_M, track.distance), abs=1e-9)


def test_always_keeps_neo_in_nearest():
    f = VipFilter(FilterConfig(nearest_neo="always"))
    assert _fly(f, 0.0, 2.0)[-1].nearest == pytest.approx(NEO_SHORT_M, abs=0.02)


def test_without_the_width_source_neo_counts():
    """Two height sources fail together (a bend shrinks the box): without the width they corroborate nothing."""
    f = VipFilter()
    assert _fly(f, 0.0, 2.0, width=False)[-1].nearest == pytest.approx(NEO_SHORT_M, abs=0.02)


def test_flagged_box_readings_bring_neo_back_and_it_stays_for_the_hold():
    cfg = CORROBORATED
    f = VipFilter(cfg)
    _fly(f, 0.0, 2.0)
    # the VIP bends: the box readings come flagged; within the doubt window Neo governs again
    flagged = _fly(f, 2.0, cfg.neo_doubt_window_s + 0.1, reliable=False)
    assert flagged[-1].nearest == pytest.approx(NEO_SHORT_M, abs=0.02)
    t_end = 2.0 + cfg.neo_doubt_window_s + 0.1
    after = _fly(f, t_end, cfg.neo_doubt_hold_s + 0.5)
    # the doubt ends within the window's last fifth of flagged frames (0.1 s), the hold runs from there
    held = [tr for tr in after if tr.t - t_end < cfg.neo_doubt_hold_s - 0.05]
    late = [tr for tr in after if tr.t - t_end > cfg.neo_doubt_hold_s + 0.2 * cfg.neo_doubt_window_s + 0.05]
    assert held and all(tr.nearest == pytest.approx(NEO_SHORT_M, abs=0.02) for tr in held)
    assert late and all(tr.nearest == pytest.approx(BOX_M, abs=0.02) for tr in late)


def test_a_bends_onset_brings_neo_back_after_the_consecutive_frames():
    """A bend's first flagged frames: Neo counts once `neo_doubt_consecutive` height frames in a row were
    flagged, before the window's share is reached."""
    cfg = CORROBORATED
    f = VipFilter(cfg)
    _fly(f, 0.0, 2.0)
    seen = []
    for k in range(cfg.neo_doubt_consecutive + 1):
        t = 2.0 + k * DT
        seen.append(f.update_measurements(t, _frame(t, reliable=False)).nearest)
    n = cfg.neo_doubt_consecutive
    assert all(v == pytest.approx(BOX_M, abs=0.02) for v in seen[:n - 1])
    assert seen[n - 1] == pytest.approx(NEO_SHORT_M, abs=0.02)
    assert cfg.neo_doubt_consecutive < cfg.neo_doubt_fraction * cfg.neo_doubt_window_s / DT  # it is the sooner


def test_a_turn_flags_only_the_width_and_neo_stays_out():
    """A turned VIP narrows the vest box: the width reads far and is flagged, the heights stay right."""
    f = VipFilter()
    _fly(f, 0.0, 2.0)
    turned = _fly(f, 2.0, 2.0, width_reliable=False)
    assert all(tr.nearest == pytest.approx(BOX_M, abs=0.02) for tr in turned)


def test_box_jitter_flags_on_a_minority_of_frames_do_not_bring_neo_back():
    """The per-frame posture check trips on box jitter alone (1 frame in 6 on the realistic profile, mostly
    one or two frames at a time)."""
    f = VipFilter()
    _fly(f, 0.0, 2.0)
    tracks = []
    for k in range(90):
        t = 2.0 + k * DT
        tracks.append(f.update_measurements(t, _frame(t, reliable=(k % 6 not in (0, 1)))))
    assert all(tr.nearest == pytest.approx(BOX_M, abs=0.02) for tr in tracks)


def test_readings_not_of_the_identified_vip_bring_neo_back():
    f = VipFilter(CORROBORATED)
    _fly(f, 0.0, 2.0)
    track = None
    for k in range(30):
        t = 2.0 + k * DT
        track = f.update_measurements(t, _frame(t), is_vip=False)
    assert track.nearest == pytest.approx(NEO_SHORT_M, abs=0.02)


def test_reset_forgets_the_doubt():
    f = VipFilter()
    _fly(f, 0.0, 1.0, reliable=False)
    f.reset()
    assert _fly(f, 5.0, 2.0)[-1].nearest == pytest.approx(BOX_M, abs=0.02)


def test_disagreeing_sources_do_not_move_a_near_reading_away(monkeypatch):
    """The drone flies at 1 m/s at a VIP who stopped and bends: the height sources read the VIP walking away
    (their box shrinks), the width reads the approach. The filter's VIP speed is then the drift; moved to the
    query time with it, the width's readings would be undone. With the sources disagreeing they are moved at
    the drone's own speed (no relative motion): `nearest` is the mean of the width's recent readings."""
    def excess_over_the_width(f: VipFilter) -> list[float]:
        out, width = [], []
        for k in range(36):
            t = k * DT
            f.own_speed(t, 1.0)
            true = 4.0 - 1.0 * t
            far = true * (1.0 + 0.8 * t)
            width.append((t, true))
            tr = f.update_measurements(t, [VipMeasurement(t, far, "regression", 0.0),
                                           VipMeasurement(t, far, "geometric", 0.0),
                                           VipMeasurement(t, true, "vest_width", 0.0)])
            recent = [z for t_i, z in width if t_i >= t - kalman.NEAREST_SMOOTH_S - 1e-9]
            nearest = f.track(t + 0.2).nearest  # the command time, 0.2 s after the capture
            if tr.distance - nearest > NEAREST_DISAGREE_M:
                out.append(nearest - sum(recent) / len(recent))
        return out

    new = excess_over_the_width(VipFilter())
    assert len(new) > 20 and max(abs(e) for e in new) <= 1.0 * DT  # one frame's closure: the window's edge
    monkeypatch.setattr(kalman, "NEAREST_DISAGREE_M", float("inf"))  # always the filter's speed: the old rule
    assert max(excess_over_the_width(VipFilter())) > 0.3


def _bend(f: VipFilter, *, far: float = 1.25, stop_at: float = 2.0, seconds: float = 1.5) -> list:
    """The VIP walks at 1 m/s 3.8 m ahead of a drone flying at 1 m/s, stops at `stop_at` and bends, while
    the drone flies on: every source, Neo too, reads `far` x the truth, the heights come `may_read_far`.
    Returns (t, true distance, track) of the frames after the stop."""
    out = []
    k = 0
    while k * DT < stop_at + seconds:
        t = k * DT
        f.own_speed(t, 1.0)
        bent = t >= stop_at
        true = BOX_M - (t - stop_at if bent else 0.0)
        z = true * far if bent else true
        ms = [VipMeasurement(t, z, s, 0.0, reliable=not bent, may_read_far=bent)
              for s in ("regression", "geometric", "vest_width", "neo")]
        tr = f.update_measurements(t, ms)
        if bent:
            out.append((t, true, tr))
        k += 1
    return out


def test_the_stop_witness_holds_a_bending_vip_that_every_source_reads_far():
    """`adversarial` seeds 10 and 26 (realistic): at a bend's onset all four sources read 0.3-0.6 m far. Once
    the heights are in doubt, `nearest` is where the VIP stopped, moved by the drone's own flight."""
    cfg = FilterConfig()
    frames = _bend(VipFilter(cfg))
    n = cfg.neo_doubt_consecutive
    settled = frames[n:]
    assert settled and all(tr.nearest <= true + 0.02 for _, true, tr in settled), \
        max(tr.nearest - true for _, true, tr in settled)
    # without it, `nearest` is the sources' minimum and reads as far as they do
    unwitnessed = _bend(VipFilter(dataclasses.replace(cfg, stop_witness=False)))[n:]
    assert min(tr.nearest - true for _, true, tr in unwitnessed) > 0.3


def test_the_witness_anchors_before_the_first_flagged_frame_and_is_released_by_clear_frames():
    cfg = FilterConfig()
    f = VipFilter(cfg)
    frames = _bend(f, seconds=1.0)
    t_end = frames[-1][0]
    # the anchor is the distance when the VIP stopped (the first flagged frame), not a far reading after it
    first_witness = next(tr.nearest for _, _, tr in frames[cfg.neo_doubt_consecutive - 1:])
    assert first_witness == pytest.approx(BOX_M - (cfg.neo_doubt_consecutive - 1) * DT, abs=0.05)
    # the VIP stands up and walks on: undoubted frames (the drone hovers now); after
    # `neo_doubt_consecutive` in a row the witness is dropped and the box sources govern again
    seen = []
    for k in range(1, cfg.neo_doubt_consecutive + 3):
        t = t_end + k * DT
        f.own_speed(t, 0.0)
        seen.append(f.update_measurements(t, _frame(t, box=3.5)).nearest)
    assert seen[0] < 3.5 - 0.3  # still the witness
    assert seen[-1] == pytest.approx(3.5, abs=0.05)


def test_unwitnessed_neo_stays_out_while_a_witness_stands_and_counts_without_one():
    cfg = FilterConfig()
    assert cfg.nearest_neo == "unwitnessed" and cfg.stop_witness
    f = VipFilter(cfg)
    _fly(f, 0.0, 2.0)
    flagged = _fly(f, 2.0, 1.0, reliable=False)  # no own speed: the witness stays at the anchor, 3.8 m
    assert flagged[-1].nearest == pytest.approx(BOX_M, abs=0.02)
    f = VipFilter(dataclasses.replace(cfg, stop_witness=False))  # no witness can stand: Neo counts in doubt
    _fly(f, 0.0, 2.0)
    assert _fly(f, 2.0, 1.0, reliable=False)[-1].nearest == pytest.approx(NEO_SHORT_M, abs=0.02)


def test_may_read_far_decides_the_doubt_over_reliable():
    """A narrowed box (a turn) fails the reference check but cannot make the heights read near: flagged
    `reliable=False` with `may_read_far=False`, the heights are not in doubt."""
    f = VipFilter(CORROBORATED)
    _fly(f, 0.0, 2.0)
    assert all(tr.nearest == pytest.approx(BOX_M, abs=0.02)
               for tr in _fly(f, 2.0, 1.0, reliable=False, may_read_far=False))
    f = VipFilter(CORROBORATED)
    _fly(f, 0.0, 2.0)
    assert _fly(f, 2.0, 1.0, may_read_far=True)[-1].nearest == pytest.approx(NEO_SHORT_M, abs=0.02)


def test_the_new_keys_are_validated():
    with pytest.raises(ConfigError):
        VipFilter(dataclasses.replace(FilterConfig(), nearest_neo="sometimes"))
    with pytest.raises(ConfigError):
        VipFilter(dataclasses.replace(FilterConfig(), neo_doubt_fraction=0.0))
