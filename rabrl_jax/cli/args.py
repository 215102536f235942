"""Argument parsing shared by the ``rabrl`` commands: one parser for number lists and ranges.

``--values -2,-1,0,1`` or ``--betas -1:1:5`` start with ``-``, so plain :mod:`argparse` takes
them for options. :class:`Parser` (the parser of ``rabrl`` and, through ``add_subparsers``, of
every command) reads a value that looks like a number list as the value of the option before
it, for the commands that call :func:`allow_number_lists`; :func:`parse_numbers` turns the text
into an array.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

__all__ = [
    "NUMBER_LIST",
    "Parser",
    "allow_number_lists",
    "check_count",
    "check_not_input",
    "check_out_dir",
    "check_out_file",
    "options_only_with",
    "figure_path",
    "parse_numbers",
]

NUMBER_LIST = re.compile(r"^-\.?\d[\d.,:eE+-]*$")
"""A negative number, a comma list or a ``START:STOP:COUNT`` range that starts with ``-``."""


class Parser(argparse.ArgumentParser):
    """:class:`argparse.ArgumentParser` that, once :func:`allow_number_lists` was called on it,
    reads ``--opt -2,-1,0`` as ``--opt=-2,-1,0`` (the commands have no negative-number
    options or positionals for it to shadow)."""

    number_lists = False

    def error(self, message: str):
        """A usage error as one line, like every other ``rabrl`` error (exit status 2):
        ``rabrl fit: error: ... (see 'rabrl fit --help')``."""
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")

    def parse_args(self, args=None, namespace=None):
        """As :meth:`argparse.ArgumentParser.parse_args`, but an unknown option is reported by
        the command's own parser (``rabrl fit: error: unrecognized arguments: --bogus (see
        'rabrl fit --help')``), not by ``rabrl``'s, whose help does not list it."""
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:
            self._command_parser(namespace).error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace

    def _command_parser(self, namespace) -> argparse.ArgumentParser:
        """The sub-parser of the command in ``namespace`` (``self`` when there is none)."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001 - argparse's own
                chosen = action.choices.get(getattr(namespace, action.dest, None))
                if chosen is not None:
                    return chosen
        return self

    def parse_known_args(self, args=None, namespace=None):
        if self.number_lists and args is not None:
            args = join_number_lists(list(args))
        return super().parse_known_args(args, namespace)


def join_number_lists(argv: list[str]) -> list[str]:
    """``["--values", "-2,-1"]`` -> ``["--values=-2,-1"]``; other arguments unchanged."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if a.startswith("--") and "=" not in a and nxt is not None and NUMBER_LIST.match(nxt):
            out.append(f"{a}={nxt}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def allow_number_lists(parser: argparse.ArgumentParser) -> None:
    """Let ``--opt -2,-1,0,1`` and ``--opt -1:1:5`` read as values of ``parser``'s options.

    Raises:
      TypeError: if ``parser`` was not made by :class:`Parser` (``rabrl``'s sub-parsers are).
    """
    if not isinstance(parser, Parser):
        raise TypeError(f"allow_number_lists needs a rabrl_jax.cli.args.Parser, got {parser!r}")
    parser.number_lists = True


def parse_numbers(
    text, name: str = "value", *, min_count: int = 1, ranges: bool = True
) -> np.ndarray:
    """``"a:b:n"`` (``n`` evenly spaced values from ``a`` to ``b``), ``"a,b,c"`` or ``"a"``.

    Args:
      text: the text of the option.
      name: the option's name for the error message, e.g. ``"--values"``.
      min_count: the fewest values accepted.
      ranges: accept ``START:STOP:COUNT`` as well as comma lists.

    Returns:
      ``[n]`` float64 values, rounded to 12 decimals (``0.30000000000000004`` -> ``0.3``).

    Raises:
      ValueError: on malformed text, non-finite values, or fewer than ``min_count`` values.
    """
    s = str(text).strip()
    usage = "START:STOP:COUNT (e.g. 0.1:1.0:10) or a comma list" if ranges else "a comma list"
    try:
        if ":" in s and ranges:
            parts = s.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1:
                raise ValueError
            if n == 1 and a != b:  # '0:1:1' read as Python's start:stop:step gave [0] only
                raise ValueError(
                    f"bad {name} {text!r}: COUNT 1 gives START alone and STOP {b:g} is unused "
                    f"(the form is START:STOP:COUNT, not a step); write {a:g} for one value"
                )
            out = np.linspace(a, b, n)
        else:
            out = np.array([float(v) for v in s.split(",") if v.strip()], np.float64)
            if out.size == 0:
                raise ValueError
    except ValueError as e:
        if str(e).startswith("bad "):
            raise
        raise ValueError(f"bad {name} {text!r}: use {usage}") from None
    if not np.all(np.isfinite(out)):
        raise ValueError(f"bad {name} {text!r}: values must be finite")
    if out.size < min_count:
        raise ValueError(f"bad {name} {text!r}: need at least {min_count} values")
    # np.round(x, 12) multiplies by 1e12 (inf above ~1.8e296); values that large are kept
    big = np.abs(out) >= 1e15
    return np.where(big, out, np.round(np.where(big, 0.0, out), 12))


def options_only_with(args, defaults: dict, active: bool, condition: str, hint: str = "") -> None:
    """Refuse the options of ``defaults`` (parsed with default ``None``) given while
    ``active`` is false, as ``--a, --b only apply with CONDITION`` (they would be ignored,
    silently); then give the others their defaults.

    Raises:
      ValueError: naming the options given, ``condition`` and the ``hint`` after it.
    """
    given = [f"--{k.replace('_', '-')}" for k in defaults if getattr(args, k) is not None]
    if given and not active:
        verb = "applies" if len(given) == 1 else "apply"
        raise ValueError(f"{', '.join(given)} only {verb} with {condition}{hint}")
    for k, v in defaults.items():
        if getattr(args, k) is None:
            setattr(args, k, v)


def check_not_input(paths, scenario, name: str) -> None:
    """Refuse to write ``paths`` (outputs of option ``name``) over a file the scenario was read
    from (``rabrl plan yard --out yard/drive_west.csv`` replaced a demonstration).

    Raises:
      ValueError: naming the option and the file.
    """
    inputs = set(getattr(scenario, "files", ()))
    for path in paths:
        if Path(path).resolve() in inputs:
            raise ValueError(
                f"{name}: {path} is a file of the scenario {scenario.name} (its YAML, a map or "
                "a demonstration); writing it would replace the input: give another name"
            )


def _existing_above(path: Path) -> Path:
    """``path`` or its nearest existing parent."""
    for p in (path, *path.parents):
        if p.exists():
            return p
    return Path(".")


def _check_writable(path: Path, name: str) -> None:
    """Refuse ``path`` when its nearest existing folder cannot be written in (tried: a
    temporary file is made and removed there), or when it is a file that cannot be written."""
    import tempfile

    here = _existing_above(path)
    if here.exists() and not here.is_dir():
        if here != path:
            raise ValueError(f"{name} {path}: {here} exists and is not a folder")
        try:
            with open(path, "ab"):
                pass
        except OSError as e:
            raise ValueError(f"{name} {path}: cannot write it ({e.strerror})") from None
        return
    try:
        with tempfile.TemporaryFile(dir=here):
            pass
    except OSError as e:
        where = "" if here == path else f": cannot create it in {here}"
        raise ValueError(f"{name} {path}{where or ''}: not writable ({e.strerror})") from None


def check_out_dir(path, name: str = "--out") -> Path:
    """Check, before any work, that ``path`` can be (or already is) a writable output folder.

    Raises:
      ValueError: if ``path`` or one of its parents exists and is not a folder, or the
        folder (or the one it would be made in) cannot be written in.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{name} {out} exists and is not a folder")
    _check_writable(out, name)
    return out


def check_out_file(path, name: str = "--out", *, suffixes=None) -> Path:
    """Check, before any work, that ``path`` can be written as a file.

    Args:
      path: the file.
      name: the option, for messages.
      suffixes: if given, the accepted file name endings (e.g. ``(".csv",)``).

    Raises:
      ValueError: if ``path`` is a folder, has another ending than ``suffixes``, one of its
        parents exists and is not a folder, or it cannot be written.
    """
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"{name} {out} is a folder; give a file name")
    if suffixes and out.suffix.lower() not in suffixes:
        raise ValueError(
            f"{name} {out}: the file must end in {' or '.join(suffixes)}, not "
            f"'{out.suffix or '(none)'}'"
        )
    _check_writable(out, name)
    return out


def figure_path(text, default_name: str, name: str = "--figure") -> Path:
    """The PNG file a ``--figure`` option means, checked before any work.

    An existing folder (or a name ending in ``/``) gets ``default_name`` inside it; a name
    without an ending gets ``.png``; any other ending than ``.png`` is refused.

    Raises:
      ValueError: on another ending, or a location that cannot be written.
    """
    raw = str(text)
    out = Path(raw)
    if out.is_dir() or raw.endswith(("/", "\\")):
        out = out / default_name
    elif out.suffix == "":
        out = out.with_name(out.name + ".png")
    if out.suffix.lower() != ".png":
        raise ValueError(
            f"{name} {raw}: figures are PNG files; give a name ending in .png (or a folder)"
        )
    return check_out_file(out, name)


def check_count(value: int, name: str, minimum: int = 0) -> int:
    """``value`` if it is an integer ``>= minimum``.

    Raises:
      ValueError: naming the option otherwise.
    """
    if not (isinstance(value, int) and value >= minimum):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value}")
    return value
