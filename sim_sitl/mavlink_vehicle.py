"""A simulated multicopter speaking MAVLink 2 on a UDP or TCP port: ArduCopter-like (GUIDED) by default,
PX4-like (OFFBOARD) with `autopilot="px4"`.

PX4 flavour (as seen on v1.16 SITL): HEARTBEAT autopilot MAV_AUTOPILOT_PX4 with custom_mode
main << 16 | sub << 24; OFFBOARD is accepted without a setpoint stream but arming in it is refused until
`offboard_arm_stream_s` of >= 2 Hz setpoints have flowed; velocity in LOCAL_NED and BODY_NED only;
setpoints stopping for `offboard_loss_timeout` in OFFBOARD fail safe to Position, which with no RC sticks
holds position while descending; NAV_TAKEOFF param7 is AMSL (NaN: `px4_takeoff_alt_m`); auto-disarm after
landing. PX4's data-link-loss action (NAV_DLL_ACT) defaults to off, so no GCS failsafe in that flavour.

Lockstep: call `step(dt)` (reads every waiting packet, steps the dynamics, sends what is due).
Real time: `start()` runs the same step from a thread at `rate_hz`. Times inside (time-to-ready,
guided timeout, GCS failsafe) are simulated seconds, counted by `step`, and every one is a parameter.

Its parts, each a mixin on this class: commands and setpoints (mavlink_vehicle_commands), what a ground
station asks on connect: parameters, AUTOPILOT_VERSION, missions (mavlink_vehicle_gcs, table in
vehicle_params), behaviour over time (mavlink_vehicle_arducopter, mavlink_vehicle_px4), telemetry
(mavlink_vehicle_telemetry), the firmware-like boot (vehicle_boot). It never imports drivers/, the code it
tests: mode tables and message formats are its own (vehicle_modes, pymavlink, the MAVLink spec).
"""
from __future__ import annotations

import logging
import math
import random
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from sim_sitl.vehicle_modes import ARDUCOPTER_MODES, PX4_MODES, mavlink, mavutil, mode_name, px4_canon  # noqa: E402
from sim_sitl.vehicle_modes import signing_key as signing_key_bytes  # noqa: E402
from neo_flight.errors import InvalidInputError, LinkError  # noqa: E402
from neo_flight.types import Clock, MonotonicClock  # noqa: E402
from sim_sitl.dynamics import MulticopterModel, VehicleParams  # noqa: E402
from sim_sitl.mavlink_vehicle_arducopter import ArduCopterBehaviour  # noqa: E402
from sim_sitl.mavlink_vehicle_commands import VehicleCommands  # noqa: E402
from sim_sitl.mavlink_vehicle_gcs import FULL_PACK_V, GroundStationAnswers  # noqa: E402
from sim_sitl.mavlink_vehicle_px4 import Px4Behaviour  # noqa: E402
from sim_sitl.mavlink_vehicle_telemetry import DEFAULT_RATES, VehicleTelemetry  # noqa: E402
from sim_sitl.vehicle_boot import FirmwareBoot  # noqa: E402
from sim_sitl.vehicle_params import params_for  # noqa: E402

__all__ = ["MavlinkVehicle", "VehicleStats", "SUPPORTED_MODES", "PX4_SUPPORTED_MODES"]

log = logging.getLogger(__name__)

