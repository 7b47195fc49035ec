"""Input checks shared by every command-line entry point; a refusal is one line ``error: ...`` on stderr, exit code 2.

Every CLI checks its whole input before any work:

* numeric flags through the argparse types below (finite, in range: :func:`positive_int`, :func:`positive_float`,
  :func:`float_in`, ...);
* output paths with :func:`refuse_unwritable_dir` / :func:`refuse_unwritable_file` (the folder exists or can be
  created, is not a file, and a file can be created in it);
* ``--device cuda`` with :func:`refuse_missing_cuda`;
* a resumed run's stored settings against the command line with :func:`config_differences`;
* one run at a time per output folder: :class:`FolderLock` (a second process on the same ``--out`` is refused, naming
  the holder's pid).

A command's settings can be a dataclass whose fields are its flags (:func:`option`, :func:`add_options`): the flag
is the field's name, its help text the field's docstring, and :func:`options_from` reads the parsed values back into
the dataclass.

Every ``main()`` runs inside :func:`reporting` (:func:`entry_point` as a decorator, :func:`run_main` for a script's
last line): Ctrl-C ends it with one line and exit code 130, a full disk with one line naming the file and exit code 1.

Usage errors of :class:`ArgumentParser` (unknown flag, bad value) take the same one-line form; its ``--help`` shows
every option's default, and a parsed command line turns library start-up noise off (:mod:`infra.quiet`) unless
``--verbose`` (:func:`add_verbose`) was given. Checks raise
:class:`CliError`; :func:`refusing` turns it (and the given error types) into the message and exit code 2.
Standard library only, so the checks cost nothing to import.
"""

from __future__ import annotations

import argparse
import ast
import copy
import dataclasses
import fcntl
import functools
import inspect
import math
import os
import sys
import tempfile
import textwrap
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn, TypeVar

from infra.files import DISK_FULL_ERRNOS
from infra.quiet import quiet_libraries

USAGE_EXIT_CODE = 2
#: exit code of a run ended by a full disk
FAILURE_EXIT_CODE = 1
#: exit code of a run ended by Ctrl-C (128 + SIGINT, what a shell reports)
INTERRUPT_EXIT_CODE = 130
#: the lock file :class:`FolderLock` keeps in the folder it locks
LOCK_NAME = ".lock"
#: the shipped paper forwarder, the default of ``--machine`` (:func:`add_machine`)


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
    off (:func:`infra.quiet.quiet_libraries`) unless the parser has a ``--verbose`` flag (:func:`add_verbose`)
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


# ------------------------------------------------------------------------------------------- dataclass options
#: The key of a field's ``metadata`` that holds its :func:`option` settings.
OPTION_KEY = "cli"


def option(default: Any = dataclasses.MISSING, *, default_factory: Callable[[], Any] | Any = dataclasses.MISSING,
           type: Callable[[str], Any] | None = None, choices: tuple | list | None = None,
           nargs: str | int | None = None, metavar: str | None = None,
           action: type[argparse.Action] | str | None = None, group: str | None = None) -> Any:
    """A dataclass field that :func:`add_options` turns into the flag ``--field-name``: the argparse ``type`` (one of
    this module's checks for a number), ``choices``, ``nargs``, ``metavar``, ``action`` and the help-text ``group``
    it is listed under. A ``bool`` field with the default False is a switch (``store_true``); a field without a
    default is a required flag. The help text is the field's docstring (:func:`field_docs`)."""
    settings = {k: v for k, v in dict(type=type, choices=choices, nargs=nargs, metavar=metavar, action=action,
                                      group=group).items() if v is not None}
    return dataclasses.field(default=default, default_factory=default_factory, metadata={OPTION_KEY: settings})


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring of every field of the dataclass ``cls`` (the string literal right under the field), whitespace
    collapsed to single spaces. Raises TypeError for a field without one."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = next(n for n in tree.body if isinstance(n, ast.ClassDef)).body
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(after.value.value.split())
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in docs]
    if missing:
        raise TypeError(f"{cls.__name__}: fields without a docstring: {', '.join(missing)}")
    return docs


def flag_name(field_name: str) -> str:
    """``--field-name`` of the field ``field_name``."""
    return "--" + field_name.replace("_", "-")


def add_options(parser: argparse.ArgumentParser, cls: type) -> None:
    """Add one flag per field of the dataclass ``cls`` to ``parser`` (:func:`option`): the field's name as the flag,
    its default (a default factory's value) as the flag's, its docstring as the help text."""
    docs = field_docs(cls)
    groups: dict[str, argparse._ArgumentGroup] = {}
    for f in dataclasses.fields(cls):
        settings = dict(f.metadata.get(OPTION_KEY, {}))
        group = settings.pop("group", None)
        target = parser if group is None else groups.setdefault(group, parser.add_argument_group(group))
        kwargs: dict[str, Any] = {"help": docs[f.name], **settings}
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            kwargs["required"] = True
        else:
            kwargs["default"] = f.default_factory() if f.default is dataclasses.MISSING else f.default
            if kwargs["default"] is False and "action" not in kwargs:
                kwargs["action"] = "store_true"
        target.add_argument(flag_name(f.name), dest=f.name, **kwargs)


