"""The ``rabrl`` command line.

Each subcommand lives in its own module under :mod:`rabrl_jax.cli.commands` with
``add_parser(subparsers)`` (registering its arguments, and ``set_defaults(run=...)``) and a
``run(args) -> int``. Errors a user can fix (bad files, bad parameters) print one line and exit
with status 2; they never show a traceback.
"""

from __future__ import annotations

import importlib
import sys
import warnings

from rabrl_jax.cli.args import Parser

COMMANDS = (
    "demo",
    "example",
    "fit",
    "plan",
    "query",
    "check",
    "sweep",
    "perception_sim",
    "pipeline",
    "beyond",
)


def build_parser() -> Parser:
    """The ``rabrl`` parser with every command's sub-parser (a :class:`~rabrl_jax.cli.args.Parser`,
    so that commands can accept negative number lists)."""
    from rabrl_jax import __version__

    parser = Parser(
        prog="rabrl",
        description="Risk-averse Bayesian reward learning for terrain-aware navigation.",
        epilog="Run 'rabrl COMMAND --help' for the options of a command.",
    )
    parser.add_argument(
        "--version", action="version", version=f"rabrl {__version__}", help="print the version"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"rabrl_jax.cli.commands.{name}")
        except ModuleNotFoundError as e:  # a command whose module is not there yet
            if e.name != f"rabrl_jax.cli.commands.{name}":
                raise
            continue
        mod.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Run ``rabrl`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    from rabrl_jax.engine.compile_cache import enable_compilation_cache

    enable_compilation_cache()  # on by default for commands; RABRL_JAX_CACHE=off turns it off

    def one_line(message, category, filename, lineno, file=None, line=None):
        # a warning for the user is one line naming the command, not a source location
        print(f"rabrl {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = one_line
            return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("rabrl: interrupted", file=sys.stderr)
        return 130
    except (ValueError, TypeError, FileNotFoundError, KeyError, OSError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"rabrl {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
