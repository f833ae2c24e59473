"""The exception tree shared by every layer.

This module is a leaf: it imports nothing from the project, so ``drivers`` and ``sim_backend``
may use it without depending on the controller.

::

    RobotctlError
    ├── ConfigError(ValueError)          malformed configuration or command-line value
    ├── CalibrationError(ValueError)     unusable colour samples or classifier file
    ├── CheckpointError                  missing or corrupt learner checkpoint
    ├── StoreError                       run.db unreadable, of another schema, or failing to write
    ├── ControlError                     the daemon's control socket cannot be served or reached
    ├── DivergedError(ArithmeticError)   a learner's weights became NaN or infinite
    ├── MissingExtra(ImportError)        an optional dependency is not installed (exit 2)
    └── DriverError                      anything on a robot link
        ├── DriverNotFound(LookupError)  bus, service, node or device missing
        ├── DriverTimeout(TimeoutError)  no (valid) reply in time
        ├── DriverProtocolError          a reply that does not parse
        └── DriverDisconnected           the link went away while in use
"""


class RobotctlError(Exception):
    """Root of every error robotctl raises on purpose."""


class ConfigError(RobotctlError, ValueError):
    """A configuration file, URL or option value is malformed; the message names where."""


class CalibrationError(RobotctlError, ValueError):
    """Colour samples or a saved classifier cannot be used."""


class ControlError(RobotctlError):
    """The daemon's control socket cannot be served or reached; the message names the path."""


class DivergedError(RobotctlError, ArithmeticError):
    """A learner's weights became NaN or infinite (too large a learning rate, usually)."""


class MissingExtra(RobotctlError, ImportError):
    """An optional dependency is not installed; the message says which extra to install."""


class CheckpointError(RobotctlError):
    """A learner checkpoint is missing, corrupt or of another kind."""


class StoreError(RobotctlError):
    """A run store cannot be opened, read or written; the message names the file."""


class DriverError(RobotctlError):
    """A robot link failed; the message names the link and what happened."""


class DriverNotFound(DriverError, LookupError):
    """The bus, service, node or device to open does not exist."""


class DriverTimeout(DriverError, TimeoutError):
    """The robot did not answer (validly) in time."""


class DriverProtocolError(DriverError):
    """The robot answered something that does not parse."""


class DriverDisconnected(DriverError):
    """The link was lost while in use (unplugged device, medulla gone)."""