def options_from(cls: type, args: argparse.Namespace) -> Any:
    """The dataclass ``cls`` holding the values of its flags in ``args`` (parsed by a parser of :func:`add_options`)."""
    return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)})


def json_values(options: Any) -> dict:
    """The fields of the dataclass ``options`` as JSON values: a path as its string, a tuple as a list."""
    def plain(value: Any) -> Any:
        if isinstance(value, Path):
            return str(value)
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return value

    return {f.name: plain(getattr(options, f.name)) for f in dataclasses.fields(options)}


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


# ------------------------------------------------------------------------------------------- one run per folder
class FolderLock:
    """An exclusive ``flock`` on ``folder/.lock`` (the file holds the holder's pid), held from :meth:`acquire` to
    :meth:`release`; the lock is the kernel's, so a killed holder releases it. :meth:`acquire` creates the folder
    (and :meth:`release` removes it again if it is still empty); a folder another process holds raises
    :class:`CliError` naming that process's pid. Usable as a context manager."""

    def __init__(self, folder: Path | str, flag: str = "--out") -> None:
        self.folder, self.flag = Path(folder), flag
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None
        self._created: list[Path] = []

    def acquire(self) -> FolderLock:
        missing = [p for p in (self.folder, *self.folder.parents) if not p.exists()]
        self.folder.mkdir(parents=True, exist_ok=True)
        self._created = missing
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                self._remove_created()
                raise CliError(f"{self.flag} {self.folder} is in use by another run (pid {holder}); wait for it to "
                               f"end or use another {self.flag}") from None
            try:  # a holder that released meanwhile removed the file: lock the new one instead
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)  # while still held: a waiting process then locks a fresh file
        finally:
            os.close(self._fd)
            self._fd = None
        self._remove_created()

    def _remove_created(self) -> None:
        for p in self._created:  # innermost first
            try:
                p.rmdir()
            except OSError:
                break
        self._created = []

    def __enter__(self) -> FolderLock:
        return self if self._fd is not None else self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


# ------------------------------------------------------------------------------------------- interrupts, full disk
def _chain(exc: BaseException) -> Iterator[BaseException]:
    """``exc`` and the exceptions it was raised from or while handling."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


def _end_progress_bars() -> None:
    """Close the progress bars still open (tqdm, if imported): the line after them starts on a line of its own."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        try:
            bar.close()
        except Exception:
            pass


@contextmanager
def reporting(resumes: bool = False) -> Iterator[None]:
    """Ctrl-C inside the block (also one that cut short the cleanup of another error) ends the process with one line
    on stderr (``interrupted``, with ``; rerun the same command to resume`` where ``resumes``) and exit code
    :data:`INTERRUPT_EXIT_CODE`; an error caused by a full disk or quota (``OSError`` ENOSPC/EDQUOT, as
    :func:`infra.files.atomic_output` raises it for every failed write) with ``error: disk full: ...`` naming the
    file and exit code :data:`FAILURE_EXIT_CODE`. Every other error passes through unchanged."""
    try:
        yield
    except BaseException as exc:
        if isinstance(exc, (SystemExit, GeneratorExit)):
            raise
        chain = list(_chain(exc))
        interrupted = any(isinstance(e, KeyboardInterrupt) for e in chain)
        full = next((e for e in chain if isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS), None)
        if not interrupted and full is None:
            raise
        _end_progress_bars()
        if interrupted:
            hint = "; rerun the same command to resume" if resumes else ""
            print(f"interrupted{hint}", file=sys.stderr, flush=True)
            raise SystemExit(INTERRUPT_EXIT_CODE) from None
        where = f"cannot write {full.filename}" if full.filename else "a write failed"
        then = "; free some space and rerun the same command" + (" to resume" if resumes else "")
        print(f"error: disk full: {where} ({full.strerror or os.strerror(full.errno)}){then}", file=sys.stderr,
              flush=True)
        raise SystemExit(FAILURE_EXIT_CODE) from None


F = TypeVar("F", bound=Callable)


def entry_point(resumes: bool = False) -> Callable[[F], F]:
    """Decorator for a ``main()``: its whole run goes through :func:`reporting`."""

    def wrap(main: F) -> F:
        @functools.wraps(main)
        def wrapped(*args, **kwargs):
            with reporting(resumes):
                return main(*args, **kwargs)

        return wrapped  # type: ignore[return-value]

    return wrap


def run_main(main: Callable[[], object], resumes: bool = False) -> object:
    """``main()`` through :func:`reporting` (a script's ``if __name__ == "__main__":`` line); returns its result."""
    with reporting(resumes):
        return main()
