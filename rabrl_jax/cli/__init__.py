"""The ``rabrl`` command line.

Each subcommand lives in its own module under :mod:`rabrl_jax.cli.commands` with
``add_parser(subparsers)`` (registering its arguments, and ``set_defaults(run=...)``) and a
``run(args) -> int``. Errors a user can fix (bad files, bad parameters) print one line and exit
with status 2; they never show a traceback.

Ctrl-C (SIGINT) prints ``rabrl: interrupted`` and exits with status 130, whatever the command
is doing: when ``rabrl`` runs as a process (``main()`` without ``argv``) it ends with
``os._exit(130)`` once the command has unwound (work already finished, such as a sweep's
stored chunks, is on disk by then), so that JAX's threads are never torn down by interpreter
finalisation; and a watchdog thread ends it the same way when the command has not unwound
:data:`INTERRUPT_GRACE_S` seconds after the signal (a long XLA call in the main thread) or at a
second Ctrl-C.

SIGTERM (``kill PID``, a job scheduler's stop) is handled as Ctrl-C is, with ``rabrl: terminated``
and status 143 (128 + SIGTERM): the command unwinds (a sweep with ``--store`` says where its
finished chunks are) instead of dying by the signal with no word.

A ``rabrl`` that starts with SIGINT ignored (``rabrl ... &`` in a shell script: a
non-interactive shell starts its background jobs so) keeps ignoring it, as Python itself and
Unix tools do: the Ctrl-C meant for the script's foreground job does not end it.
"""

from __future__ import annotations

import importlib
import os
import select
import signal
import sys
import threading
import warnings
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rabrl_jax.cli.args import Parser

COMMANDS = (
    "demo",
    "example",
    "show",
    "fit",
    "plan",
    "query",
    "ask",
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
    from rabrl_jax.cli.args import Parser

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
        importlib.import_module(f"rabrl_jax.cli.commands.{name}").add_parser(sub)
    return parser


INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT), as shells report it."""

BROKEN_PIPE = 141
"""Exit status when the reader of the output went away (128 + SIGPIPE, as ``head`` leaves a
pipe's writer), without a message."""

TERMINATED = 143
"""Exit status after SIGTERM (128 + SIGTERM), as shells report it."""

_STOP = {"status": INTERRUPTED, "message": "rabrl: interrupted\n"}
"""What :func:`_exit_interrupted` says and returns: Ctrl-C's, or SIGTERM's once one came."""

INTERRUPT_GRACE_S = 5.0
"""Seconds the command has, after Ctrl-C, to unwind before the watchdog ends the process."""

_interrupt_lock = threading.Lock()


def _exit_interrupted() -> None:
    """Print ``rabrl: interrupted``, flush, and end the process with status 130 at once
    (``os._exit``: no interpreter finalisation, which can crash with JAX threads running)."""
    with _interrupt_lock:  # one message, from whichever thread gets here first
        for stream, text in ((sys.stdout, None), (sys.stderr, _STOP["message"])):
            try:
                if text:
                    stream.write(text)
                stream.flush()
            except (OSError, ValueError):  # a closed pipe: nothing more to say
                pass
        os._exit(_STOP["status"])


def _mark_terminated() -> None:
    """From now on :func:`_exit_interrupted` says SIGTERM's message and status."""
    _STOP.update(status=TERMINATED, message="rabrl: terminated\n")


def _terminated(signum, frame) -> None:
    """SIGTERM's handler once JAX is loaded: unwind as Ctrl-C does, then end with 143."""
    _mark_terminated()
    raise KeyboardInterrupt


def _terminated_now(signum, frame) -> None:
    """SIGTERM's handler until JAX is loaded (as SIGINT's then: nothing is finished yet)."""
    _mark_terminated()
    _exit_interrupted()


def _ignore(sig) -> None:
    """Ignore ``sig`` from now on. A ``sig`` that comes while its handler is being changed is
    pending, and CPython then refuses the change ("OSError: Signal 2 ignored due to race
    condition"): the signal won the race, and the command ends as it would have."""
    try:
        signal.signal(sig, signal.SIG_IGN)
    except OSError:
        if sig == signal.SIGTERM:
            _mark_terminated()
        _exit_interrupted()


def _is_stop(data: bytes) -> bool:
    return signal.SIGINT in data or signal.SIGTERM in data


def _watch_interrupts() -> None:
    """Start the watchdog: SIGINT's C handler writes to a pipe (``signal.set_wakeup_fd``), so
    the thread hears Ctrl-C even while the main thread is inside a long C call; it gives the
    command :data:`INTERRUPT_GRACE_S` seconds (or until a second Ctrl-C) to unwind."""
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)
    try:
        signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
    except ValueError:  # not the main thread: no watchdog
        os.close(read_end)
        os.close(write_end)
        return

    def watch() -> None:
        while not _is_stop(os.read(read_end, 64)):
            pass
        while True:
            ready, _, _ = select.select([read_end], [], [], INTERRUPT_GRACE_S)
            if not ready or _is_stop(os.read(read_end, 64)):
                _exit_interrupted()

    threading.Thread(target=watch, name="rabrl-interrupt-watchdog", daemon=True).start()


