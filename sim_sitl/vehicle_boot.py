"""The firmware-like boot of the simulated vehicle (`MavlinkVehicle(firmware_boot=True)`).

As real ArduCopter SITL does (../shared/sitl/README.md of the test material, and measured here with
`neo-flight sitl compare`): the mode is STABILIZE at boot and is set to STABILIZE again when the boot
completes (`boot_end_s`), so a GUIDED asked for too early is lost; no position (LOCAL_POSITION_NED,
GLOBAL_POSITION_INT) is sent until the EKF has an origin (`time_to_ready`, 41.6 s on the firmware at
speedup 1); arming is refused until then with PreArm STATUSTEXT. Off by default, so lockstep tests
stay fast.
"""
from __future__ import annotations

__all__ = ["FirmwareBoot", "FIRMWARE_TIME_TO_READY_S"]

#: Seconds from boot to the first position and to armable on real ArduCopter SITL (speedup 1, measured).
FIRMWARE_TIME_TO_READY_S = 42.0


class FirmwareBoot:
    """Boot behaviour of `MavlinkVehicle` (its state lives on the vehicle)."""

    def _booting(self) -> bool:
        """Still initialising: the firmware takes mode changes without its position checks (then resets)."""
        return self.firmware_boot and self.autopilot == "ardupilot" and self._t < self.boot_end_s

    def _position_known(self) -> bool:
        return self.ready or not self.firmware_boot

    def _boot_step(self) -> None:
        if not self.firmware_boot or self._boot_reset_done or self._t < self.boot_end_s:
            return
        self._boot_reset_done = True
        if self.autopilot == "ardupilot" and self.mode != "STABILIZE":
            self._enter_mode("STABILIZE", reason="boot complete")
