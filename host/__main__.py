"""flexjoint's command line: `flexjoint --help` (the console script), `python -m host --help`.

Each command's module is loaded only when that command runs (or for the whole `--help`), by name
from COMMANDS, as pip loads its commands: `flexjoint drive scan` starts in well under a second
instead of after the ~4 s of importing the studies, the HIL rig and the sweeps it does not use.
This module imports nothing of host/ but the errors: it is the top of the layer contract, and no
module imports it."""
from __future__ import annotations

import argparse
import importlib
import sys

from host.errors import FlexjointError, RealtimeBudgetExceeded

# command -> the module whose add_parser(sub[, name]) builds its parser (and sets its handler)
COMMANDS: dict[str, tuple[str, bool]] = {
    "figures": ("host.cli_study", True), "run": ("host.cli_study", True), "bench": ("host.cli_study", True),
    "pil": ("host.cli_study", True), "hil": ("host.cli_study", True),
    "identify": ("host.ident.cli", False), "sweep": ("host.sweep.cli", False),
    "drive": ("host.drive.cli", False), "sim": ("host.drive.sim_cli", False),
    "dashboard": ("host.dashboard.cli", False), "commission": ("host.commission.cli", False),
}


def _add(sub, name: str) -> None:
    module, by_name = COMMANDS[name]
    m = importlib.import_module(module)
    if by_name:
        m.add_parser(sub, name)
    else:
        m.add_parser(sub)


def _command_of(argv: list[str]) -> str | None:
    """The command argv names (its first word), or None (no command, or --help): then every
    command's parser is built, for the full help and the list of choices."""
    first = next((a for a in argv if not a.startswith("-")), None)
    return first if first in COMMANDS else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="flexjoint", description=(
        "flexjoint: fixed-point joint-driver firmware for flexible-joint robots, the paper's study "
        "(Ruderman, 'Compensation of Nonlinear Torsion in Flexible Joint Robots') in-process and "
        "hardware-in-the-loop over SocketCAN."),
        epilog="Usually run through make: `make hil` (main job), `make test`, `make figures`, `make bench`, "
               "`make sweep`. Drives on a bus: `flexjoint sim` (a simulated robot), `flexjoint drive --help`. "
               "`flexjoint` is `.venv/bin/python -m host`.")
    sub = ap.add_subparsers(dest="cmd", required=True)

    argv = sys.argv[1:] if argv is None else list(argv)
    only = _command_of(argv)
    for name in COMMANDS:
        if only is None or name == only:
            _add(sub, name)

    args = ap.parse_args(argv)
    try:
        return args.fn(args)
    except RealtimeBudgetExceeded as e:
        # the run completed and wrote its results, but a late paced run is not a result
        print(f"error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if not isinstance(e, _one_line_errors()):
            raise
        # one line: the message names the field and its range; a traceback would bury it
        print(f"error: {str(e).splitlines()[0] if str(e) else type(e).__name__}", file=sys.stderr)
        return 2


def _one_line_errors() -> tuple[type, ...]:
    """FlexjointError, and the firmware's and the plant parameters' own errors if their modules
    were imported (a module not imported raised none of its errors)."""
    out: list[type] = [FlexjointError]
    for module, name in (("host.control.fw", "FirmwareError"), ("sim_plant.params", "ParameterError"),
                         ("host.canbus.errors", "WireError")):
        m = sys.modules.get(module)
        if m is not None:
            out.append(getattr(m, name))
    return tuple(out)


if __name__ == "__main__":
    sys.exit(main())
