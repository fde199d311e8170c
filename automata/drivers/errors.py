"""What can go wrong with a device, and whose fault it was.

The drivers catch these (and only these, plus OSError from the link) in their reconnect
loops: a lost device is reported and retried, never raised out of the driver's task.
"""

from __future__ import annotations


class DriverError(Exception):
    """Base of every error a driver raises about its device."""


class DeviceNotFound(DriverError, FileNotFoundError):
    """The port, socket or device node is not there (unplugged, wrong path, sensor off)."""


class LinkLost(DriverError, ConnectionError):
    """The link was up and went away: USB unplug (EIO), EOF, a dropped TCP connection."""


class DeviceTimeout(DriverError, TimeoutError):
    """The device stopped answering or streaming within its named timeout."""


class HandshakeError(DriverError):
    """The device answered, but not as configured: wrong model, register read-back mismatch."""
