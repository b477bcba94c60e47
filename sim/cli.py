"""The `a2g-isac` command: the one place that wires planner, mavlink_bridge and sim.

Each package contributes its subcommands through a ``register(subparsers)`` function.
User mistakes (:class:`planner.errors.A2GError`) print one line on stderr and exit 2: at most
300 characters, control characters and newlines escaped (:func:`planner.errors.one_line`),
whatever a file or an argument contained; a report that one line cannot hold (the pre-flight
gate's list of problems) follows it, one indented line per item (:func:`planner.errors.error_lines`).  A number argument must be finite (``--timeout nan``,
``--speedup 1e309`` are user errors of every command).
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys

from planner.errors import A2GError, error_lines


# modules with a register(subparsers) function, in the order their commands are listed
COMMAND_MODULES = ("planner.cli", "planner.figures.cli", "mavlink_bridge.cli", "sim.cli_commands")


# commands whose process must start fast: only their own module is imported (the vehicle
# processes of `run` would otherwise pay for the planner's solver and plotting imports)
FAST_COMMANDS = {"vehicle": ("sim.cli_commands",), "payload": ("mavlink_bridge.cli",)}


def build_parser(modules=COMMAND_MODULES) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="a2g-isac",
        description="Plan secure communication and sensing missions for two UAVs, upload them over MAVLink, "
                    "fly them on emulated vehicles and verify the result.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in modules:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # that package's commands are not built yet
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(FAST_COMMANDS.get(argv[0], COMMAND_MODULES) if argv else COMMAND_MODULES)
    args = parser.parse_args(argv)
    try:
        _check_finite(args)
        return int(args.func(args) or 0)
    except A2GError as e:
        # user mistakes exit 2; an operation that failed at run time (a vehicle that does not
        # answer, an upload that fails) carries exit_code = 1
        for line in error_lines(args.command, e):  # one line, then a report's details (the gate's problems)
            print(line, file=sys.stderr)
        return int(getattr(e, "exit_code", 2))
    except KeyboardInterrupt:
        print(f"a2g-isac {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (`| head`): stop quietly, as cat does
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 141


def _check_finite(args: argparse.Namespace) -> None:
    """Every float argument (and each number of a triple such as --home) is finite: no command has a use
    for NaN or infinity, and they reach clocks and integer conversions that would fail far from here."""
    for dest, value in vars(args).items():
        parts = value if isinstance(value, tuple) else (value,)
        if any(isinstance(x, float) and not math.isfinite(x) for x in parts):
            raise A2GError(f"--{dest.replace('_', '-')}: got {value}; allowed: finite numbers")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
