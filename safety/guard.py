"""The last filter on every velocity command (`Supervisor.guard` calls `guard_command`).

It trusts nothing upstream: the controller may have a bug, the track may be missing or NaN.

- In a state that must not move (preflight, takeoff, hold, land, landed, emergency) everything is
  zeroed, except a backoff in hold/land.
- Speed, climb and yaw-rate limits are clamped; in acquire only yaw passes.
- Moving (follow/acquire/backoff) with no track, or a track whose distance or governing distance is
  not finite: the whole command is zeroed (a hold), whatever the controller sent.
- The component towards the VIP is at most `forward_limit` (the stopping envelope at the PREDICTED
  governing distance, computed by the caller from controllers/envelope.py) when one is given.
- Below d_min (the track's governing distance) no component towards the VIP survives and the
  horizontal speed is at most backoff_speed; descending is removed too.
"""
from __future__ import annotations

import math

from neo_flight.config import FollowConfig
from neo_flight.types import VelocityCommand, VipTrack

__all__ = ["guard_command", "ZERO_STATES"]

#: States in which no velocity command may move the vehicle (except a backoff in hold/land).
ZERO_STATES = ("preflight", "takeoff", "hold", "land", "landed", "emergency")


def _usable(track: VipTrack | None) -> bool:
    return (track is not None and math.isfinite(track.distance) and math.isfinite(track.governing_distance)
            and math.isfinite(track.bearing))


def _limits(vx: float, vy: float, vz: float, yr: float, f: FollowConfig, notes: list[str]):
    h = math.hypot(vx, vy)
    if h > f.max_speed:
        k = f.max_speed / h
        vx, vy = vx * k, vy * k
        notes.append(f"speed clamped to {f.max_speed:g} m/s")
    if abs(vz) > f.max_vz:
        vz = math.copysign(f.max_vz, vz)
        notes.append("vz clamped")
    if abs(yr) > f.max_yaw_rate:
        yr = math.copysign(f.max_yaw_rate, yr)
        notes.append("yaw rate clamped")
    return vx, vy, vz, yr


def _towards(tr: VipTrack) -> tuple[float, float]:
    """Unit vector towards the VIP in body FRD (camera bearing, positive right)."""
    return math.cos(tr.bearing), math.sin(tr.bearing)


def guard_command(command: VelocityCommand, state: str, track: VipTrack | None, follow: FollowConfig,
                  action: str = "none", forward_limit: float | None = None) -> VelocityCommand:
    """Clamp, zero or restrict `command` for `state` and the VIP; the same object when nothing changed."""
    f = follow
    backoff = action == "backoff"
    if not all(math.isfinite(x) for x in (command.vx, command.vy, command.vz, command.yaw_rate)):
        return VelocityCommand.zero(command.t, f"guard: non-finite command zeroed ({command.reason})")
    if state in ZERO_STATES and not (backoff and state in ("hold", "land")):
        if command.vx == command.vy == command.vz == command.yaw_rate == 0.0:
            return command
        return VelocityCommand.zero(command.t, f"guard: zero in {state} ({command.reason})")
    moving = command.vx or command.vy or command.vz or command.yaw_rate
    if not _usable(track):
        if not moving:
            return command
        why = "no VIP track" if track is None else "VIP distance not finite"
        return VelocityCommand.zero(command.t, f"guard: {why}, zeroed ({command.reason})")
    tr: VipTrack = track  # type: ignore[assignment]
    notes: list[str] = []
    vx, vy, vz, yr = _limits(command.vx, command.vy, command.vz, command.yaw_rate, f, notes)
    if state == "acquire" and (vx or vy or vz):
        vx = vy = vz = 0.0  # searching: turn in place only
        notes.append("acquire: yaw only")
    ux, uy = _towards(tr)
    if forward_limit is not None:
        lim = max(0.0, forward_limit)
        along = vx * ux + vy * uy
        if along > lim:
            vx, vy = vx - (along - lim) * ux, vy - (along - lim) * uy
            notes.append(f"towards-VIP speed limited to the stopping envelope {lim:.2f} m/s")
    close = tr.governing_distance < f.d_min
    if close or backoff or state in ("hold", "land"):
        along = vx * ux + vy * uy
        if along > 0.0:
            vx, vy = vx - along * ux, vy - along * uy
            notes.append(f"towards-VIP component removed (VIP {tr.governing_distance:.2f} m < d_min {f.d_min:g} m)"
                         if close else "towards-VIP component removed (backoff)")
        h = math.hypot(vx, vy)
        if h > f.backoff_speed:
            k = f.backoff_speed / h
            vx, vy = vx * k, vy * k
            notes.append(f"limited to backoff speed {f.backoff_speed:g} m/s")
        if vz > 0.0:
            vz = 0.0  # never descend while too close to the person
            notes.append("descent removed")
    if not notes:
        return command
    return VelocityCommand(vx, vy, vz, yr, t=command.t, reason=f"guard: {'; '.join(notes)} ({command.reason})")
