"""The link's receive side: binding to one vehicle, message handlers, the telemetry snapshot."""
from __future__ import annotations

import logging
import math
from typing import Any

from drivers.mavlink_modes import decode_mode, mavlink
from neo_flight.types import Telemetry

log = logging.getLogger("drivers.mavlink")


class TelemetryMixin:
    """Receive side of `MavlinkLink` (state lives on the link; see its __init__)."""

    def _init_telemetry(self) -> None:
        """The latest telemetry pieces, command acks and message counts (called by the link's __init__)."""
        self._hb_t: float | None = None
        self._mode: str = "UNKNOWN"
        self._armed = False
        self._pos = (math.nan, math.nan, math.nan)
        self._vel = (math.nan, math.nan, math.nan)
        self._att = (math.nan, math.nan, math.nan)
        self._rel_alt: float | None = None
        self._home_amsl: float | None = None  # GLOBAL_POSITION_INT alt - relative_alt, m
        self._battery = math.nan
        self._battery_v = math.nan  # pack voltage, V (SYS_STATUS voltage_battery / BATTERY_STATUS id 0)
        self._landed_state: int | None = None
        self._status_text = ""
        self._status_seq = 0
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, generation)
        self._ack_gen = 0
        self._msg_counts: dict[str, int] = {}

    @property
    def autopilot_time_s(self) -> float | None:
        """The autopilot's own clock (time_boot_ms of its latest timed message), s; None before any."""
        return None if self._autopilot_ms is None else self._autopilot_ms / 1000.0

    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        now = self._clock.now()
        with self._cond:
            if mtype == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                if "signature" in reason:
                    self.stats.bad_signature += 1
                else:
                    self.stats.bad_data += 1
                return
            self.stats.received += 1
            if self._tlog:
                self._tlog.write(msg.get_msgbuf())
            if mtype.startswith("UNKNOWN_"):
                self.stats.unknown_messages += 1
                return
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            last = self._last_seq.get(src)
            seq = msg.get_seq()
            if last is not None and seq != (last + 1) % 256:
                self.stats.seq_gaps += 1
                self.stats.lost_packets += (seq - last - 1) % 256
            self._last_seq[src] = seq
            if not self._bound:
                if mtype == "HEARTBEAT" and self._is_vehicle_heartbeat(msg) and (
                        self.target_system is None or src[0] == self.target_system):
                    self._learn(msg)
                else:
                    if self.target_system is not None and src[0] != self.target_system:
                        self.stats.foreign_packets += 1
                    return
            if src[0] != self.target_system:
                self.stats.foreign_packets += 1
                return
            self.stats.by_type[mtype] = self.stats.by_type.get(mtype, 0) + 1
            handler = getattr(self, "_on_" + mtype, None)
            if handler is not None:
                try:
                    handler(msg, now)
                except (AttributeError, TypeError, ValueError) as exc:  # malformed field values
                    self.stats.bad_data += 1
                    log.debug("malformed %s: %s", mtype, exc)
            self._cond.notify_all()

    @staticmethod
    def _is_vehicle_heartbeat(msg: Any) -> bool:
        return (
            msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_ADSB,
                             mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
            and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
        )

    def _learn(self, msg: Any) -> None:
        if self.target_system is None:
            log.info("MAVLink: target system auto: bound to system %d, the first vehicle heartbeat heard",
                     msg.get_srcSystem())
        self.target_system = msg.get_srcSystem()
        self._bound = True
        self.target_component = msg.get_srcComponent()
        found = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mavlink.MAV_AUTOPILOT_PX4: "px4"}.get(
            msg.autopilot, "ardupilot")
        if self.autopilot_setting == "auto":
            self.autopilot = found
        elif found != self.autopilot_setting:
            log.warning("configured autopilot %s but the heartbeat says %s; using %s",
                        self.autopilot_setting, found, self.autopilot_setting)
        log.info("MAVLink: talking to system %d component %d (%s)", self.target_system,
                 self.target_component, self.autopilot)

    def _on_HEARTBEAT(self, msg: Any, now: float) -> None:
        if msg.get_srcComponent() != self.target_component or not self._is_vehicle_heartbeat(msg):
            return
        self._keeper.bind_peer(may_move=self._hb_t is None or now - self._hb_t > self.heartbeat_timeout)
        if self._rerequest_pending:
            self._rerequest_pending = False
            self._rerequest_due = True  # service() re-asks the streams (no waiting in the I/O thread)
        self._hb_t = now
        self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        mode = decode_mode(self.autopilot, msg.custom_mode)
        if (now < self._startup_until and self._desired_mode is not None and mode != self._desired_mode
                and mode not in self._requested):
            # Still starting (ArduCopter SITL falls back to its initial mode at boot end): ask again.
            if self._reask_at is None:
                self._reask_at = now
        elif mode != self._mode and self._mode != "UNKNOWN" and self._connected and mode not in self._requested:
            self._override = True
            self._override_mode = mode
            self._stream_cmd = None  # never fight: stop steering the vehicle
            log.warning("mode changed to %s without our request (pilot or failsafe): not fighting it", mode)
        self._mode = mode

    def _boot_time(self, msg: Any) -> None:
        ms = getattr(msg, "time_boot_ms", None)
        if ms is not None and ms > 0:
            self._autopilot_ms = int(ms)

    def _on_SYSTEM_TIME(self, msg: Any, now: float) -> None:
        self._boot_time(msg)

    def _on_ATTITUDE(self, msg: Any, now: float) -> None:
        self._boot_time(msg)
        if not _plausible((msg.roll, msg.pitch, msg.yaw), 2 * math.pi):
            self.stats.bad_data += 1  # issue 16: a NaN or absurd attitude is dropped, never reported
            return
        self._att = (msg.roll, msg.pitch, msg.yaw)

    def _on_LOCAL_POSITION_NED(self, msg: Any, now: float) -> None:
        self._boot_time(msg)
        if not (_plausible((msg.x, msg.y, msg.z), POSITION_BOUND_M) and _plausible((msg.vx, msg.vy, msg.vz), 100.0)):
            self.stats.bad_data += 1  # issue 16: dropped, never dead-reckoned into the mission
            return
        self._pos = (msg.x, msg.y, msg.z)
        self._vel = (msg.vx, msg.vy, msg.vz)

    def _on_GLOBAL_POSITION_INT(self, msg: Any, now: float) -> None:
        self._boot_time(msg)
        self._rel_alt = msg.relative_alt / 1000.0
        self._home_amsl = (msg.alt - msg.relative_alt) / 1000.0
        if math.isnan(self._vel[0]):
            self._vel = (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)

    def _on_SYS_STATUS(self, msg: Any, now: float) -> None:
        if 0 <= msg.battery_remaining <= 100:  # MAVLink: 0-100 %, -1 unknown; anything else is not a percentage
            self._battery = float(msg.battery_remaining)
        self._take_voltage(sys_status_volts(getattr(msg, "voltage_battery", None)))

    def _on_BATTERY_STATUS(self, msg: Any, now: float) -> None:
        if 0 <= msg.battery_remaining <= 100:
            self._battery = float(msg.battery_remaining)
        if getattr(msg, "id", 0) == 0:  # the primary pack, the one SYS_STATUS reports; a second one is not ours
            self._take_voltage(battery_status_volts(getattr(msg, "voltages", None), getattr(msg, "voltages_ext", ())))

    def _take_voltage(self, volts: float | None) -> None:
        """A pack voltage reading: None = not sent (kept as it was); NaN = garbage, counted and dropped."""
        if volts is None:
            return
        if not math.isfinite(volts):
            self.stats.bad_data += 1
            return
        self._battery_v = volts

    def _on_EXTENDED_SYS_STATE(self, msg: Any, now: float) -> None:
        self._landed_state = msg.landed_state

    def _on_STATUSTEXT(self, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        self._status_text = text.rstrip("\x00")
        self._status_seq += 1
        log.info("autopilot: %s", self._status_text)

    def _on_COMMAND_ACK(self, msg: Any, now: float) -> None:
        if getattr(msg, "target_system", 0) not in (0, self.system_id):
            return  # an ack for somebody else's command
        self._ack_gen += 1
        self._acks[msg.command] = (msg.result, self._ack_gen)


    def _landed(self) -> bool:
        if self._landed_state is not None:
            return self._landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        alt = self._rel_alt if self._rel_alt is not None else -self._pos[2]
        return (not self._armed) or (math.isfinite(alt) and alt < 0.2)

    def telemetry(self) -> Telemetry:
        now = self._clock.now()
        with self._lock:
            age = math.inf if self._hb_t is None else now - self._hb_t
            alt = self._rel_alt if self._rel_alt is not None else (
                -self._pos[2] if math.isfinite(self._pos[2]) else math.nan)
            return Telemetry(
                t=now, armed=self._armed, mode=self._mode, position=self._pos, altitude=alt,
                velocity=self._vel, attitude=self._att, battery=self._battery, heartbeat_age=age,
                link_ok=(self._connected and age <= self.heartbeat_timeout and not self._closed
                         and not self._keeper.down),
                pilot_override=self._override, last_status_text=self._status_text, landed=self._landed(),
                battery_voltage=self._battery_v,
            )


#: LOCAL_POSITION_NED farther than this from the EKF origin is not a position this mission can have, m.
POSITION_BOUND_M = 100_000.0


#: MAVLink's "not sent" for uint16 voltages (SYS_STATUS voltage_battery, BATTERY_STATUS voltages[]).
_UINT16_MAX = 65535


def _mv(value: Any) -> float | None:
    """A uint16 millivolt field as a number (None: not a number at all, e.g. a hand-made message)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def sys_status_volts(mv: Any) -> float | None:
    """SYS_STATUS voltage_battery (mV) in V; None when not sent (UINT16_MAX) or 0 (ArduPilot's value without a
    battery monitor: an autopilot cannot run on a 0 V pack); NaN for garbage (non-finite, negative, not a number)."""
    v = _mv(mv)
    if v is None or not math.isfinite(v) or v < 0 or v > _UINT16_MAX:
        return math.nan
    if v in (0, _UINT16_MAX):
        return None
    return v / 1000.0


def battery_status_volts(voltages: Any, voltages_ext: Any = ()) -> float | None:
    """BATTERY_STATUS pack voltage, V: the sum of the cells sent (common.xml: voltages[] in mV, UINT16_MAX =
    no cell; voltages_ext[] cells 11-14, 0 = no cell). Summing is right for each form the spec allows: one
    reading a cell; the whole pack in cell 0 with the rest UINT16_MAX (cell voltages not measured); a pack
    above 65.534 V split as 65534 in cell 0 and the rest in cell 1. None when no cell was sent; NaN for garbage."""
    try:
        main, ext = list(voltages or ()), list(voltages_ext or ())
    except TypeError:
        return math.nan
    total, cells = 0.0, 0
    for raw, unused in [(x, _UINT16_MAX) for x in main] + [(x, 0) for x in ext]:
        v = _mv(raw)
        if v is None or not math.isfinite(v) or v < 0 or v > _UINT16_MAX:
            return math.nan
        if v == unused:
            continue
        total += v
        cells += 1
    if cells == 0 or total <= 0:
        return None
    return total / 1000.0


def _plausible(values: tuple, bound: float) -> bool:
    """Every value finite and within +-bound (issue 16: hostile or corrupt telemetry is dropped, not used)."""
    return all(isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= bound for v in values)
