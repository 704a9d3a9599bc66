"""Command-line entry point ``flatmpc``: a thin dispatcher over :mod:`flatmpc.commands`.

Each sub-command lives in its own module with ``add_parser(subparsers)`` and
``run(args) -> int``. Errors flatmpc raises on purpose (:class:`FlatMPCError`) are
printed as one line on stderr with exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Sequence

from threadpoolctl import threadpool_limits

from flatmpc.errors import FlatMPCError

__all__ = ["main", "COMMANDS", "LIST_OPTIONS", "join_negative_values"]

#: Sub-command name → module in :mod:`flatmpc.commands`.
COMMANDS = {
    "paper": "paper",
    "trajectory": "trajectory",
    "simulate": "simulate",
    "trim": "trim",
    "sweep": "sweep",
    "codegen": "codegen",
}


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (no usage block), exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("flatmpc")
    except PackageNotFoundError:          # pragma: no cover - running from a source tree
        from flatmpc import __version__

        return __version__


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="flatmpc",
        description="Flat B-spline trajectories and MPC path following for fixed-wing UAVs.")
    p.add_argument("--version", action="version", version=f"flatmpc {_version()}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, mod in COMMANDS.items():
        try:
            m = importlib.import_module(f"flatmpc.commands.{mod}")
        except ModuleNotFoundError as e:
            if e.name != f"flatmpc.commands.{mod}":
                raise
            continue  # command not built in this version
        m.add_parser(sub)
    return p


#: Options whose value is a comma-separated number list that may start with a minus sign.
LIST_OPTIONS = ("--start", "--wind", "--noise")


def join_negative_values(argv: Sequence[str], options: Sequence[str] = LIST_OPTIONS) -> list[str]:
    """``--start -30,-800,150`` → ``--start=-30,-800,150`` for each option in ``options``:
    argparse would take a value that starts with ``-`` (and is not a plain number) for an
    option. For the CLI and the benchmark scripts that take such lists."""
    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a in options:
            nxt = next(it, None)
            if nxt is not None and nxt.startswith("-") and len(nxt) > 1 and (nxt[1].isdigit() or nxt[1] == "."):
                out.append(f"{a}={nxt}")
                continue
            out.append(a)
            if nxt is not None:
                out.append(nxt)
            continue
        out.append(a)
    return out


def _warnings_as_lines(command: str) -> None:
    """Print flatmpc's own warnings as ``flatmpc <command>: warning: ...`` lines (each
    message once), and others as Python prints them."""
    from flatmpc.errors import FlatMPCWarning

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001, ANN202
        if issubclass(category, FlatMPCWarning):
            print(f"flatmpc {command}: warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    warnings.filterwarnings("default", category=FlatMPCWarning)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = _parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else argv))
    if "matplotlib" not in sys.modules:
        # the command line writes its figures to files: Matplotlib's file backend (the
        # library itself leaves the backend to its caller)
        os.environ["MPLBACKEND"] = "Agg"
    try:
        # flatmpc's matrices are small: multi-threaded BLAS only adds contention there
        # (measured 10-100x slower planning on a busy 2-core machine)
        with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
            _warnings_as_lines(args.command)
            return int(args.func(args) or 0)
    except FlatMPCError as e:
        print(f"flatmpc {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flatmpc {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`flatmpc trajectory --json | head`): no traceback, and no
        # second error when Python flushes stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
