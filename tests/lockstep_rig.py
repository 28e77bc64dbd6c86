"""Shared by the lockstep MAVLink tests: fly a rig (a SimClock, a link, an idle pump) as a mission loop would."""
from __future__ import annotations

from neo_flight.types import VelocityCommand

#: The lockstep physics / link step of the MAVLink rigs, s.
DT = 0.01


class LockstepFlying:
    """`run` and `wait` for a rig that has `clock`, `link` and `idle(dt)`."""

    def run(self, seconds: float, cmd: VelocityCommand | None = None) -> None:
        """Fly for `seconds`, re-sending `cmd` every 0.1 s as a mission loop would."""
        end = self.clock.now() + seconds
        next_cmd = self.clock.now()
        while self.clock.now() < end:
            if cmd is not None and self.clock.now() >= next_cmd:
                self.link.send_velocity(VelocityCommand(cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate, t=self.clock.now()))
                next_cmd += 0.1
            self.link.service()
            self.idle(DT)

    def wait(self, pred, seconds: float) -> bool:
        return self.link._wait_until(pred, seconds)
