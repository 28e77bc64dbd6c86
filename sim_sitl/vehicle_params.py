"""The simulated vehicle's parameters, as a ground station sees them (MAVLink parameter protocol).

Only parameters whose effect the vehicle implements, or that state a fact about it, are listed: names,
units and meanings are ArduCopter's (ArduPilot's parameter documentation; 4.7 names, as on the ArduCopter
SITL build in the test material: `MAV_SYSID` and `MAV_GCS_SYSID` were `SYSID_THISMAV` and `SYSID_MYGCS` up
to 4.6) and PX4's (v1.16 parameter reference) for the PX4 flavour. A value is the vehicle attribute
`attr` times `scale` (ArduCopter keeps speeds in cm/s, `RTL_ALT` in cm; the vehicle in m/s and m).

Where the real firmware stores any value it is sent, this vehicle refuses a value outside the documented
range (the PARAM_VALUE echo then carries the unchanged value, with a STATUSTEXT saying why), so a typo
cannot make it unflyable.
"""
from __future__ import annotations

from dataclasses import dataclass

from sim_sitl.vehicle_modes import mavlink

__all__ = ["VehicleParam", "ARDUCOPTER_PARAMS", "PX4_PARAMS", "params_for", "FS_GCS_ACTIONS"]

_REAL32, _INT8, _INT16, _INT32 = (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT8,
                                  mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_INT32)
#: FS_GCS_ENABLE values the vehicle implements -> the mode its GCS failsafe switches to (ArduCopter:
#: 0 disabled, 1 RTL, 5 Land; 3, 4, 6 and 7 need SmartRTL, missions or Brake-then-Land, not simulated).
FS_GCS_ACTIONS = {1: "RTL", 5: "LAND"}


@dataclass(frozen=True)
class VehicleParam:
    """One parameter: its MAVLink name and type, where its value lives, its range and meaning."""

    name: str
    param_type: int
    #: Attribute of `MavlinkVehicle` holding the value (in SI units).
    attr: str
    lo: float
    hi: float
    units: str
    doc: str
    #: Parameter value = attribute value * scale.
    scale: float = 1.0
    read_only: bool = False
    #: When set, the only values accepted (an enumeration).
    choices: tuple[int, ...] | None = None

    @property
    def is_integer(self) -> bool:
        return self.param_type != _REAL32


#: ArduCopter flavour (defaults follow the vehicle's constructor, not copter.parm: FS_GCS_ENABLE is 5 because
#: the vehicle's GCS failsafe is on by default, where ArduCopter ships it off).
ARDUCOPTER_PARAMS: tuple[VehicleParam, ...] = (
    VehicleParam("MAV_SYSID", _INT16, "system_id", 1, 255, "",
                 "MAVLink system id of this vehicle (read-only here: the firmware applies it after a reboot)",
                 read_only=True),
    VehicleParam("MAV_GCS_SYSID", _INT16, "gcs_sysid", 1, 255, "",
                 "system id of the ground station whose heartbeat feeds the GCS failsafe"),
    VehicleParam("ARMING_CHECK", _INT32, "arming_check", 0, 1, "",
                 "arming checks: 1 = all (always, read-only here: the vehicle refuses to arm without a position "
                 "estimate or outside GUIDED/LOITER)", read_only=True),
    VehicleParam("GUID_TIMEOUT", _REAL32, "guided_timeout", 0.1, 5.0, "s",
                 "GUIDED: a velocity target older than this is dropped and the vehicle stops"),
    VehicleParam("FS_GCS_ENABLE", _INT8, "fs_gcs_code", 0, 5, "",
                 "GCS failsafe action when the ground station's heartbeat stops: 0 off, 1 RTL, 5 Land",
                 choices=(0, *FS_GCS_ACTIONS)),
    VehicleParam("FS_GCS_TIMEOUT", _REAL32, "gcs_timeout", 2.0, 120.0, "s",
                 "seconds without a ground-station heartbeat before the GCS failsafe acts"),
    VehicleParam("SIM_BATT_VOLTAGE", _REAL32, "sim_batt_voltage", 0.0, 100.0, "V",
                 "simulated battery's fully charged voltage (SYS_STATUS and BATTERY_STATUS scale with it)"),
    VehicleParam("LAND_SPEED", _INT16, "land_speed_mps", 30, 200, "cm/s",
                 "descent speed of the final stage of landing (LAND and RTL)", scale=100.0),
    VehicleParam("WPNAV_SPEED", _REAL32, "position_speed_mps", 10, 2000, "cm/s",
                 "horizontal speed towards position targets (GUIDED position, RTL)", scale=100.0),
    VehicleParam("RTL_ALT", _INT32, "rtl_alt_m", 30, 300000, "cm",
                 "altitude RTL climbs to before it returns", scale=100.0),
    VehicleParam("DISARM_DELAY", _INT8, "disarm_delay", 0, 127, "s",
                 "auto-disarm after this long armed on the ground (0: never)"),
)

#: PX4 flavour (PX4 v1.16 names; PX4 sends INT32 parameters bytewise, the vehicle does too).
PX4_PARAMS: tuple[VehicleParam, ...] = (
    VehicleParam("MAV_SYS_ID", _INT32, "system_id", 1, 250, "", "MAVLink system id (read-only here)",
                 read_only=True),
    VehicleParam("COM_OF_LOSS_T", _REAL32, "offboard_loss_timeout", 0.0, 60.0, "s",
                 "time without offboard setpoints before the offboard-loss failsafe"),
    VehicleParam("MIS_TAKEOFF_ALT", _REAL32, "px4_takeoff_alt_m", 0.0, 80.0, "m",
                 "take-off altitude when NAV_TAKEOFF gives none"),
    VehicleParam("MPC_LAND_SPEED", _REAL32, "land_speed_mps", 0.6, 10.0, "m/s", "landing descent speed"),
    VehicleParam("COM_DISARM_PRFLT", _REAL32, "disarm_delay", 0.0, 20.0, "s",
                 "auto-disarm after this long armed without taking off (0: never)"),
)


def params_for(autopilot: str) -> tuple[VehicleParam, ...]:
    """The parameter table of a flavour ("ardupilot" or "px4")."""
    return PX4_PARAMS if autopilot == "px4" else ARDUCOPTER_PARAMS
