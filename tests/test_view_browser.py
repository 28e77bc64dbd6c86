"""The ground view in a real browser: Debian's headless Chromium, driven by Playwright, against a
`neo-flight sim --realtime --view` run. It waits for the camera and the distance plot to update,
saves a screenshot, presses STOP, and the simulated drone lands.

The browser is /usr/bin/chromium (Debian's `chromium` package; .ci/run installs it); Playwright
only drives it (never `playwright install`). Set NEO_FLIGHT_ARTIFACTS=DIR to keep the screenshot.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest
from view_proc import CliProcess

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _requirements() -> None:
    pytest.importorskip("aiohttp", reason="the ground view needs aiohttp (pip install 'neo-flight[view]')")
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"{CHROMIUM} is absent: install Debian's chromium (apt-get install chromium)")


def _launch(p):
    try:
        return p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    except Exception as exc:  # noqa: BLE001 - a browser that cannot start here is a skip, with why
        pytest.skip(f"{CHROMIUM} does not start headless here: {str(exc).splitlines()[0]}")


def _wait(cond, timeout: float, every: float = 0.2) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(every)
    return bool(cond())


def _not_blank(png: bytes) -> bool:
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    return img is not None and float(img.std()) > 10.0


def test_page_in_chromium_shows_the_flight_and_stop_lands_it(tmp_path):
    _requirements()
    from playwright.sync_api import sync_playwright

    out = tmp_path / "run"
    sim = CliProcess(["sim", "--realtime", "--view", "127.0.0.1:0", "--duration", "40", "--out", str(out),
                      "--no-plots"])
    try:
        url = sim.url()
        assert "?token=" in url
        with sync_playwright() as p:
            browser = _launch(p)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(url, wait_until="domcontentloaded")
            # the page keeps its Content-Security-Policy (no eval): poll from here, through the DOM
            text = lambda sel: page.locator(sel).text_content() or ""  # noqa: E731
            attr = lambda sel, name: page.locator(sel).get_attribute(name)  # noqa: E731
            assert (attr("#camera", "src") or "").startswith("/api/stream") or _wait(
                lambda: (attr("#camera", "src") or "").startswith("/api/stream"), 10), "the camera never started"
            assert _wait(lambda: text("#state") == "follow", 60), f"never followed: {text('#state')} {text('#reason')}"
            assert _wait(lambda: int(attr("#distance", "data-points") or 0) > 10, 20), "the distance plot stayed empty"
            t_plot = float(attr("#distance", "data-t"))
            shot1 = page.locator("#camera").screenshot()
            assert _wait(lambda: float(attr("#distance", "data-t")) > t_plot + 1.0, 10), "the plot stopped updating"
            shot2 = page.locator("#camera").screenshot()
            assert shot1 != shot2, "the camera picture did not change while the drone flew"
            assert _not_blank(shot2), "the camera panel shows no picture"
            artifacts = Path(os.environ.get("NEO_FLIGHT_ARTIFACTS", tmp_path))
            artifacts.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(artifacts / "ground_view.png"), full_page=False)
            assert page.is_visible("#stop") and not page.is_disabled("#stop")
            page.click("#stop")
            assert _wait(lambda: "STOP confirmed" in text("#stop-status"), 20), text("#stop-status")
            status = text("#stop-status")
            browser.close()
        rc = sim.proc.wait(90)
    finally:
        sim.close()
    text = "".join(sim.text)
    assert rc == 0, text
    assert "stop requested by web 127.0.0.1" in text, text
    assert "mission frame time with" in text, text
    frames = [json.loads(x) for x in (out / "flight.jsonl").read_text().splitlines() if '"frame"' in x]
    frames = [r for r in frames if r.get("type") == "frame"]
    stopped = [r for r in frames if "operator_stop" in str(r.get("reason"))]
    assert stopped and stopped[0]["state"] == "land", "STOP went through the stop input to the supervisor"
    assert frames[-1]["state"] == "landed" and frames[-1]["telemetry"]["armed"] is False
    assert "LAND" in status or "ground" in status
    assert (artifacts / "ground_view.png").stat().st_size > 10_000
    print(f"screenshot: {artifacts / 'ground_view.png'}")
