"""`neo-flight replay LOG`: summary, plots and (with --video) the annotated camera video of a flight log.

The summary is a pure function of the log's records (`summarize`); when the records carry the
simulator's ground truth, the closed-loop metrics come from `sim_sitl.metrics.compute_metrics`,
the same code `neo-flight sim` uses. The video is drawn on the frames recorded beside the log
(`frames/`, JPEGs named by frame index, see `neo_flight.recorder.FrameSaver`).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

#: States a failsafe (or the operator) puts the mission in.
FAILSAFE_STATES = ("hold", "land", "emergency")
VIDEO_NAME = "replay.mp4"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="summary, plots and annotated video of a flight log")
    p.add_argument("log", metavar="LOG", help="flight log (JSON lines, e.g. OUT/flight.jsonl)")
    p.add_argument("--out", metavar="DIR", help="where plots, summary.json and the video go (default: the log's folder)")
    p.add_argument("--video", action="store_true", help=f"render the annotated camera video ({VIDEO_NAME})")
    p.add_argument("--frames", metavar="DIR",
                   help="recorded frames folder (default: frames/ beside the log); implies --video")
    p.add_argument("--fps", type=float, help="video frame rate (default: from the recorded capture times)")
    p.add_argument("--codec", choices=("auto", "h264", "mp4v"), default="auto",
                   help="video codec: h264 needs PyAV (neo-flight[video]); auto picks it when installed")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    from neo_flight.app.commands.view_support import add_view_argument

    add_view_argument(p, "play the log through the ground view page (time slider; STOP disabled) on "
                         "[HOST:]PORT (default 127.0.0.1:8765) until Ctrl-C")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from neo_flight.errors import InvalidInputError
    from neo_flight.recorder import read_log

    log_path = Path(args.log)
    records = list(read_log(log_path))
    if not any(r.get("type") == "frame" for r in records):
        raise InvalidInputError(f"flight log {log_path} holds no frame records: nothing to replay")
    out = Path(args.out) if args.out else log_path.parent  # replay keeps writing beside its log
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(f"--out {out}: cannot write there ({exc.strerror or exc}); choose a folder "
                                f"you can write to") from exc
    try:
        summary = summarize(records, truncated=_last_line_truncated(log_path))
        text = format_summary(summary)
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        raise InvalidInputError(f"flight log {log_path} holds records of an unexpected shape ({exc!r}); "
                                f"is it a NeoFlight flight.jsonl, written by this version?") from exc
    print(f"flight log {log_path}")
    print(text)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str), encoding="utf-8")
    print(f"summary written to {out / 'summary.json'}")

    if not args.no_plots:
        from neo_flight.flight_plots import plots_available, write_flight_plots

        if not plots_available():
            print("plots skipped: matplotlib is not installed (pip install 'neo-flight[report]')")
        else:
            written = write_flight_plots(records, out)
            print(f"plots written: {', '.join(str(p) for p in written)}")

    if args.video or args.frames:
        from neo_flight.recorder import default_frames_dir

        frames_dir = Path(args.frames) if args.frames else default_frames_dir(log_path)
        n, skipped, path, codec = render_video(records, frames_dir, out / VIDEO_NAME, fps=args.fps, codec=args.codec)
        note = f" ({skipped} records had no recorded frame)" if skipped else ""
        print(f"video written: {path} ({n} frames, {codec}){note}")
    if getattr(args, "view", None) is not None:
        from neo_flight.app.commands.view_support import serve_replay

        return serve_replay(records, log_path, Path(args.frames) if args.frames else None, args.view)
    return 0


# ---------------------------------------------------------------------- summary
def summarize(records: Sequence[Mapping[str, Any]], truncated: bool = False) -> dict[str, Any]:
    """Duration, transitions, failsafes, cues, errors and distance statistics of a flight log."""
    header = next((r for r in records if r.get("type") == "header"), {})
    frames = [r for r in records if r.get("type") == "frame"]
    ts = [float(r["t"]) for r in frames if _finite(r.get("t"))]
    transitions, prev = [], None
    for r in frames:
        st = r.get("state")
        if st != prev:
            transitions.append({"t": r.get("t"), "from": prev, "to": st, "reason": r.get("reason", "")})
            prev = st
    cues = [{"t": r.get("t"), **{k: c.get(k) for k in ("kind", "level", "text")}}
            for r in frames for c in (r.get("cues") or []) if isinstance(c, Mapping)]
    errors: dict[str, int] = {}
    for r in frames:
        for e in r.get("errors") or []:
            key = str(e).split(":", 1)[0]
            errors[key] = errors.get(key, 0) + 1
    last = frames[-1] if frames else {}
    tel = last.get("telemetry") or {}
    out: dict[str, Any] = {
        "header": {k: v for k, v in header.items() if k != "type"},
        "frames": len(frames),
        "frames_perceived": sum(1 for r in frames if r.get("estimates") is not None),
        "duration_s": (ts[-1] - ts[0]) if len(ts) >= 2 else 0.0,
        "start_t": ts[0] if ts else None,
        "final_state": last.get("state"),
        "final_armed": tel.get("armed"),
        "transitions": transitions,
        "failsafe_events": [tr for tr in transitions if tr["to"] in FAILSAFE_STATES],
        "cues": cues,
        "errors": errors,
        "recalibrations": sum(1 for r in frames if r.get("recalibrated")),
        "vip_distance_m": _vip_distance_stats(frames),
        "truncated_last_record": truncated,
        "ends_in_flight": _ends_in_flight(last),
    }
    if any(r.get("truth") for r in frames):
        from neo_flight.config import FollowConfig
        from sim_sitl.metrics import compute_metrics

        fc = FollowConfig()
        out["metrics"] = compute_metrics(
            records, scenario=str(header.get("scenario", "replay")), seed=int(header.get("seed", 0) or 0),
            sim_seconds=out["duration_s"], wall_seconds=0.0, d_band=(fc.d_min, fc.d_max),
        )
    return out


def _ends_in_flight(last: Mapping[str, Any]) -> bool:
    """True when the last record is neither landed nor before take-off: the run was cut short."""
    tel = last.get("telemetry") or {}
    state = last.get("state")
    if not last or state in ("landed", "preflight"):
        return False
    return not (isinstance(tel, Mapping) and tel.get("armed") is False)


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def _vip_distance_stats(frames: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, float | int]]:
    """Per method (and the filtered track): count, median, min and max of the VIP distance."""
    import numpy as np

    per: dict[str, list[float]] = {}
    for r in frames:
        for e in (r.get("estimates") or {}).get("vip", []):
            if _finite(e.get("distance")):
                per.setdefault(str(e.get("method")), []).append(float(e["distance"]))
        tr = r.get("track") or {}
        if tr.get("status") == "tracking" and _finite(tr.get("distance")):
            per.setdefault("filtered", []).append(float(tr["distance"]))
    return {m: {"count": len(v), "median": float(np.median(v)), "min": float(min(v)), "max": float(max(v))}
            for m, v in per.items()}


def _fmt(v: Any, spec: str = ".2f") -> str:
    return format(v, spec) if _finite(v) else "-"


def format_summary(s: Mapping[str, Any]) -> str:
    """The summary as the operator reads it."""
    lines = []
    hdr = {k: v for k, v in s["header"].items() if isinstance(v, (str, int, float, bool)) and k != "schema"}
    if hdr:
        lines.append("  " + "  ".join(f"{k}={v}" for k, v in hdr.items()))
    lines.append(f"duration {s['duration_s']:.2f} s, {s['frames']} frames ({s['frames_perceived']} perceived), "
                 f"final state {s['final_state']}" + (", disarmed" if s["final_armed"] is False else ""))
    if s["truncated_last_record"]:
        lines.append("note: the last record was truncated (process killed?) and is skipped")
    if s.get("ends_in_flight"):
        lines.append(f"note: the log ends in flight (state {s['final_state']}): the run was cut short "
                     f"(process killed or crashed); what the vehicle did afterwards is not in this log")
    lines.append(f"state transitions ({len(s['transitions'])}):")
    for tr in s["transitions"]:
        lines.append(f"  {_fmt(tr['t'], '8.2f')} s  {tr['from'] or '-':>9s} -> {tr['to']:<9s} {tr['reason']}")
    lines.append(f"failsafe events ({len(s['failsafe_events'])}):")
    for tr in s["failsafe_events"]:
        lines.append(f"  {_fmt(tr['t'], '8.2f')} s  {tr['to']}: {tr['reason']}")
    lines.append(f"cues ({len(s['cues'])}):")
    for c in s["cues"]:
        lines.append(f"  {_fmt(c['t'], '8.2f')} s  [{c.get('kind')}/{c.get('level')}] {c.get('text')}")
    if s["errors"]:
        lines.append("errors: " + ", ".join(f"{k} {v}" for k, v in sorted(s["errors"].items())))
    else:
        lines.append("errors: none")
    lines.append(f"recalibrations: {s['recalibrations']}")
    if s["vip_distance_m"]:
        lines.append("VIP distance [m]     count  median     min     max")
        for m, st in s["vip_distance_m"].items():
            lines.append(f"  {m:<16s} {st['count']:7d} {st['median']:7.2f} {st['min']:7.2f} {st['max']:7.2f}")
    m = s.get("metrics")
    if m:
        lines.append("against ground truth (true - estimated):")
        lines.append("  VIP error [m]      count  median|e|  p95|e|  median")
        for method, st in m["vip_distance_error_m"].items():
            lines.append(f"  {method:<16s} {st.get('count', 0):7d}  {_fmt(st['median_abs'], '9.3f')} "
                         f"{_fmt(st['p95_abs'], '7.3f')} {_fmt(st['median_signed'], '+7.3f')}")
        f = m["follow"]
        lines.append(f"  time in band {_fmt(f['time_in_band_frac'], '.1%')}, min VIP distance "
                     f"{_fmt(f['min_vip_distance_m'])} m, collisions {m['collisions']}")
        c = m["cues"]
        lines.append(f"  hazards true {c['hazards_true']}, cued {c['hazards_cued']}, recall {_fmt(c['recall'], '.1%')}, "
                     f"false alarms/min {_fmt(c['false_alarms_per_min'])}")
        outcome = m["failsafe"]["outcome"]
        lines.append(f"  outcome {'cut short in flight (' + outcome + ')' if s.get('ends_in_flight') else outcome}")
    return "\n".join(lines)


def _last_line_truncated(path: Path) -> bool:
    """True when the log's last non-empty line is not complete JSON (what `read_log` skips)."""
    with open(path, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 65536))
        tail = fh.read().decode("utf-8", errors="replace").strip().splitlines()
    if not tail:
        return False
    try:
        json.loads(tail[-1])
    except json.JSONDecodeError:
        return True
    return False


