"""ArduPilot Rover's boot, as recorded (``../shared/data/ardupilot-rover-skid/``,
``boot_timeline.csv`` and ``boot_statustext.csv``), scaled to a ``boot_time_s``.

Pure: :class:`BootTimeline` answers, for a time since boot, what the autopilot can do and
what it would say. The recording's times (seconds after the client connected):

========  ===============================================================
  0.90    first HEARTBEAT, mode INITIALISING (16), MAV_STATE_CALIBRATING
  2.27    "ArduPilot Ready": the mode falls back to INITIAL_MODE ("Flight mode
          change failed" when GUIDED was asked for before)
  9.77    home set
 19.77    EKF origin set: SET_POSITION_TARGET_LOCAL_NED is used from here on
 42.00    position estimate: LOCAL_POSITION_NED streams, arming is accepted
========  ===============================================================

Arming before that is refused with the recorded reasons ("Arm: System not initialised",
"Arm: AHRS: waiting for home", "Arm: Need Position Estimate", ...). ``boot_time_s`` is the
time of the position estimate; every other time is scaled with it (0: ready at once).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RECORDED_BOOT_TIME_S", "BootTimeline"]

#: the position estimate (first LOCAL_POSITION_NED) in the recording, s after connecting
RECORDED_BOOT_TIME_S = 41.999
_FIRST_HEARTBEAT_S = 0.901
_READY_S = 2.271
_HOME_S = 9.773
_ORIGIN_S = 19.774

#: (from this recorded time on, the STATUSTEXTs a refused arming attempt gets)
_ARM_REFUSALS: tuple[tuple[float, tuple[str, ...]], ...] = (
    (0.0, ("Arm: System not initialised",)),
    (_READY_S, ("Arm: Accels inconsistent", "Arm: AHRS: waiting for home")),
    (_HOME_S, ("Arm: Accels inconsistent", "Arm: Need Position Estimate")),
    (13.7, ("Arm: Gyros inconsistent", "Arm: Need Position Estimate")),
    (23.8, ("Arm: Need Position Estimate",)),
)
#: (recorded time, severity, text) said while booting
_BOOT_TEXTS: tuple[tuple[float, int, str], ...] = (
    (0.033, 6, "Calibrating barometer"),
    (1.646, 6, "Beginning INS calibration. Do not move vehicle"),
    (_READY_S, 6, "ArduPilot Ready"),
    (4.290, 6, "EKF3 IMU0 initialised"),
    (5.971, 6, "AHRS: EKF3 active"),
    (9.592, 6, "GPS 1: detected u-blox"),
    (_HOME_S, 6, "Set HOME to -35.36326 149.1652 at 584.00m"),
    (_ORIGIN_S, 6, "EKF3 IMU0 origin set"),
    (RECORDED_BOOT_TIME_S, 6, "EKF3 IMU0 is using GPS"),
)


@dataclass(frozen=True, slots=True)
class BootTimeline:
    boot_time_s: float

    @property
    def _scale(self) -> float:
        return self.boot_time_s / RECORDED_BOOT_TIME_S

    def at(self, recorded_s: float) -> float:
        """A recorded boot time on this vehicle's clock."""
        return recorded_s * self._scale

    def heartbeating(self, t: float) -> bool:
        return t >= self.at(_FIRST_HEARTBEAT_S)

    def initialised(self, t: float) -> bool:
        """After "ArduPilot Ready" (mode INITIALISING before)."""
        return t >= self.at(_READY_S)

    def has_origin(self, t: float) -> bool:
        return t >= self.at(_ORIGIN_S)

    def has_position(self, t: float) -> bool:
        return t >= self.boot_time_s

    def arming_refusals(self, t: float) -> tuple[str, ...]:
        """The STATUSTEXTs an arming attempt at ``t`` gets; () when arming is possible."""
        if self.has_position(t):
            return ()
        said: tuple[str, ...] = ()
        for since, texts in _ARM_REFUSALS:
            if t >= self.at(since):
                said = texts
        return said

    def texts_between(self, after: float, until: float) -> list[tuple[int, str]]:
        """(severity, text) of what the autopilot says in (after, until]."""
        return [
            (severity, text)
            for recorded, severity, text in _BOOT_TEXTS
            if after < self.at(recorded) <= until
        ]
