// NeoFlight ground view. Reads /api/state, shows /api/stream (live) or /api/frame.jpg?t= (replay);
// the only write is POST /api/stop with the session token from this page's URL (?token=...).
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const token = new URLSearchParams(location.search).get("token") || "";
  const view = window.neoView = { stateUpdates: 0, plotUpdates: 0, cameraLoads: 0, lastT: null, mode: null };
  let mode = null, last = null, lastSeq = -1, seqChangedAt = performance.now();
  let stopSent = false, streamSetting = null;
  const replay = { t: 0, playing: true, range: [0, 0], wall: performance.now(), camBusy: false };

  const fmt = (v, d = 1, unit = "") => (v === null || v === undefined || !isFinite(v)) ? "--" : v.toFixed(d) + unit;
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

  function setText(id, text, cls) {
    const el = $(id);
    el.textContent = text;
    if (cls !== undefined) el.className = cls;
  }

  // ---------------------------------------------------------------- camera
  function cameraSource() {
    const [fps, width] = $("quality").value.split(",").map(Number);
    const img = $("camera");
    if (mode === "live") {
      const want = fps > 0 ? `/api/stream?fps=${fps}&width=${width}` : "";
      if (want !== streamSetting) { streamSetting = want; if (want) img.src = want; else img.removeAttribute("src"); }
    } else if (mode === "replay" && fps > 0 && !replay.camBusy) {
      replay.camBusy = true;
      img.src = `/api/frame.jpg?t=${replay.t.toFixed(3)}&width=${width}`;
    }
  }
  $("camera").addEventListener("load", () => { view.cameraLoads++; replay.camBusy = false; });
  $("camera").addEventListener("error", () => { replay.camBusy = false; });
  $("quality").addEventListener("change", cameraSource);

  // ---------------------------------------------------------------- canvases
  function prepare(canvas) {
    const r = window.devicePixelRatio || 1, w = canvas.clientWidth || canvas.width, h = canvas.clientHeight || canvas.height;
    if (canvas.width !== Math.round(w * r)) { canvas.width = Math.round(w * r); canvas.height = Math.round(h * r); }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(canvas.width / w, 0, 0, canvas.height / h, 0, 0);
    ctx.clearRect(0, 0, w, h);
    ctx.font = "12px system-ui, sans-serif";
    return [ctx, w, h];
  }
  const LEVEL = { imminent: "#ff3b30", caution: "#ffa500" };

  function drawMap(s) {
    const canvas = $("map"), [ctx, w, h] = prepare(canvas);
    const rings = s.rings_m || [1.5, 5.5];
    const centre = s.vip || s.drone;
    if (!centre) { ctx.fillStyle = "#9aa4b1"; ctx.fillText("no position yet", 10, 20); return; }
    const pts = [s.drone, s.vip].filter(Boolean).map((p) => [p.n, p.e])
      .concat((s.hazards || []).filter((z) => z.n !== null).map((z) => [z.n, z.e]));
    let span = 2 * rings[1] + 3;
    for (const [n, e] of pts) span = Math.max(span, 2 * Math.abs(n - centre.n) + 3, 2 * Math.abs(e - centre.e) + 3);
    span = Math.min(span, 60);
    const k = Math.min(w, h) / span;
    const X = (e) => w / 2 + (e - centre.e) * k, Y = (n) => h / 2 - (n - centre.n) * k;
    ctx.strokeStyle = "#222831"; ctx.lineWidth = 1;  // 1 m grid
    for (let m = Math.floor(centre.e - span); m <= centre.e + span; m++) { ctx.beginPath(); ctx.moveTo(X(m), 0); ctx.lineTo(X(m), h); ctx.stroke(); }
    for (let m = Math.floor(centre.n - span); m <= centre.n + span; m++) { ctx.beginPath(); ctx.moveTo(0, Y(m)); ctx.lineTo(w, Y(m)); ctx.stroke(); }
    const line = (arr, colour) => {
      if (!arr || arr.length < 2) return;
      ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath();
      arr.forEach(([n, e], i) => (i ? ctx.lineTo(X(e), Y(n)) : ctx.moveTo(X(e), Y(n))));
      ctx.stroke();
    };
    line((s.track || {}).drone, "#4ea3ff88");
    line((s.track || {}).vip, "#3cdc3c88");
    if (s.vip) {
      [[rings[0], LEVEL.imminent], [rings[1], LEVEL.caution]].forEach(([r, c]) => {
        ctx.setLineDash([6, 4]); ctx.strokeStyle = c; ctx.lineWidth = 1.5; ctx.beginPath();
        ctx.arc(X(s.vip.e), Y(s.vip.n), r * k, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
        ctx.fillStyle = c; ctx.fillText(`${r} m`, X(s.vip.e) + r * k * 0.71 + 3, Y(s.vip.n) - r * k * 0.71);
      });
      ctx.fillStyle = "#3cdc3c"; ctx.beginPath(); ctx.arc(X(s.vip.e), Y(s.vip.n), 6, 0, 2 * Math.PI); ctx.fill();
      ctx.fillText("VIP", X(s.vip.e) + 8, Y(s.vip.n) + 4);
    }
    for (const z of s.hazards || []) {
      if (z.n === null) continue;
      ctx.fillStyle = LEVEL[z.level] || "#e1e1e1";
      ctx.fillRect(X(z.e) - 5, Y(z.n) - 5, 10, 10);
      ctx.fillText(`${z.class} ${fmt(z.distance_to_vip_m)} m`, X(z.e) + 8, Y(z.n) + 4);
    }
    if (s.drone) {  // a triangle pointing along the heading (yaw from north, clockwise)
      const x = X(s.drone.e), y = Y(s.drone.n), a = s.drone.yaw, f = [Math.sin(a), -Math.cos(a)];
      ctx.fillStyle = "#4ea3ff"; ctx.beginPath();
      ctx.moveTo(x + 11 * f[0], y + 11 * f[1]);
      ctx.lineTo(x - 7 * f[0] - 6 * f[1], y - 7 * f[1] + 6 * f[0]);
      ctx.lineTo(x - 7 * f[0] + 6 * f[1], y - 7 * f[1] - 6 * f[0]);
      ctx.closePath(); ctx.fill(); ctx.fillText("drone", x + 9, y + 14);
    }
    ctx.fillStyle = "#9aa4b1"; ctx.fillText("N \u2191", w - 30, 16);
    ctx.fillRect(10, h - 12, 5 * k, 2); ctx.fillText("5 m", 12, h - 16);
  }

  function drawDistance(s) {
    const canvas = $("distance"), [ctx, w, h] = prepare(canvas);
    const band = s.band_m || [2, 4], hist = s.distance_history || [];
    const tNow = s.t === null ? 0 : s.t, t0 = tNow - 30;
    const vals = hist.map((p) => p[1]).filter((v) => v !== null);
    const yMax = Math.max(6, ...vals.map((v) => v + 0.5)), L = 34, B = 18;
    const X = (t) => L + (t - t0) / 30 * (w - L - 6), Y = (d) => (h - B) - d / yMax * (h - B - 6);
    ctx.fillStyle = "#3cdc3c22"; ctx.fillRect(L, Y(band[1]), w - L - 6, Y(band[0]) - Y(band[1]));
    ctx.fillStyle = "#9aa4b1"; ctx.strokeStyle = "#2b313b";
    for (let d = 0; d <= yMax; d += 1) { ctx.beginPath(); ctx.moveTo(L, Y(d)); ctx.lineTo(w - 6, Y(d)); ctx.stroke(); ctx.fillText(`${d} m`, 2, Y(d) + 4); }
    for (let k = 0; k <= 30; k += 10) ctx.fillText(k === 30 ? "now" : `-${30 - k} s`, X(t0 + k) - (k === 30 ? 24 : 12), h - 4);
    ctx.strokeStyle = "#ff3b30"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(L, Y(band[0])); ctx.lineTo(w - 6, Y(band[0])); ctx.stroke();
    ctx.strokeStyle = "#e8ecf1"; ctx.lineWidth = 2; ctx.beginPath();
    let pen = false, n = 0;
    for (const [t, d] of hist) {
      if (t < t0) continue;
      if (d === null) { pen = false; continue; }
      pen ? ctx.lineTo(X(t), Y(d)) : ctx.moveTo(X(t), Y(d)); pen = true; n++;
    }
    ctx.stroke();
    canvas.dataset.points = String(n);
    canvas.dataset.t = String(tNow);
    view.plotUpdates++;
  }

  // ---------------------------------------------------------------- status
  function render(s) {
    last = s;
    view.stateUpdates++; view.lastT = s.t;
    if (mode !== s.mode) setMode(s);
    if (s.seq !== lastSeq) { lastSeq = s.seq; seqChangedAt = performance.now(); }
    $("stale").hidden = mode !== "live" || performance.now() - seqChangedAt < 2000;
    setText("state", s.state || "--", "state " + (s.state || ""));
    setText("reason", s.reason || "");
    const d = s.vip_distance_m, band = s.band_m || [2, 4];
    setText("vip-distance", d === null ? "not seen" : fmt(d, 2, " m") + (s.vip_track_status === "coasting" ? " (coasting)" : ""),
      d === null ? "warn" : d < band[0] ? "bad" : d > band[1] ? "warn" : "ok");
    const volts = s.battery_voltage_v === null || s.battery_voltage_v === undefined ? "" : ", " + fmt(s.battery_voltage_v, 2, " V");
    setText("battery", fmt(s.battery, 0, " %") + volts, s.battery === null ? "" : s.battery < 25 ? "bad" : s.battery < 40 ? "warn" : "ok");
    setText("link", s.link_ok ? `ok (heartbeat ${fmt(s.heartbeat_age_s, 1)} s)` : "LOST", s.link_ok ? "ok" : "bad");
    setText("autopilot", `${s.autopilot_mode || "--"}${s.armed ? ", armed" : s.armed === false ? ", disarmed" : ""}` +
      (s.pilot_override ? ", PILOT OVERRIDE" : ""), s.pilot_override ? "warn" : "");
    setText("altitude", fmt(s.altitude_m, 1, " m"));
    setText("latency", s.latency_s === null ? "--" : fmt(1000 * s.latency_s, 0, " ms"));
    setText("setpoints", fmt(s.setpoint_rate_hz, 1, " Hz"));
    const loop = s.loop && s.loop.frame;
    setText("loop", loop && loop.median_ms !== null ? `${fmt(loop.median_ms, 1)} ms (p95 ${fmt(loop.p95_ms, 1)})` : "--");
    setText("time", s.t === null ? "--" : fmt(s.t - (s.t0 === null ? s.t : s.t0), 1, " s into the flight"));
    setText("camera-note", s.camera_note || "");
    $("cues").innerHTML = (s.cues || []).slice().reverse().slice(0, 30).map((c) =>
      `<li class="${esc(c.level)}"><span class="t">${fmt(c.t - (s.t0 || 0), 1)} s</span>\u201c${esc(c.text)}\u201d</li>`).join("");
    drawMap(s); drawDistance(s);
    stopStatus(s);
  }

  function setMode(s) {
    mode = s.mode;
    setText("mode", mode === "replay" ? "REPLAY" : "LIVE", "badge " + mode);
    $("stop").disabled = !(s.stop && s.stop.enabled);
    if (mode === "replay") {
      $("stop").title = "STOP is disabled in replay";
      $("replay-bar").hidden = false;
      replay.range = s.t_range; replay.t = s.t_range[0];
      Object.assign($("slider"), { min: s.t_range[0], max: s.t_range[1], value: s.t_range[0] });
    }
    cameraSource();
  }

  function stopStatus(s) {
    if (!stopSent) return;
    const el = $("stop-status");
    if (s.landing_confirmed) {
      el.textContent = s.armed === false || (s.altitude_m !== null && s.altitude_m < 0.2) ?
        "STOP confirmed: the drone is on the ground" : `STOP confirmed: autopilot in ${s.autopilot_mode}, landing`;
      el.className = "stop-status confirmed";
    } else {
      el.textContent = "STOP sent: waiting for telemetry to show LAND\u2026"; el.className = "stop-status pending";
    }
  }

  $("stop").addEventListener("click", async () => {
    const el = $("stop-status");
    try {
      const r = await fetch("/api/stop", { method: "POST", headers: { "X-Stop-Token": token }, cache: "no-store" });
      const body = await r.json().catch(() => ({}));
      if (r.ok) { stopSent = true; $("stop").classList.add("sent"); if (last) stopStatus(last); }
      else { el.textContent = `STOP refused (${r.status}): ${body.error || r.statusText}`; el.className = "stop-status error"; }
    } catch (e) {
      el.textContent = "STOP could not reach the drone computer: use the RC transmitter"; el.className = "stop-status error";
    }
  });

  // ---------------------------------------------------------------- replay controls
  $("play").addEventListener("click", () => { replay.playing = !replay.playing; $("play").textContent = replay.playing ? "Pause" : "Play"; replay.wall = performance.now(); });
  $("slider").addEventListener("input", () => { replay.t = Number($("slider").value); replay.wall = performance.now(); });

  // ---------------------------------------------------------------- polling
  async function tick() {
    if (mode === "replay") {
      const now = performance.now();
      if (replay.playing) {
        replay.t = Math.min(replay.range[1], replay.t + (now - replay.wall) / 1000);
        $("slider").value = replay.t;
      }
      replay.wall = now;
      setText("replay-time", `${fmt(replay.t - replay.range[0], 1)} / ${fmt(replay.range[1] - replay.range[0], 1)} s`);
    }
    try {
      const q = mode === "replay" ? `?t=${replay.t.toFixed(3)}` : "";
      const r = await fetch("/api/state" + q, { cache: "no-store" });
      render(await r.json());
      if (mode === "replay") cameraSource();
    } catch (e) {
      $("stale").hidden = false;
    }
    setTimeout(tick, 200);
  }
  window.addEventListener("load", tick);
})();
