"""What the drive API raises: every error names the node (where there is one) and the reason, and
every wait that ends without its answer says what it waited for. All are FlexjointErrors."""
from __future__ import annotations

from host.errors import BusError, ConfigError, FlexjointError


class DriveError(FlexjointError, RuntimeError):
    """A drive did not do what was asked. `node` is its id (None: the bus as a whole)."""

    def __init__(self, node: int | None, reason: str) -> None:
        super().__init__(f"node {node}: {reason}" if node is not None else reason)
        self.node, self.reason = node, reason


class DriveTimeout(DriveError, TimeoutError):
    """No answer within the timeout; the message names what was awaited."""


class NoDrive(DriveTimeout):
    """No HEARTBEAT from this node id: no drive there (or it is silent)."""


class DriveRefused(DriveError):
    """The drive answered with an error status (PARAM_RESPONSE) or refused a transition."""

    def __init__(self, node: int | None, reason: str, status: str | None = None) -> None:
        super().__init__(node, reason)
        self.status = status


class DriveFaulted(DriveError):
    """The drive is in FAULT: `code` and `name` are its error (jfw_err_t), `emcy` its last EMCY seen."""

    def __init__(self, node: int, code: int, name: str, emcy=None) -> None:
        last = "" if emcy is None else f"; last EMCY {emcy}"
        super().__init__(node, f"in FAULT, error {code} {name}{last}")
        self.code, self.name, self.emcy = code, name, emcy


class ParameterError(ConfigError):
    """A parameter name, value or file the API refuses before anything is sent: an unknown name, a
    value of the wrong type or outside its range (the message names the allowed range and unit)."""


class BusOpenError(BusError):
    """The bus could not be opened: the interface or channel does not exist, or python-can refused."""
