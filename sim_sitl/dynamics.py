"""Point-mass multicopter model shared by the simulated MAVLink vehicle, the Tello emulator and the runner.

The model is what an autopilot's velocity loop looks like from outside: a first-order response of the
NED velocity towards a target, with horizontal acceleration limited by the tilt the frame may take,
speed and climb limits, first-order yaw-rate dynamics, ground contact and a battery that drains with
time and speed. No sockets, no wall clock: `step(dt)` is deterministic (same inputs -> same states).
World frame NED with the origin where the caller puts it; `home` is the take-off point on the ground.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from neo_flight.errors import InvalidInputError
from neo_flight.types import finite_number

__all__ = ["VehicleParams", "VehicleState", "MulticopterModel", "GRAVITY", "CONTROL_MODES"]

GRAVITY = 9.80665
#: What the model's own controller is doing.
CONTROL_MODES = ("idle", "velocity_ned", "velocity_body", "position", "takeoff", "land", "hold")
# Internal integration step: small enough that tau/substep stays well inside stability.
_SUBSTEP = 0.005


@dataclass(frozen=True)
class VehicleParams:
    """Limits and time constants of a small quadcopter (defaults: a ~1 kg GUIDED-mode copter)."""

    #: Time constant of the horizontal velocity response, s.
    velocity_tau_s: float = 0.35
    #: Dead time of the horizontal velocity target, s: a velocity setpoint starts to act this long after it
    #: arrives (ArduCopter's jerk-limited command shaping looks like this from outside; 0 = at once).
    response_delay_s: float = 0.0
    #: Time constant of the vertical velocity response, s.
    climb_tau_s: float = 0.3
    #: Horizontal acceleration limit, m/s^2 (also bounded by max_tilt).
    max_accel_h: float = 5.0
    #: A PID velocity loop against linear drag instead of the plain lag (all three 0 = the plain lag):
    #: the commanded acceleration is a = e / velocity_tau_s + velocity_i_gain * integral(e) -
    #: velocity_d_gain * dv/dt for the velocity error e, and the airframe feels dv/dt = a - drag_per_s * v.
    #: PX4's multicopter velocity controller has exactly this form (MPC_XY_VEL_P_ACC = 1 / velocity_tau_s,
    #: MPC_XY_VEL_I_ACC, MPC_XY_VEL_D_ACC on the measured acceleration), SIH's airframe the drag
    #: (SIH_KDV / SIH_MASS). Integral gain, 1/s^2:
    velocity_i_gain: float = 0.0
    #: Derivative gain on the measured horizontal acceleration, s.
    velocity_d_gain: float = 0.0
    #: Linear horizontal drag per unit mass, 1/s.
    drag_per_s: float = 0.0
    #: Vertical acceleration limit, m/s^2.
    max_accel_v: float = 4.0
    #: Largest lean angle, rad.
    max_tilt_rad: float = math.radians(30.0)
    #: Horizontal speed limit, m/s.
    max_speed_h: float = 8.0
    #: Climb (up) speed limit, m/s.
    max_climb: float = 2.5
    #: Descent (down) speed limit, m/s.
    max_descent: float = 1.5
    #: Time constant of the yaw-rate response, s.
    yaw_rate_tau_s: float = 0.15
    #: Yaw rate limit, rad/s.
    max_yaw_rate: float = math.radians(120.0)
    #: Climb speed of an automatic take-off, m/s.
    takeoff_speed: float = 1.5
    #: Descent speed of an automatic landing, m/s.
    land_speed: float = 0.7
    #: Proportional gain from position error to velocity in position control, 1/s.
    position_gain: float = 1.0
    #: Position-control speed limit, m/s (the WPNAV speed of a waypoint).
    position_speed: float = 5.0
    #: Battery drain while hovering, percent per second.
    hover_drain_pct_s: float = 0.06
    #: Extra drain per m/s of speed, percent per second per (m/s).
    speed_drain_pct_s_per_mps: float = 0.01
    #: Drain while armed on the ground (motors at idle), percent per second.
    idle_drain_pct_s: float = 0.01
    #: Battery at start, percent.
    battery_start_pct: float = 100.0
    #: Horizontal coupling of the wind into the vehicle's motion, 1/s: the velocity loop rejects
    #: only part of a gust (steady drift = wind * wind_coupling * velocity_tau_s).
    wind_coupling: float = 0.4
    #: Vertical speed under which a vehicle on the ground counts as landed, m/s.
    landed_speed: float = 0.1

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidInputError(f"VehicleParams.{name} must be a finite number, got {value!r}")
            if value < 0:
                raise InvalidInputError(f"VehicleParams.{name} must not be negative, got {value}")
        for name in ("velocity_tau_s", "climb_tau_s", "yaw_rate_tau_s", "max_accel_h", "max_accel_v"):
            if getattr(self, name) <= 0:
                raise InvalidInputError(f"VehicleParams.{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.max_tilt_rad < math.pi / 2:
            raise InvalidInputError(f"VehicleParams.max_tilt_rad must be in (0, pi/2), got {self.max_tilt_rad}")


@dataclass(frozen=True)
class VehicleState:
    """A snapshot of the model. Position/velocity NED (m, m/s), attitude (roll, pitch, yaw) rad."""

    t: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    yaw: float
    yaw_rate: float
    roll: float
    pitch: float
    armed: bool
    on_ground: bool
    landed: bool
    battery_pct: float
    control: str
    #: Down coordinate of the ground (home's), m.
    ground_d: float
    #: Vertical speed at the last touchdown, m/s (a hard landing or a fall shows here).
    touchdown_speed: float = 0.0

    @property
    def altitude(self) -> float:
        """Height above home's ground, m (positive up)."""
        return self.ground_d - self.position[2]

    @property
    def attitude(self) -> tuple[float, float, float]:
        return (self.roll, self.pitch, self.yaw)

    @property
    def velocity_body(self) -> tuple[float, float, float]:
        """Velocity in the body-yaw frame (forward, right, down), m/s."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vn, ve, vd = self.velocity
        return (c * vn + s * ve, -s * vn + c * ve, vd)


def _wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi




class MulticopterModel:
    """A point-mass multicopter with its own velocity/position/takeoff/land controller."""

    def __init__(
        self,
        params: VehicleParams | None = None,
        *,
        home: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
        t: float = 0.0,
    ) -> None:
        self.params = params or VehicleParams()
        self.home = tuple(finite_number("home", h) for h in home)
        self._t = float(t)
        self._pos = list(self.home)
        self._vel = [0.0, 0.0, 0.0]
        self._yaw = _wrap(finite_number("yaw", yaw))
        self._yaw_rate = 0.0
        self._roll = 0.0
        self._pitch = 0.0
        self._armed = False
        self._on_ground = True
        self._battery = self.params.battery_start_pct
        self._control = "idle"
        self._target_v = (0.0, 0.0, 0.0)  # NED or body, per _control
        self._target_yaw_rate = 0.0
        self._target_pos = tuple(self.home)
        self._target_yaw: float | None = None
        self._touchdown_speed = 0.0
        self._wind = (0.0, 0.0, 0.0)
        # response_delay_s: horizontal velocity targets waiting to act, (t_act, (kind, x, y)), and the acting one
        self._pending_h: deque[tuple[float, tuple[str, float, float]]] = deque()
        self._acting_h: tuple[str, float, float] = ("velocity_ned", 0.0, 0.0)
        #: The PID velocity loop's integral (north, east), m/s^2 (velocity_i_gain > 0 only).
        self._vel_int = [0.0, 0.0]

    # ------------------------------------------------------------------ inputs
    def sag_battery(self, drop_pct: float) -> None:
        """Lose `drop_pct` percentage points of battery at once (a cell sagging under load)."""
        self._battery = max(0.0, self._battery - max(0.0, finite_number("drop_pct", drop_pct)))

    @property
    def wind(self) -> tuple[float, float, float]:
        """Wind (air velocity over ground), NED m/s."""
        return self._wind

    @wind.setter
    def wind(self, value: tuple[float, float, float]) -> None:
        if len(value) != 3:
            raise InvalidInputError(f"wind must be (north, east, down) m/s, got {value!r}")
        self._wind = tuple(finite_number("wind", w) for w in value)

    def arm(self) -> None:
        self._armed = True
        if self._on_ground:
            self._control = "idle"

    def disarm(self) -> None:
        """Stop the motors (in the air the vehicle falls: the caller decides whether that is allowed)."""
        self._armed = False
        self._control = "idle"

    def set_velocity_ned(self, vn: float, ve: float, vd: float, yaw_rate: float = 0.0) -> None:
        """Track a NED velocity (m/s) and a yaw rate (rad/s, positive clockwise from above)."""
        self._set_velocity("velocity_ned", (finite_number("vn", vn), finite_number("ve", ve), finite_number("vd", vd)),
                           finite_number("yaw_rate", yaw_rate))

    def set_velocity_body(self, vx: float, vy: float, vz: float, yaw_rate: float = 0.0) -> None:
        """Track a velocity in the body-yaw frame (forward, right, down), re-rotated as the vehicle turns."""
        self._set_velocity("velocity_body", (finite_number("vx", vx), finite_number("vy", vy), finite_number("vz", vz)),
                           finite_number("yaw_rate", yaw_rate))

    def _set_velocity(self, kind: str, target: tuple[float, float, float], yaw_rate: float) -> None:
        """Velocity control: the vertical target and the yaw rate act at once, the horizontal target after
        `response_delay_s` (queued with its frame, so a body target is rotated by the yaw when it acts)."""
        delay = self.params.response_delay_s
        if delay > 0.0:
            if self._control not in ("velocity_ned", "velocity_body"):
                # entering velocity control: until the first setpoint acts, keep the current velocity
                self._pending_h.clear()
                self._acting_h = ("velocity_ned", self._vel[0], self._vel[1])
            entry = (kind, target[0], target[1])
            last = self._pending_h[-1][1] if self._pending_h else self._acting_h
            if entry != last:
                self._pending_h.append((self._t + delay, entry))
        self._target_v = target
        self._target_yaw_rate = yaw_rate
        self._target_yaw = None
        self._control = kind

    def set_position_target(
        self, north: float, east: float, down: float, yaw: float | None = None
    ) -> None:
        """Fly to a NED position (m) and optionally turn to a heading (rad)."""
        self._target_pos = (finite_number("north", north), finite_number("east", east), finite_number("down", down))
        self._target_yaw = None if yaw is None else _wrap(finite_number("yaw", yaw))
        self._target_yaw_rate = 0.0
        self._control = "position"

    def takeoff(self, altitude_m: float) -> None:
        """Climb vertically to `altitude_m` above home's ground, then hold there."""
        alt = finite_number("altitude_m", altitude_m)
        if alt <= 0:
            raise InvalidInputError(f"take-off altitude must be positive, got {alt} m")
        if not self._armed:
            raise InvalidInputError("cannot take off disarmed: arm first")
        self._target_pos = (self._pos[0], self._pos[1], self.home[2] - alt)
        self._target_yaw = None
        self._target_yaw_rate = 0.0
        self._control = "takeoff"

    def land(self) -> None:
        """Descend at the landing speed where the vehicle is."""
        self._target_yaw_rate = 0.0
        self._target_yaw = None
        self._control = "land"

    def hold(self) -> None:
        """Stop and hold the current position (brake)."""
        if self._on_ground and self._control in ("idle", "land"):
            return
        self._target_pos = (self._pos[0], self._pos[1], min(self._pos[2], self.home[2]))
        self._target_yaw = None
        self._target_yaw_rate = 0.0
        self._control = "hold"

    # ------------------------------------------------------------------ outputs
    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> VehicleState:
        vd = self._vel[2]
        return VehicleState(
            t=self._t,
            position=tuple(self._pos),
            velocity=tuple(self._vel),
            yaw=self._yaw,
            yaw_rate=self._yaw_rate,
            roll=self._roll,
            pitch=self._pitch,
            armed=self._armed,
            on_ground=self._on_ground,
            landed=self._on_ground and abs(vd) < self.params.landed_speed,
            battery_pct=self._battery,
            control=self._control,
            ground_d=self.home[2],
            touchdown_speed=self._touchdown_speed,
        )

    # ------------------------------------------------------------------ integration
    def step(self, dt: float) -> VehicleState:
        """Advance the model by dt seconds (integrated in fixed substeps) and return the new state."""
        dt = finite_number("dt", dt)
        if dt < 0:
            raise InvalidInputError(f"dt must not be negative, got {dt}")
        remaining = dt
        while remaining > 1e-12:
            h = min(_SUBSTEP, remaining)
            self._substep(h)
            remaining -= h
        return self.state

    def _targets(self) -> tuple[float, float, float, float]:
        """Velocity target NED (m/s) and yaw-rate target (rad/s) from the active control."""
        p = self.params
        c = self._control
        if c in ("velocity_ned", "velocity_body"):
            kind, x, y = (c, self._target_v[0], self._target_v[1]) if p.response_delay_s <= 0.0 else self._acting()
            vd = self._target_v[2]
            if kind == "velocity_ned":
                return x, y, vd, self._target_yaw_rate
            cy, sy = math.cos(self._yaw), math.sin(self._yaw)
            return cy * x - sy * y, sy * x + cy * y, vd, self._target_yaw_rate
        if c in ("position", "hold", "takeoff"):
            err = [self._target_pos[i] - self._pos[i] for i in range(3)]
            vn, ve = p.position_gain * err[0], p.position_gain * err[1]
            hs = math.hypot(vn, ve)
            limit = p.position_speed
            if hs > limit:
                vn, ve = vn * limit / hs, ve * limit / hs
            vd = p.position_gain * err[2]
            if c == "takeoff":
                vd = max(-p.takeoff_speed, min(p.takeoff_speed, vd * 2.0))
                if abs(err[2]) < 0.05:
                    self._control = "hold"
            yr = 0.0
            if self._target_yaw is not None:
                yr = max(-p.max_yaw_rate, min(p.max_yaw_rate, 2.0 * _wrap(self._target_yaw - self._yaw)))
            return vn, ve, vd, yr
        if c == "land":
            return 0.0, 0.0, p.land_speed, 0.0
        return 0.0, 0.0, 0.0, 0.0

    def _acting(self) -> tuple[str, float, float]:
        """The horizontal velocity target acting now: the newest queued one at least response_delay_s old."""
        q = self._pending_h
        while q and q[0][0] <= self._t + 1e-9:
            self._acting_h = q.popleft()[1]
        return self._acting_h

    def _substep(self, h: float) -> None:
        p = self.params
        vel = self._vel
        if not self._armed:
            self._yaw_rate = 0.0
            self._roll = self._pitch = 0.0
            self._vel_int = [0.0, 0.0]
            if self._on_ground:
                self._vel = [0.0, 0.0, 0.0]
            else:  # motors off in the air: ballistic until the ground
                vel[2] += GRAVITY * h
                self._integrate(h)
            self._t += h
            return

        vn_t, ve_t, vd_t, yr_t = self._targets()
        # Speed limits on the target (the autopilot clamps what it is asked).
        hs = math.hypot(vn_t, ve_t)
        if hs > p.max_speed_h:
            vn_t, ve_t = vn_t * p.max_speed_h / hs, ve_t * p.max_speed_h / hs
        vd_t = max(-p.max_climb, min(p.max_descent, vd_t))
        yr_t = max(-p.max_yaw_rate, min(p.max_yaw_rate, yr_t))

        if self._on_ground and vd_t >= 0.0:
            # Sitting on the ground, not asked to climb: no horizontal sliding, no turning.
            self._vel = [0.0, 0.0, 0.0]
            self._yaw_rate = 0.0
            self._roll = self._pitch = 0.0
            self._vel_int = [0.0, 0.0]  # PX4 resets its velocity integrator on the ground
            if self._control == "land":
                self._control = "idle"
            self._battery = max(0.0, self._battery - p.idle_drain_pct_s * h)
            self._t += h
            return

        # Horizontal: the velocity loop's commanded acceleration, bounded by max accel and by tilt.
        an, ae = self._horizontal_accel(vn_t - vel[0], ve_t - vel[1], h)
        # Wind pushes the airframe; the velocity loop rejects only part of it.
        an_w = p.wind_coupling * self._wind[0]
        ae_w = p.wind_coupling * self._wind[1]
        ad = (vd_t - vel[2]) / p.climb_tau_s
        ad = max(-p.max_accel_v, min(p.max_accel_v, ad)) + p.wind_coupling * self._wind[2]

        # Lean needed for the commanded horizontal acceleration, in the body-yaw frame (FRD).
        cy, sy = math.cos(self._yaw), math.sin(self._yaw)
        a_fwd, a_right = cy * an + sy * ae, -sy * an + cy * ae
        self._pitch = -math.atan2(a_fwd, GRAVITY)
        self._roll = math.atan2(a_right, GRAVITY)

        vel[0] += (an - p.drag_per_s * vel[0] + an_w) * h
        vel[1] += (ae - p.drag_per_s * vel[1] + ae_w) * h
        vel[2] += ad * h
        self._yaw_rate += (yr_t - self._yaw_rate) * min(1.0, h / p.yaw_rate_tau_s)
        self._yaw = _wrap(self._yaw + self._yaw_rate * h)
        speed = math.sqrt(vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2)
        drain = p.hover_drain_pct_s + p.speed_drain_pct_s_per_mps * speed
        self._battery = max(0.0, self._battery - drain * h)
        self._integrate(h)
        self._t += h

    def _horizontal_accel(self, en: float, ee: float, h: float) -> tuple[float, float]:
        """Commanded horizontal acceleration (NED, m/s^2) for the velocity error (en, ee) m/s.

        Plain lag: e / tau. PID loop (VehicleParams doc): a = P e + I int(e) - D dv/dt with dv/dt = a - drag v,
        so a (1 + D) = P e + I int(e) + D drag v. The integral stops while the limit holds (anti-windup)."""
        p = self.params
        a_lim = min(p.max_accel_h, GRAVITY * math.tan(p.max_tilt_rad))
        k = 1.0 / p.velocity_tau_s
        an, ae = k * en, k * ee
        if p.velocity_i_gain > 0.0 or p.velocity_d_gain > 0.0:
            vi, vel, d = self._vel_int, self._vel, p.velocity_d_gain
            an = (an + vi[0] + d * p.drag_per_s * vel[0]) / (1.0 + d)
            ae = (ae + vi[1] + d * p.drag_per_s * vel[1]) / (1.0 + d)
        amag = math.hypot(an, ae)
        if amag > a_lim:
            an, ae = an * a_lim / amag, ae * a_lim / amag
        elif p.velocity_i_gain > 0.0:
            self._vel_int[0] += p.velocity_i_gain * en * h
            self._vel_int[1] += p.velocity_i_gain * ee * h
        return an, ae

    def _integrate(self, h: float) -> None:
        vel = self._vel
        for i in range(3):
            self._pos[i] += vel[i] * h
        ground = self.home[2]
        if self._pos[2] >= ground:
            if not self._on_ground:
                self._touchdown_speed = max(0.0, vel[2])
            self._pos[2] = ground
            self._on_ground = True
            if vel[2] > 0:
                vel[2] = 0.0
            vel[0] = vel[1] = 0.0
        elif self._pos[2] < ground - 0.01:
            self._on_ground = False


def with_params(params: VehicleParams, **changes: float) -> VehicleParams:
    """A copy of `params` with some fields changed (validated)."""
    return replace(params, **changes)
