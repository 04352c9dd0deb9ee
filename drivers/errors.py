"""One exception hierarchy for everything below the runtime.

::

    DriverError                      base of every error raised by ``drivers``
    ├── ConfigError                  a bad setting: names the key and what was wrong
    ├── WorldError                   a bad world file: names the file and the place in it
    ├── TransportError               a device URL that cannot be used
    │   ├── UnknownSchemeError       the URL's scheme is not one we know (lists the known ones)
    │   ├── PortOpenError            the device exists in the URL but does not open
    │   └── LinkLostError            an open link went away (peer closed, cable pulled)
    ├── ProtocolError                bytes that do not make a valid rFLEX message
    ├── HardwareError                the base or a sensor misbehaves (no handshake, stale data)
    └── CameraError                  a camera that does not open or stops delivering frames

Backends translate their own exceptions at the driver boundary
(``raise PortOpenError(...) from exc``), so callers only ever catch these.
"""

from __future__ import annotations


class DriverError(Exception):
    """Base class of every error raised by the ``drivers`` package."""


class ConfigError(DriverError, ValueError):
    """A setting is missing, of the wrong type or out of range."""


class WorldError(DriverError, ValueError):
    """A world file is malformed; the message names the file and the place in it."""


class TransportError(DriverError):
    """A device URL cannot be used."""


class UnknownSchemeError(TransportError):
    """The URL's scheme is not registered."""


class PortOpenError(TransportError):
    """The device named by the URL does not open."""


class LinkLostError(TransportError):
    """An open link went away."""


class ProtocolError(DriverError):
    """Bytes that do not form a valid rFLEX frame or message."""


class HardwareError(DriverError):
    """The base or a sensor misbehaves."""


class CameraError(DriverError):
    """A camera does not open or stops delivering frames."""
