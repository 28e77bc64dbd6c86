"""Wiring of the ground view (`--view [[HOST:]PORT]`) into `fly`, `sim --realtime` and `replay`.

The composition root is the only place that knows both the mission's stop input and the view:
the page's STOP calls `stop_input.request("web ...")`, the same latched flag the key and the UDP
STOP set, and the mission lands on its next frame.
"""
from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

log = logging.getLogger(__name__)

VIEW_HELP = ("serve the ground view web page (camera, top-down plot, VIP distance, cues, STOP) on "
             "[HOST:]PORT (default 127.0.0.1:8765; 0.0.0.0:8765 opens it to the field network)")


def add_view_argument(parser: argparse.ArgumentParser, help_text: str = VIEW_HELP) -> None:
    parser.add_argument("--view", nargs="?", const="", default=None, metavar="[HOST:]PORT", help=help_text)


def print_urls(server: Any, what: str) -> None:
    urls = server.urls()
    print(f"ground view ({what}): open {urls[0]}")
    for u in urls[1:]:
        print(f"  from another device on this network: {u}")
    if what == "live":
        print("  the ?token= part lets that page press STOP; share the link only with the safety pilot and companion")


def start_live_view(value: str, config: Any, stop_input: Any,
                    setpoint_count: Callable[[], float | None] | None = None) -> tuple[Any, Any]:
    """(feed, server): a LiveFeed for the mission's `publisher` and its running server."""
    from neo_flight.view import LiveFeed, ViewOptions, ViewServer, parse_view_address

    host, port = parse_view_address(value)
    options = ViewOptions(host=host, port=port)
    feed = LiveFeed(config, options, setpoint_count)
    server = ViewServer(feed, host, port, options=options,
                        on_stop=lambda source: stop_input.request(source, "stop")).start()
    print_urls(server, "live")
    return feed, server


def sim_stop_input(config: Any) -> Any:
    """The simulator's stop input: the same StopInput as `fly`, without keys or UDP (the page is its button)."""
    from neo_flight.app.wiring import make_stop_input

    return make_stop_input(config, keys=False, udp=False)


def link_setpoints(holder: Any) -> Callable[[], float | None]:
    """Setpoints the link has sent so far (MavlinkLink.stats), read lazily from `holder.link`."""
    def count() -> float | None:
        stats = getattr(getattr(holder, "link", None), "stats", None)
        return getattr(stats, "setpoints_sent", None)

    return count


def format_frame_times(feed: Any) -> list[str]:
    """The mission loop's frame time (step + publish) by how many browsers watched, for the terminal."""
    st = feed.frame_time_stats()
    lines = []
    for k, v in st["by_clients"].items():
        f, p = v["frame"], v["period"]
        if f["n"]:
            lines.append(f"mission frame time with {k} browser(s) watching: median {f['median_ms']:.2f} ms, "
                         f"p95 {f['p95_ms']:.2f} ms over {f['n']} frames (frame period median "
                         f"{(p['median_ms'] or 0):.1f} ms, p95 {(p['p95_ms'] or 0):.1f} ms)")
    return lines


def close_view(server: Any, feed: Any = None) -> None:
    if server is None:
        return
    if feed is not None:
        for line in format_frame_times(feed):
            print(line)
    server.close()


def serve_replay(records: Sequence[Mapping[str, Any]], log_path: Path, frames_dir: Path | None, value: str,
                 max_seconds: float | None = None) -> int:
    """Serve the log through the page until Ctrl-C (or `max_seconds`)."""
    from neo_flight.recorder import default_frames_dir
    from neo_flight.view import ReplayFeed, ViewOptions, ViewServer, parse_view_address

    host, port = parse_view_address(value)
    frames = frames_dir if frames_dir is not None else default_frames_dir(log_path)
    feed = ReplayFeed(records, frames if frames.is_dir() else None, options=ViewOptions(host=host, port=port))
    server = ViewServer(feed, host, port, options=feed.options).start()
    print_urls(server, "replay")
    if not feed.images:
        print(f"  no saved frames in {frames}: the camera panel draws the boxes on a blank frame")
    print("  STOP is disabled in replay; Ctrl-C ends the replay server")
    t0 = time.monotonic()
    try:
        while max_seconds is None or time.monotonic() - t0 < max_seconds:
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("replay server stopped")
    finally:
        server.close()
    return 0


class SimView:
    """`neo-flight sim --realtime --view`: the page's STOP through a StopInput handed to the mission."""

    def __init__(self, value: str, options: Any) -> None:
        from neo_flight.config import FlightConfig

        cfg = options.config or FlightConfig()
        self.stop = sim_stop_input(cfg)
        try:
            self.feed, self.server = start_live_view(value, cfg, self.stop)
        except BaseException:
            self.stop.close()
            raise
        options.stop_input = self.stop
        options.publisher = self.feed
        options.rgb = True  # the camera panel shows the rendered picture

    def attach(self, runner: Any) -> None:
        """The runner's own config (the scenario's camera) and its link's setpoint counter."""
        self.feed.config = runner.cfg
        self.feed.setpoint_count = link_setpoints(runner)

    def close(self) -> None:
        close_view(self.server, self.feed)
        self.stop.close()
