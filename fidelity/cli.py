"""Input checks shared by every command-line entry point; a refusal is one line ``error: ...`` on stderr, exit code 2.

Every CLI checks its whole input before any work:

* numeric flags through the argparse types below (finite, in range: :func:`positive_int`, :func:`positive_float`,
  :func:`float_in`, ...);
* output paths with :func:`refuse_unwritable_dir` / :func:`refuse_unwritable_file` (the folder exists or can be
  created, is not a file, and a file can be created in it);
* ``--device cuda`` with :func:`refuse_missing_cuda`;
* a resumed run's stored settings against the command line with :func:`config_differences`.

Usage errors of :class:`ArgumentParser` (unknown flag, bad value) take the same one-line form; its ``--help`` shows
every option's default, and a parsed command line turns library start-up noise off (:mod:`fidelity.quiet`) unless
``--verbose`` (:func:`add_verbose`) was given. Checks raise
:class:`CliError`; :func:`refusing` turns it (and the given error types) into the message and exit code 2.
Standard library only, so the checks cost nothing to import.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

from fidelity.quiet import quiet_libraries

USAGE_EXIT_CODE = 2


class CliError(ValueError):
    """Bad command-line input, found before any work."""


class UsageExit(SystemExit):
    """Exit with code 2 after a one-line ``error: ...`` on stderr; ``str()`` gives that line."""

    def __init__(self, message: str) -> None:
        super().__init__(USAGE_EXIT_CODE)
        self.message = message

    def __str__(self) -> str:
        return f"error: {self.message}"


def fail(message: object) -> NoReturn:
    """Print ``error: message`` (one line) on stderr and exit with code 2."""
    text = " ".join(str(message).split())
    text = text[len("error: "):] if text.startswith("error: ") else text
    print(f"error: {text}", file=sys.stderr, flush=True)
    raise UsageExit(text)


@contextmanager
def refusing(*errors: type[BaseException]) -> Iterator[None]:
    """Turn :class:`CliError` and ``errors`` raised inside the block into :func:`fail`."""
    try:
        yield
    except (CliError, *errors) as exc:
        fail(exc)


def shows_default(action: argparse.Action) -> bool:
    """Whether ``--help`` must show the action's default: an option (not ``--help``) whose default is not None,
    False or suppressed."""
    d = action.default
    return bool(action.option_strings) and not (d is None or d is False or d is argparse.SUPPRESS)


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every default of :func:`shows_default` — also for an option without a help text, which
    ``ArgumentDefaultsHelpFormatter`` leaves out — and omits ``(default: None)`` / ``(default: False)``."""

    def _format_action(self, action: argparse.Action) -> str:
        if not action.help and shows_default(action):
            action = copy.copy(action)
            action.help = "(default: %(default)s)"
        return super()._format_action(action)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = (action.help or "").strip()
        if "%(default)" in text or not shows_default(action):
            return text
        return f"{text} (default: %(default)s)".strip()


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose usage errors are one line (``error: ...``, exit code 2), whose ``--help``
    shows every default (:class:`DefaultsHelpFormatter`), and whose parsed command line turns library start-up noise
    off (:func:`fidelity.quiet.quiet_libraries`) unless the parser has a ``--verbose`` flag (:func:`add_verbose`)
    and it was given."""

    def __init__(self, *args, formatter_class=DefaultsHelpFormatter, **kwargs) -> None:
        super().__init__(*args, formatter_class=formatter_class, **kwargs)

    def error(self, message: str) -> NoReturn:
        fail(f"{message} (see {self.prog} --help)")

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        quiet_libraries(verbose=bool(getattr(namespace, "verbose", False)))
        return namespace, extras


def add_verbose(parser: argparse.ArgumentParser) -> None:
    """``--verbose``: keep the libraries' start-up output (Warp's banner and module loads, its CUDA-driver warning,
    rsl-rl's network print)."""
    parser.add_argument("--verbose", action="store_true",
                        help="show the libraries' start-up output (Warp banner and module loads, CUDA-driver "
                             "warning, rsl-rl network print)")


