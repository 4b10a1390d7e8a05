"""The ``ehd`` command-line tool: thin subcommands that parse, call the package, print.

Each subcommand lives in ``ehd_pipeline/_commands/<name>.py`` with
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``; the
list :data:`SUBCOMMANDS` registers them. Errors of ours (:class:`EhdError`)
end the program with a one-line message and exit status 2; ``--debug``
shows the traceback instead.

Building the parser imports only the subcommand modules, which import the
package's heavy parts (numpy, scipy, h5py, lmfit, matplotlib, pandas) inside
their ``run``; ``ehd --help`` and ``ehd COMMAND --help`` therefore stay fast
(``tests/test_cli.py`` checks which modules the parser build imports).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import EhdError

#: Registered subcommands, each a module of ehd_pipeline._commands.
SUBCOMMANDS = ("info", "convert", "solve", "map", "run", "fit", "report", "summary", "feco")


class _VersionAction(argparse.Action):
    """``--version``: reads the installed version only when asked (importlib.metadata is slow)."""

    def __init__(
        self,
        option_strings,
        dest=argparse.SUPPRESS,
        default=argparse.SUPPRESS,
        help="show the program's version and exit",
    ):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from ._version import __version__

        print(f"ehd_pipeline {__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ehd",
        description="Elastohydrodynamic analysis of SFA and colloid-probe AFM measurements.",
    )
    parser.add_argument("--version", action=_VersionAction)
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in SUBCOMMANDS:
        try:
            mod = importlib.import_module(f"ehd_pipeline._commands.{name}")
        except ModuleNotFoundError as exc:  # a registered module missing from this install
            if exc.name == f"ehd_pipeline._commands.{name}":
                continue
            raise
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        p.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show tracebacks on errors",
        )
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except EhdError as exc:
        if getattr(args, "debug", False):
            raise
        print(f"ehd {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ehd {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
