"""Library start-up noise off for the command-line entry points (``--verbose`` brings it back).

:func:`quiet_libraries` (called by :meth:`infra.cli.ArgumentParser.parse_known_args` once the command line
parsed, so every entry point gets it) turns off:

* Warp's informational log (the ``Warp … initialized`` banner with its device list and one ``Module … load on
  device`` line per kernel module): ``warp.config.log_level`` is raised to warnings;
* Warp's ``Could not find or load the NVIDIA CUDA driver`` line on a machine without the CUDA driver (printed by
  Warp's native library straight to the stderr file descriptor at initialization): Warp is initialized with that
  one line filtered out of stderr, everything else it prints passes;
* rsl-rl's prints of the resolved observation sets and of the actor and critic networks when a runner is built;
* torch's ONNX exporter's "torchvision is not installed" log lines and its ``LeafSpec`` FutureWarning
  (``policies.export``).

A library that is not imported yet is configured right after its import. Standard library only.
"""

from __future__ import annotations

import ctypes
import importlib.abc
import importlib.util
import logging
import os
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager

#: the line Warp's native library prints at initialization when it cannot load the CUDA driver
CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"

_done = False


def cuda_driver_present() -> bool:
    """Whether the NVIDIA CUDA driver library loads (Warp warns at initialization when it does not)."""
    for name in ("libcuda.so.1", "libcuda.so", "nvcuda.dll"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


@contextmanager
def stderr_without(*fragments: str) -> Iterator[None]:
    """Hold back what is written to file descriptor 2 inside the block (Python and native code alike), then write
    it to ``sys.stderr`` without the lines that contain any of ``fragments``."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            held.seek(0)
            text = held.read().decode(errors="replace")
            kept = [line for line in text.splitlines(keepends=True) if not any(f in line for f in fragments)]
            if kept:
                sys.stderr.write("".join(kept))
                sys.stderr.flush()


def _quiet_warp(warp) -> None:
    warp.config.log_level = warp.LOG_WARNING
    if not cuda_driver_present():
        with stderr_without(CUDA_DRIVER_WARNING):
            warp.init()


def _no_print(*args, **kwargs) -> None:
    """Stands in for ``print`` in a library module whose prints are start-up noise."""


def _silence_prints(module) -> None:
    """``print`` in ``module`` (found in its globals before the builtins) does nothing. For modules whose only prints
    are start-up noise: ``rsl_rl.algorithms.ppo`` (the actor and critic networks) and ``rsl_rl.utils.utils`` (the
    resolved observation sets)."""
    module.print = _no_print


class _AfterImport(importlib.abc.MetaPathFinder):
    """Runs ``configure(module)`` right after the module ``name`` is first imported (then leaves ``sys.meta_path``)."""

    def __init__(self, name: str, configure: Callable) -> None:
        self.name, self.configure = name, configure

    def find_spec(self, fullname, path, target=None):
        if fullname != self.name:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_configure(module) -> None:
            exec_module(module)
            self.configure(module)

        spec.loader.exec_module = exec_and_configure
        return spec


def _configure(name: str, configure: Callable) -> None:
    if name in sys.modules:
        configure(sys.modules[name])
    elif not any(isinstance(f, _AfterImport) and f.name == name for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport(name, configure))


def quiet_libraries(verbose: bool = False) -> None:
    """Turn the library noise described in this module off (once per process); ``verbose``: leave it on."""
    global _done
    if verbose or _done:
        return
    _done = True
    _configure("warp", _quiet_warp)
    _configure("rsl_rl.algorithms.ppo", _silence_prints)
    _configure("rsl_rl.utils.utils", _silence_prints)
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
                            category=FutureWarning)
