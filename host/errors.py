"""The host side's exception hierarchy: every error the library raises is a FlexjointError."""
from __future__ import annotations


class FlexjointError(Exception):
    """Base of every error raised by host/ (library code raises, only the CLI exits)."""


class ConfigError(FlexjointError, ValueError):
    """A parameter file or command-line value is invalid; the message names the field and range."""


class SimulationError(FlexjointError, RuntimeError):
    """A simulation produced a non-finite or otherwise invalid state."""


class BusError(FlexjointError, RuntimeError):
    """No CAN bus could be had, or a bus operation failed."""


class RigError(FlexjointError, RuntimeError):
    """A HIL run failed (a process died, a heartbeat was lost, a deadline was missed)."""


class RealtimeBudgetExceeded(RigError):
    """A paced run was late beyond its budget: it completed, but it is not a result."""


class LoopAborted(FlexjointError, RuntimeError):
    """A closed-loop run stopped before its end (a driver lost, a process gone); `partial` is the
    run until then (host.loop.closed_loop.RunResult), filled in by the loop."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.partial = None


class IdentificationError(FlexjointError, ValueError):
    """An identification cannot go on: a log or experiment description that does not hold what it
    must (a missing frame, a gap in the samples, a segment without motion), or a fit that failed."""


class PilError(FlexjointError, RuntimeError):
    """A processor-in-the-loop run could not be made (no emulator, no image, the image failed,
    its answer has the wrong shape). A difference of outputs is a result, not this error."""


class CommissionRefused(FlexjointError, RuntimeError):
    """A commissioning stopped before it wrote anything to a drive's storage (a drive in FAULT, a
    robustness verification that failed); `reasons` has one line each, the report says the rest."""

    def __init__(self, message: str, reasons: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.reasons = reasons


class CommissionFailed(FlexjointError, RuntimeError):
    """A commissioning failed after it had written to a drive's storage (a drive lost while
    storing, a validation outside its prediction); `stored` names the nodes that hold the new
    block, `reasons` has one line each."""

    def __init__(self, message: str, reasons: tuple[str, ...] = (), stored: tuple[int, ...] = ()) -> None:
        super().__init__(message)
        self.reasons = reasons
        self.stored = stored