def main(argv=None) -> int:
    """Run ``rabrl`` with ``argv``; returns the exit status.

    Without ``argv`` (``rabrl`` and ``python -m rabrl_jax.cli``: the process is this command)
    the arguments are ``sys.argv[1:]``, Ctrl-C ends the process with status 130 (module
    docstring), and the process ends with the command's status through ``os._exit`` once its
    output is flushed (it does not return); with ``argv`` (a call from Python) an interrupt
    returns 130.
    """
    if argv is not None:
        try:
            return _run(list(argv))
        except KeyboardInterrupt:
            print("rabrl: interrupted", file=sys.stderr)
            return INTERRUPTED
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # inherited: keep it (module doc)
        _exit_now(_run(sys.argv[1:]))
    _watch_interrupts()
    sys.unraisablehook = _unraisable
    # until JAX is imported, a Ctrl-C ends the process at once: a KeyboardInterrupt raised
    # inside jaxlib's extension modules while they load aborts the process (SIGABRT, SIGSEGV)
    # instead of unwinding, and nothing is finished yet that could be lost
    signal.signal(signal.SIGINT, lambda signum, frame: _exit_interrupted())
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN:
        signal.signal(signal.SIGTERM, _terminated_now)
    try:
        status = _run(sys.argv[1:], process=True)
        # finished: a Ctrl-C from here on is ignored, so that it cannot interrupt the flush
        # and exit below (where a KeyboardInterrupt would be a traceback and a death by signal)
        _ignore(signal.SIGINT)
        if signal.getsignal(signal.SIGTERM) is _terminated:
            _ignore(signal.SIGTERM)
    except KeyboardInterrupt:  # in the command, or while its modules are imported
        _exit_interrupted()
    _exit_now(status)


def _unraisable(unraisable) -> None:
    """``sys.unraisablehook`` of a ``rabrl`` process: a Ctrl-C that lands in code whose
    exceptions Python swallows (a ``gc`` callback such as JAX's, a ``__del__``) would print an
    "Exception ignored" traceback and be lost; it ends the process as any Ctrl-C does."""
    if issubclass(unraisable.exc_type, KeyboardInterrupt):
        _exit_interrupted()
    sys.__unraisablehook__(unraisable)


def _exit_now(status: int) -> None:
    """End the process with ``status`` once its output is flushed, without interpreter
    finalisation: finalisation restores SIGINT's default action before JAX's threads are torn
    down, so a Ctrl-C in that last second would kill the process by the signal (status -2, no
    message) instead of 130; and skipping it also saves that second."""
    with _interrupt_lock:  # not while the watchdog is writing its message
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(status)


def _run(argv: list[str], process: bool = False) -> int:
    """Parse ``argv`` and run the command (``KeyboardInterrupt`` goes to the caller); with
    ``process``, Ctrl-C raises ``KeyboardInterrupt`` again once JAX is imported (:func:`main`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    from rabrl_jax.engine.compile_cache import enable_compilation_cache

    enable_compilation_cache()  # on by default for commands; RABRL_JAX_CACHE=off turns it off
    if process:  # JAX is loaded (compile_cache imports it): the command can unwind from here
        signal.signal(signal.SIGINT, signal.default_int_handler)
        if signal.getsignal(signal.SIGTERM) is _terminated_now:
            signal.signal(signal.SIGTERM, _terminated)

    def one_line(message, category, filename, lineno, file=None, line=None):
        # a warning for the user is one line naming the command, not a source location
        print(f"rabrl {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = one_line
            return int(args.run(args) or 0)
    except BrokenPipeError:  # 'rabrl show village | head -1': the reader has gone; say nothing
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error
        except (OSError, ValueError, AttributeError):  # a stdout without a descriptor
            pass
        return BROKEN_PIPE
    except (ValueError, TypeError, FileNotFoundError, KeyError, OSError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"rabrl {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