# ---------------------------------------------------------------------- video
def render_video(records: Sequence[Mapping[str, Any]], frames_dir: Path, out_path: Path,
                 fps: float | None = None, codec: str = "auto") -> tuple[int, int, Path, str]:
    """Annotated MP4 from the recorded frames: (frames written, records skipped, path, codec)."""
    import cv2
    import numpy as np

    from neo_flight.errors import InvalidInputError
    from neo_flight.recorder import list_frames
    from neo_flight.video import Annotator, VideoWriter

    if not frames_dir.is_dir():
        raise InvalidInputError(f"no recorded frames folder {frames_dir}: record frames during the flight "
                                "(recorder save_frames) or point --frames DIR at them")
    images = list_frames(frames_dir)
    frames = [r for r in records if r.get("type") == "frame"]
    usable = [r for r in frames if r.get("frame") is not None and int(r["frame"]) in images]
    if not usable:
        raise InvalidInputError(f"frames folder {frames_dir} holds no image for any of the log's {len(frames)} "
                                "frame records (expected JPEGs named by frame index, e.g. 000042.jpg)")
    if fps is None:
        caps = [float(r["capture_t"]) for r in usable if _finite(r.get("capture_t"))]
        dts = np.diff(caps) if len(caps) >= 2 else np.array([])
        dts = dts[dts > 0]
        fps = float(np.clip(1.0 / np.median(dts), 1.0, 120.0)) if dts.size else 30.0
    first = cv2.imread(str(images[int(usable[0]["frame"])]), cv2.IMREAD_COLOR)
    if first is None:
        raise InvalidInputError(f"cannot read recorded frame {images[int(usable[0]['frame'])]}")
    annotate = Annotator()
    written = 0
    with VideoWriter(out_path, fps, (first.shape[1], first.shape[0]), codec=codec) as writer:
        for r in frames:
            idx = r.get("frame")
            if idx is None or int(idx) not in images:
                annotate.note(r)  # its cue still shows on the next recorded frame
                continue
            img = first if written == 0 else cv2.imread(str(images[int(idx)]), cv2.IMREAD_COLOR)
            if img is None:
                annotate.note(r)
                continue  # an unreadable JPEG: the rest of the video still comes out
            writer.write(annotate(img, r))
            written += 1
        used_codec = writer.codec
    return written, len(frames) - written, out_path, used_codec
