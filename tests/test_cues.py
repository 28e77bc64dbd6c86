"""CuePolicy ordering, preemption, rate limits, phrasing; sinks incl. the tone fallback and a raising sink."""
import logging
import shutil
import stat
import time
import wave

import numpy as np
import pytest

from neo_flight.config import CuesConfig, SupervisorConfig
from neo_flight.types import Cue, Hazard, Telemetry, VipTrack
from safety.cues import (
    TONE_PATTERNS, CallableSink, CueFanout, CuePolicy, LogSink, SpeechSink, distance_words, phrase,
)
from safety.supervisor import Supervisor
from safety.zones import Transition, ZoneUpdate


def hz(hid, level="caution", d=3.0, cls="car", side="ahead", ahead=None, t=0.0):
    return Hazard(hid, cls, level, d, side, t, t, lateral=0.0, ahead=d if ahead is None else ahead)


def upd(t, hazards, raised=(), escalated=()):
    by_id = {h.id: h for h in hazards}
    trs = [Transition("raised", by_id[i], t) for i in raised] + [Transition("escalated", by_id[i], t, "caution")
                                                                  for i in escalated]
    return ZoneUpdate(t, list(hazards), trs)


# ---------------------------------------------------------------------- phrasing

@pytest.mark.parametrize(
    "metres, words",
    [(0.1, "very close"), (0.5, "half a metre"), (0.7, "half a metre"), (0.8, "one metre"), (1.0, "one metre"),
     (1.3, "one and a half metres"), (1.74, "one and a half metres"), (1.76, "two metres"), (2.4, "two metres"),
     (2.6, "three metres"), (4.0, "four metres"), (12.2, "twelve metres"), (21.0, "twenty one metres")],
)
def test_distance_words(metres, words):
    assert distance_words(metres) == words


def test_phrases_for_a_person():
    assert phrase(hz(1, "imminent", 1.0, "car", "right", ahead=0.8)) == "car ahead right, one metre"
    assert phrase(hz(2, "caution", 4.0, "bicycle", "ahead")) == "bicycle ahead, four metres"
    assert phrase(hz(3, "imminent", 1.2, "person", "left", ahead=0.1)) == "person on your left, one metre"
    assert phrase(hz(4, "caution", 2.9, "traffic_light", "left", ahead=2.5)) == "traffic light ahead left, three metres"


def test_state_phrases_follow_the_supervisors_own_reasons():
    p = CuePolicy()
    assert p.on_state(0.0, "follow", "vip_acquired: VIP at 3.0 m")[0].text == "following"
    assert p.on_state(0.0, "hold", "vip_lost: VIP not seen; holding")[0].text == "guidance lost, please stop"
    assert p.on_state(0.0, "land", "operator_stop: stop requested; landing")[0].text == "stopping, landing"
    assert p.on_state(0.0, "land", "takeoff_failed: 1.5 m not reached")[0].text == "landing"
    assert p.on_state(0.0, "emergency", "pilot_override: mode LOITER")[0].level == "warning"
    # Driven by a real supervisor: low battery in follow -> "battery low, landing".
    sup = Supervisor(SupervisorConfig(cue_lead_s=0.0))
    sup._state = "follow"
    tel = Telemetry(0.0, True, "GUIDED", (0, 0, -1.5), 1.5, (0, 0, 0), (0, 0, 0), 12.0, 0.1, True)
    d = sup.update(0.0, track=VipTrack(0.0, 3.0, 0.0, 0.01, "tracking", 0.0), telemetry=tel)
    assert d.changed and CuePolicy().on_state(d.t, d.state, d.reason)[0].text == "battery low, landing"


# ---------------------------------------------------------------------- policy

def drain(policy, t):
    out = []
    while (c := policy.next(t)) is not None:
        out.append(c)
    return out


def test_ordering_imminent_then_warning_then_caution_then_info():
    p = CuePolicy(CuesConfig(min_gap_s=1.0))
    p.on_state(0.0, "follow", "vip_acquired: ok")  # info
    p.on_zones(0.0, upd(0.0, [hz(1, "caution", 4.0)], raised=[1]))
    p.on_zones(0.0, upd(0.0, [hz(1, "caution", 4.0), hz(2, "imminent", 1.0)], raised=[2]))
    said = []
    t = 0.0
    while len(said) < 3 and t < 20:
        said += drain(p, t)
        t += 0.1
    assert [c.level for c in said] == ["imminent", "caution", "info"]
    p2 = CuePolicy()
    p2.on_zones(0.0, upd(0.0, [hz(1, "caution")], raised=[1]))
    p2.on_state(0.0, "hold", "vip_lost: x")
    assert [c.level for c in p2.pending] == ["warning", "caution"]


