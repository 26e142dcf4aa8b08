"""The project's one error hierarchy.

Every error the driver raises on purpose is a :class:`RoverError`; library exceptions
(``can.CanError``, ``OSError`` from sockets, ...) are wrapped with ``raise ... from`` at the
edge where they happen, so callers only ever catch these. Each class carries the exit code
the commands use for it (docs/getting-started.md, "Exit codes").
"""


class RoverError(Exception):
    """Base class of every error raised by rover-driver on purpose."""

    exit_code = 1


class UsageError(RoverError):
    """A command-line value is invalid (a flag's value out of range, a bad spec)."""

    exit_code = 2


class ConfigError(RoverError):
    """A configuration file, section, key or value is invalid.

    The message names the file, the key, the value and what is allowed.
    """


class OverrideError(ConfigError):
    """An override of the config (a command-line flag such as ``--rate 5``, or ``--set
    KEY=VALUE``) is malformed or makes the config invalid: a usage error, exit 2, like any
    other flag's value out of range (the file alone is valid)."""

    exit_code = 2


class TrajectoryError(ConfigError):
    """A trajectory cannot be built: unknown name, bad parameters or a bad waypoint file."""


class LinkError(RoverError):
    """A transport to the vehicle (CAN, MAVLink) failed or cannot be opened, or the vehicle
    never answered (no heartbeat, no pose)."""

    exit_code = 3


class HostError(RoverError):
    """This machine cannot give what the config asks, and waiting will not change it (the
    kernel has no SocketCAN): exit 1 at once, with the fix, never retried like a vehicle
    that is not there yet (:class:`LinkError`)."""


class MissingExtraError(RoverError):
    """A command needs an optional part of the install (an extra) that is not installed:
    the message names the extra (:mod:`rover_driver.extras`)."""


class RecordingError(RoverError):
    """An MCAP log cannot be written or read."""


class RecordTooLargeError(RecordingError):
    """A record or chunk of a log is larger than the reader's bound (``--max-record-mib``):
    refused before it is read into memory."""