#: Modes this vehicle implements (ArduCopter numbers).
SUPPORTED_MODES = {name: ARDUCOPTER_MODES[name] for name in ("STABILIZE", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE")}
_NEEDS_POSITION = {"GUIDED", "LOITER", "RTL", "BRAKE"}
#: Modes the PX4 flavour implements (HEARTBEAT custom_mode, sim_sitl/vehicle_modes.py).
PX4_SUPPORTED_MODES = {name: PX4_MODES[name] for name in (
    "POSCTL", "OFFBOARD", "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL")}
_PX4_NEEDS_POSITION = set(PX4_SUPPORTED_MODES)
#: What each role is called per flavour (the velocity mode, landing, return).
_ROLE_NAMES = {"ardupilot": {"velocity": "GUIDED", "land": "LAND", "rtl": "RTL"},
               "px4": {"velocity": "OFFBOARD", "land": "AUTO.LAND", "rtl": "AUTO.RTL"}}


@dataclass
class VehicleStats:
    received: int = 0
    sent: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    not_for_us: int = 0
    setpoints: int = 0
    dropped_loss: int = 0
    ignored_setpoints: int = 0
    #: PX4 flavour: setpoints in a frame PX4 rejects (BODY_OFFSET_NED, ...).
    rejected_frame: int = 0
    dropped_blackout: int = 0
    #: PARAM_REQUEST_READ / PARAM_SET of a name (or index) the vehicle does not have.
    unknown_params: int = 0
    #: PARAM_SET refused (read-only, outside the range, a value not implemented).
    params_refused: int = 0
    commands: dict[str, int] = field(default_factory=dict)


class MavlinkVehicle(VehicleCommands, GroundStationAnswers, ArduCopterBehaviour, Px4Behaviour, VehicleTelemetry,
                     FirmwareBoot):
    """ArduCopter-in-GUIDED look-alike over a real socket, with `MulticopterModel` dynamics."""

    def __init__(
        self,
        url: str = "udpin:127.0.0.1:0",
        *,
        params: VehicleParams | None = None,
        time_to_ready: float = 2.0,
        firmware_boot: bool = False,
        boot_end_s: float = 2.0,
        guided_timeout: float = 3.0,
        gcs_timeout: float = 5.0,
        fs_gcs_enable: bool = True,
        gcs_sysid: int = 255,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: str | bytes | None = None,
        clock: Clock | None = None,
        realtime: bool = False,
        rate_hz: float = 50.0,
        home_lat: float = 47.397742,
        home_lon: float = 8.545594,
        home_alt_m: float = 488.0,
        rtl_alt_m: float = 10.0,
        disarm_delay: float = 10.0,
        land_disarm_s: float = 0.5,
        heartbeat_hz: float = 1.0,
        autopilot: str = "ardupilot",
        offboard_loss_timeout: float = 1.0,
        offboard_arm_stream_s: float = 1.0,
        px4_takeoff_alt_m: float = 2.5,
        position_descent_mps: float = 0.5,
    ) -> None:
        _check_args(system_id, gcs_sysid, autopilot, offboard_loss_timeout=offboard_loss_timeout,
                    offboard_arm_stream_s=offboard_arm_stream_s, px4_takeoff_alt_m=px4_takeoff_alt_m,
                    position_descent_mps=position_descent_mps)
        self.autopilot = autopilot
        self._modes = PX4_SUPPORTED_MODES if autopilot == "px4" else SUPPORTED_MODES
        self._needs_position = _PX4_NEEDS_POSITION if autopilot == "px4" else _NEEDS_POSITION
        self._roles = _ROLE_NAMES[autopilot]
        self._params = params_for(autopilot)  # what a ground station reads and sets (vehicle_params)
        self.offboard_loss_timeout = float(offboard_loss_timeout)
        self.offboard_arm_stream_s = float(offboard_arm_stream_s)
        self.px4_takeoff_alt_m, self.position_descent_mps = float(px4_takeoff_alt_m), float(position_descent_mps)
        self.url, self.system_id, self.component_id = url, system_id, component_id
        self.time_to_ready = float(time_to_ready)
        self.firmware_boot, self.boot_end_s, self._boot_reset_done = bool(firmware_boot), float(boot_end_s), False
        self.guided_timeout, self.gcs_timeout = float(guided_timeout), float(gcs_timeout)
        #: The GCS failsafe (FS_GCS_ENABLE): on or off, and the mode it switches to (LAND, or RTL).
        self.fs_gcs_enable, self.fs_gcs_action, self.gcs_sysid = bool(fs_gcs_enable), "LAND", int(gcs_sysid)
        self.home_lat, self.home_lon, self.home_alt_m = float(home_lat), float(home_lon), float(home_alt_m)
        self.rtl_alt_m, self.disarm_delay = float(rtl_alt_m), float(disarm_delay)
        self.land_disarm_s = float(land_disarm_s)
        self.rate_hz, self.heartbeat_period = float(rate_hz), 1.0 / float(heartbeat_hz)
        self.sim_batt_voltage = FULL_PACK_V  # full-charge V (SIM_BATT_VOLTAGE): the reported voltage scales
        self.model = MulticopterModel(params)  # generic by default; ARDUCOPTER_SITL_PARAMS: the firmware's response
        self.stats, self._clock = VehicleStats(), clock or MonotonicClock()
        self._init_runtime()
        self._conn = _open_connection(url, system_id, component_id, signing_key)
        self._conn.mav.set_send_callback(self._on_sent)
        if realtime:
            self.start()

    def _init_runtime(self) -> None:
        """The state that changes while flying: mode, timers, setpoints, faults, stream schedule, history."""
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._t = 0.0
        # PX4 boots in Hold with no RC; ArduCopter in STABILIZE.
        initial = "AUTO.LOITER" if self.autopilot == "px4" else "STABILIZE"
        self.custom_mode = self._modes[initial]
        # PX4 setpoint stream bookkeeping: when the current >= 2 Hz stream began, when OFFBOARD was entered.
        self._stream_start_t: float | None = None
        self._offboard_since: float | None = None
        self._posctl_ne: tuple[float, float] | None = None
        self._was_airborne = False
        self._last_setpoint_t: float | None = None
        self._last_any_setpoint_t: float | None = None
        self._yaw_target: float | None = None
        self._velocity_ned: tuple[float, float, float, float] | None = None
        self._gcs_last: float | None = None
        self._gcs_failsafe = False
        self._armed_idle_since: float | None = None
        self._rtl_landing = False
        self._blackout_until = -math.inf
        self._loss: tuple[float, float, str, random.Random] | None = None
        self._rates: dict[str, float] = dict(DEFAULT_RATES)
        self._next_due: dict[str, float] = {}
        self._next_hb = 0.0
        self.status_texts: list[str] = []
        self.mode_history: list[tuple[float, str]] = [(0.0, initial)]

    # ------------------------------------------------------------------ properties
    @property
    def port(self) -> int:
        """The local port (ephemeral when the url asked for port 0)."""
        sock = getattr(self._conn, "listen", None) or getattr(self._conn, "port", None)
        return int(sock.getsockname()[1])

    @property
    def mode(self) -> str:
        return mode_name(self.autopilot, self.custom_mode)

    @property
    def t(self) -> float:
        return self._t

    @property
    def ready(self) -> bool:
        return self._t >= self.time_to_ready

    @property
    def state(self):  # -> VehicleState
        return self.model.state

    # ------------------------------------------------------------------ test hooks
    def set_mode(self, name: str) -> None:
        """Change mode as a pilot's mode switch would (no MAVLink involved)."""
        with self._lock:
            self._enter_mode(self._canon(name), reason="RC")

    def _canon(self, name: str) -> str:
        """Canonical mode name for this flavour (PX4 aliases such as HOLD or POSITION resolved)."""
        if self.autopilot == "px4":
            return px4_canon(name)
        return str(name).upper()

    @property
    def offboard_stream_ok(self) -> bool:
        """PX4: setpoints have flowed at >= 2 Hz for offboard_arm_stream_s and are still flowing."""
        return (self._stream_start_t is not None and self._last_any_setpoint_t is not None
                and self._t - self._last_any_setpoint_t <= 0.5
                and self._t - self._stream_start_t >= self.offboard_arm_stream_s)

    def inject_fault(self, kind: str, duration: float = 1.0, *, rate: float = 0.0,
                     direction: str = "both", seed: int = 0) -> None:
        """Faults: "blackout" drops every packet in and out for `duration` simulated seconds;
        "packet_loss" drops each datagram with probability `rate` (seeded) in `direction`."""
        with self._lock:
            if kind == "blackout":
                self._blackout_until = self._t + float(duration)
            elif kind == "packet_loss":
                if not 0.0 <= rate <= 1.0 or direction not in ("uplink", "downlink", "both"):
                    raise InvalidInputError(f"packet_loss needs rate in [0, 1] and a direction, got {rate}, {direction!r}")
                self._loss = (self._t + float(duration), float(rate), direction, random.Random(seed))
            else:
                raise InvalidInputError(f"unknown fault {kind!r}; known: blackout, packet_loss")

    def _lost(self, way: str) -> bool:
        """True when the packet-loss fault drops this datagram (way: uplink = to the vehicle)."""
        if self._loss is None:
            return False
        until, rate, direction, rng = self._loss
        if self._t >= until:
            self._loss = None
            return False
        return direction in (way, "both") and rng.random() < rate

    # ------------------------------------------------------------------ I/O
    def _on_sent(self, msg: Any) -> None:
        self.stats.sent += 1

    def _send(self, fn: str, *args: Any) -> None:
        if self._t < self._blackout_until or self._closed:
            return
        if self._lost("downlink"):
            self.stats.dropped_loss += 1
            return
        try:
            getattr(self._conn.mav, fn)(*args)
        except OSError as exc:  # the client went away: keep flying
            log.debug("vehicle send failed: %s", exc)

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        self.status_texts.append(text)
        self._send("statustext_send", severity, text.encode()[:50])

    def _ack(self, msg: Any, result: int) -> None:
        self._send("command_ack_send", msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _read(self) -> None:
        while True:
            try:
                msg = self._conn.recv_msg()
            except Exception as exc:  # noqa: BLE001 - garbage must never stop the vehicle
                self.stats.bad_data += 1
                log.debug("vehicle receive error: %s", exc)
                return
            if msg is None:
                return
            if self._t < self._blackout_until:
                self.stats.dropped_blackout += 1
                continue
            if self._lost("uplink"):
                self.stats.dropped_loss += 1
                continue
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")):
                    self.stats.bad_signature += 1
                else:
                    self.stats.bad_data += 1
                continue
            self.stats.received += 1
            handler = getattr(self, "_on_" + mtype, None)
            if handler is not None:
                try:
                    handler(msg)
                except (AttributeError, TypeError, ValueError, InvalidInputError) as exc:
                    self.stats.bad_data += 1
                    log.debug("vehicle dropped malformed %s: %s", mtype, exc)

    def _for_us(self, msg: Any) -> bool:
        ts, tc = msg.target_system, getattr(msg, "target_component", 0)
        ok = ts in (0, self.system_id) and tc in (0, self.component_id)
        if not ok:
            self.stats.not_for_us += 1
        return ok

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float) -> None:
        """One lockstep tick: read packets, apply behaviour, step dynamics by dt, send due telemetry."""
        if dt < 0 or not math.isfinite(dt):
            raise InvalidInputError(f"dt must be a non-negative number, got {dt}")
        with self._lock:
            if self._closed:
                return
            self._read()
            self._boot_step()
            self._behave()
            self.model.step(dt)
            self._t += dt
            self._telemetry()

    def start(self) -> None:
        """Run `step` in real time from a background thread."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mavlink-vehicle", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        last = self._clock.now()
        self.step(0.0)
        while not self._stop.wait(period):
            now = self._clock.now()
            self.step(min(now - last, 0.5))  # a stalled thread must not teleport the vehicle
            last = now

    def serve_forever(self) -> None:
        """Run in real time on the calling thread until close() or KeyboardInterrupt."""
        self.start()
        try:
            while self._thread is not None and self._thread.is_alive():
                time.sleep(0.2)
        finally:
            self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None
        with self._lock:
            if not self._closed:
                self._closed = True
                try:
                    self._conn.close()
                except OSError:
                    pass

    def __enter__(self) -> "MavlinkVehicle":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()



def _check_args(system_id: int, gcs_sysid: int, autopilot: str, **non_negative: float) -> None:
    """The constructor's checks: ids in 1..255, a known flavour, the PX4 timings non-negative numbers."""
    if not 1 <= system_id <= 255 or not 1 <= gcs_sysid <= 255:
        raise InvalidInputError(f"system ids must be in 1..255, got {system_id} and {gcs_sysid}")
    if autopilot not in ("ardupilot", "px4"):
        raise InvalidInputError(f"autopilot must be 'ardupilot' or 'px4', got {autopilot!r}")
    for pname, pval in non_negative.items():
        if not (isinstance(pval, (int, float)) and math.isfinite(pval) and pval >= 0):
            raise InvalidInputError(f"{pname} must be a non-negative number, got {pval!r}")


def _open_connection(url: str, system_id: int, component_id: int, signing_key: str | bytes | None) -> Any:
    """The vehicle's pymavlink connection: robust parsing (garbage must not stop it), signing when keyed."""
    try:
        conn = mavutil.mavlink_connection(url, source_system=system_id, source_component=component_id)
    except Exception as exc:  # pymavlink raises OSError/ValueError for bad strings or busy ports
        raise LinkError(f"simulated vehicle cannot open {url!r}: {exc}") from exc
    conn.robust_parsing = True
    conn.mav.robust_parsing = True
    if signing_key is not None:
        conn.setup_signing(signing_key_bytes(signing_key), sign_outgoing=True)
    return conn