def test_at_most_one_utterance_and_imminent_preempts():
    p = CuePolicy(CuesConfig(min_gap_s=1.5))
    p.on_zones(0.0, upd(0.0, [hz(1, "caution", 4.0)], raised=[1]))
    assert drain(p, 0.0)[0].level == "caution"
    p.on_state(0.2, "hold", "vip_lost: x")
    assert p.next(0.2) is None  # busy: the warning waits
    h2 = hz(2, "imminent", 1.0)
    p.on_zones(0.3, upd(0.3, [hz(1, "caution", 4.0), h2], raised=[2]))
    c = p.next(0.3)
    assert c is not None and c.level == "imminent" and p.stats["preempted"] == 1
    p.on_zones(0.4, upd(0.4, [hz(1, "caution", 4.0), h2, hz(3, "imminent", 0.8)], raised=[3]))
    assert p.next(0.4) is None  # an imminent never cuts another imminent
    later = drain(p, 5.0)
    assert [c.level for c in later] == ["imminent"]


def test_standing_hazard_repeats_no_more_often_than_the_interval():
    cfg = CuesConfig(repeat_interval_s=4.0, imminent_repeat_s=2.0, min_gap_s=0.5)
    p = CuePolicy(cfg)
    said = []
    for i in range(200):  # 20 s at 10 Hz, the same caution hazard every frame
        t = i * 0.1
        p.on_zones(t, upd(t, [hz(7, "caution", 4.0 - t * 0.05)], raised=[7] if i == 0 else []))
        said += drain(p, t)
    times = [c.t for c in said]
    assert len(times) == 5  # 0, 4, 8, 12, 16
    assert all(b - a >= 4.0 - 1e-9 for a, b in zip(times, times[1:]))
    assert said[0].text == "car ahead, four metres" and said[-1].text == "car ahead, three metres"


def test_escalation_is_cued_at_once_even_within_the_interval():
    p = CuePolicy(CuesConfig(min_gap_s=0.5))
    p.on_zones(0.0, upd(0.0, [hz(1, "caution", 3.0)], raised=[1]))
    assert drain(p, 0.0)[0].level == "caution"
    p.on_zones(1.0, upd(1.0, [hz(1, "imminent", 1.4)], escalated=[1]))
    (c,) = drain(p, 1.0)
    assert c.level == "imminent" and c.text == "car ahead, one and a half metres"


def test_cleared_hazard_is_not_said_late():
    p = CuePolicy()
    p.on_zones(0.0, upd(0.0, [hz(1), hz(2)], raised=[1, 2]))
    assert len(drain(p, 0.0)) == 1
    p.on_zones(0.5, upd(0.5, [hz(1)]))  # hazard 2 cleared while waiting
    assert drain(p, 10.0) == [] and p.stats["dropped_stale"] == 1


# ---------------------------------------------------------------------- sinks

def test_raising_sink_does_not_stop_the_others(caplog):
    got = []

    def broken(cue):
        raise OSError("speaker unplugged")

    fan = CueFanout([broken, got.append, LogSink()])
    cue = Cue(0.0, "car ahead, one metre", "hazard", "imminent", 1)
    with caplog.at_level(logging.INFO):
        assert fan(cue) == 2
    assert got == [cue] and fan.failures == {0: 1}
    assert any("speaker unplugged" in r.getMessage() for r in caplog.records)
    assert any("car ahead, one metre" in r.getMessage() for r in caplog.records)


def test_callable_sink_maps_severity_and_fits_statustext():
    sent = []
    sink = CallableSink(lambda text, sev: sent.append((text, sev)))
    sink(Cue(0.0, "car ahead, one metre", "hazard", "imminent", 1))
    sink(Cue(0.0, "x" * 80, "state", "info"))
    assert sent[0] == ("car ahead, one metre", "critical")
    assert sent[1] == ("x" * 50, "info")