# ------------------------------------------------------------------------------------------- numeric argparse types
def _parse(text: str, kind: type) -> float | int:
    try:
        value = kind(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                         f"got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    value = _parse(text, int)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    value = _parse(text, int)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def finite_float(text: str) -> float:
    return _parse(text, float)


def positive_float(text: str) -> float:
    value = _parse(text, float)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    value = _parse(text, float)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return value


def float_in(low: float, high: float, low_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite number in [low, high] (``(low, high]`` with ``low_open``)."""

    def check(text: str) -> float:
        value = _parse(text, float)
        if value > high or value < low or (low_open and value == low):
            raise argparse.ArgumentTypeError(f"must lie in {'(' if low_open else '['}{low:g}, {high:g}], got {text!r}")
        return value

    check.__name__ = f"float_in_{low:g}_{high:g}"
    return check


# ------------------------------------------------------------------------------------------- output paths
def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def refuse_unwritable_dir(path: Path | str, flag: str = "--out") -> Path:
    """Refuse an output folder that is a file, lies under a file, or where no file can be created. Creates
    nothing (the probe file is removed at once). Returns ``path``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise CliError(f"{flag} {path} is a file, not a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise CliError(f"{flag} {path} cannot be created: {base} is a file")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise CliError(f"{flag} {path}: cannot create files in {base} ({exc.strerror or exc})") from None
    return path


def refuse_unwritable_file(path: Path | str, flag: str) -> Path:
    """Refuse an output file that is a folder or whose folder :func:`refuse_unwritable_dir` refuses."""
    path = Path(path)
    if path.is_dir():
        raise CliError(f"{flag} {path} is a folder, not a file")
    try:
        refuse_unwritable_dir(path.parent, flag)
    except CliError as exc:
        raise CliError(f"{flag} {path}: {str(exc).removeprefix(f'{flag} ')}") from None
    return path


def refuse_existing_output(path: Path | str, flag: str, force: bool) -> Path:
    """Refuse an output file that exists unless ``force`` (naming the flag to pass), then as
    :func:`refuse_unwritable_file`."""
    path = Path(path)
    if path.exists() and not force:
        raise CliError(f"{flag} {path} exists; pass --force to overwrite it or choose another {flag}")
    return refuse_unwritable_file(path, flag)


def refuse_step(step_s: float, period_s: float, flag: str = "--step", max_s: float = 0.01) -> None:
    """Refuse a solver step above ``max_s`` or one that does not divide the control period ``period_s`` (s)."""
    if step_s > max_s:
        raise CliError(f"{flag} must be at most {max_s:g} s, got {step_s}")
    if abs(round(period_s / step_s) * step_s - period_s) > 1e-9:
        raise CliError(f"{flag} {step_s} s does not divide the control period {period_s} s")


# ------------------------------------------------------------------------------------------- device, resume
def refuse_missing_cuda(device: str, flag: str = "--device") -> None:
    """Refuse ``cuda`` when torch sees no CUDA GPU."""
    if not str(device).startswith("cuda"):
        return
    # here, not at the top: this module is standard-library only (torch takes seconds to import; the argparse
    # and path checks above are used before it is needed)
    import torch

    if not torch.cuda.is_available():
        raise CliError(f"{flag} {device}: no CUDA GPU is visible to torch on this machine; use {flag} cpu")


def config_differences(stored: dict, current: dict) -> list[str]:
    """``key: stored -> current`` for every key of ``stored`` whose value differs in ``current`` (a key the stored
    run does not know is not compared: a setting added later counts as unchanged)."""
    return [f"{k}: {stored[k]!r} -> {current.get(k)!r}" for k in sorted(stored)
            if k in current and stored[k] != current[k]]
