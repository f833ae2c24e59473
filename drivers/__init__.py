"""Robot links behind one Driver contract; see :mod:`drivers.base`."""

from drivers.base import Camera, Driver, DriverURL, Frame, Sensors, check_wheel, open_driver
from robotctl.errors import (
    DriverDisconnected,
    DriverError,
    DriverNotFound,
    DriverProtocolError,
    DriverTimeout,
)

__all__ = [
    "Camera", "Driver", "DriverURL", "Frame", "Sensors", "check_wheel", "open_driver",
    "DriverError", "DriverNotFound", "DriverTimeout", "DriverProtocolError", "DriverDisconnected",
]