def _dominant_hz(path):
    with wave.open(str(path), "rb") as w:
        assert (w.getnchannels(), w.getsampwidth()) == (1, 2)
        rate, n = w.getframerate(), w.getnframes()
        x = np.frombuffer(w.readframes(n), dtype="<i2").astype(float)
    spec = np.abs(np.fft.rfft(x))
    return np.fft.rfftfreq(len(x), 1 / rate)[int(np.argmax(spec))], n / rate, np.abs(x).max()


def test_espeak_absent_falls_back_to_a_real_wav_tone_per_level(tmp_path, monkeypatch):
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))  # neither espeak-ng nor aplay can be found
    sink = SpeechSink(CuesConfig(), tone_dir=tmp_path / "tones")
    assert sink.mode == "tone" and sink.aplay is None
    sink(Cue(0.0, "car ahead, one metre", "hazard", "imminent", 1))
    imminent = sink.last_tone
    sink(Cue(0.0, "bicycle ahead, four metres", "hazard", "caution", 2))
    caution = sink.last_tone
    assert imminent.parent == tmp_path / "tones" and imminent != caution
    for path, level in ((imminent, "imminent"), (caution, "caution")):
        freq, seconds, peak = _dominant_hz(path)
        pattern = TONE_PATTERNS[level]
        beep_hz = next(f for f, _ in pattern if f > 0)
        assert freq == pytest.approx(beep_hz, abs=15)
        assert seconds == pytest.approx(sum(s for _, s in pattern), abs=0.01)
        assert peak > 10000  # audible, not silence


def wait_lines(path, n):
    for _ in range(250):
        if path.exists() and len(path.read_text().splitlines()) >= n:
            return
        time.sleep(0.02)


def _fake_tool(folder, name, log):
    path = folder / name
    path.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\nexec {shutil.which("sleep")} 5\n')
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return path


def test_espeak_present_speaks_in_a_child_process_without_blocking(tmp_path, monkeypatch):
    folder = tmp_path / "bin"
    folder.mkdir()
    log = tmp_path / "spoken.txt"
    _fake_tool(folder, "espeak-ng", log)
    monkeypatch.setenv("PATH", str(folder))
    sink = SpeechSink(CuesConfig(voice="en"))
    assert sink.mode == "espeak-ng"
    sink(Cue(0.0, "car ahead, one metre", "hazard", "imminent", 1))
    first = sink._proc
    wait_lines(log, 1)
    assert first.poll() is None  # still "speaking" (5 s): the call returned at once
    sink(Cue(0.1, "following", "state", "info"))  # the next cue cuts the current utterance
    assert first.wait(timeout=5) != 0
    wait_lines(log, 2)
    assert log.read_text().splitlines() == ["-v en -- car ahead, one metre", "-v en -- following"]
    sink.close()
    assert sink._proc is None


def test_aplay_present_plays_the_tone(tmp_path, monkeypatch):
    folder = tmp_path / "bin"
    folder.mkdir()
    log = tmp_path / "played.txt"
    _fake_tool(folder, "aplay", log)
    monkeypatch.setenv("PATH", str(folder))
    sink = SpeechSink(CuesConfig(tone_dir=str(tmp_path / "tones")))
    assert sink.mode == "tone" and sink.aplay
    sink(Cue(0.0, "car ahead, one metre", "hazard", "caution", 1))
    wait_lines(log, 1)
    assert log.read_text().split() == ["-q", str(tmp_path / "tones" / "cue_caution.wav")]
    sink.close()


def test_a_standing_hazard_is_repeated_only_inside_its_own_band():
    # issue 14: the zones keep a caution hazard to 5.7 m by hysteresis; "six metres" said again is wrong
    p = CuePolicy(CuesConfig(repeat_interval_s=4.0, min_gap_s=0.5), bands_m=(1.5, 5.5))
    said = []
    for i in range(120):
        t = i * 0.1
        d = 5.0 if t < 2.0 else 5.65  # inside the band when raised, in the hysteresis margin after
        p.on_zones(t, upd(t, [hz(3, "caution", d)], raised=[3] if i == 0 else []))
        said += drain(p, t)
    assert [c.t for c in said] == [0.0]
    # back inside the band: due again at once
    p.on_zones(12.0, upd(12.0, [hz(3, "caution", 5.2)]))
    assert [c.text for c in drain(p, 12.0)] == ["car ahead, five metres"]
