"""Compile C sources at first use into a per-user cache and load them with ctypes (shared by the hydraulic core
and the compiled Exudyn hot path).

One job: turn a fixed set of C sources into a shared library ``lib<name>.so`` under
``<cache>/<hash>/``, where the hash covers the sources, the headers, the flags and the compiler path, so a
changed source or compiler builds a new library and nothing is ever written into the repository. Compilation
goes to a temporary file that is renamed into place, so concurrent worker processes never load a partial file.

Cache: ``$FORWARDER_COMPILED_CACHE`` or ``$XDG_CACHE_HOME/forwarder-compiled`` (default
``~/.cache/forwarder-compiled``).

Machines without a compiler (the GPU image): :meth:`CLibrary.export` on a machine with gcc writes
``DIR/<sources hash>/lib<name>.so`` (hash without the compiler path); with ``$FORWARDER_COMPILED_PREBUILT=DIR``
a compiler-less machine loads that library, only if it was built from exactly these sources and flags.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import shutil
import subprocess
import tempfile
from dataclasses import dataclass

__all__ = ["CFLAGS", "CLibrary", "CompiledBuildError", "cache_dir", "find_compiler"]

CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror")


class CompiledBuildError(RuntimeError):
    """No C compiler (and no matching prebuilt library), or the compilation failed."""


def cache_dir() -> pathlib.Path:
    """Per-user cache root of the compiled libraries."""
    env = os.environ.get("FORWARDER_COMPILED_CACHE")
    if env:
        return pathlib.Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(pathlib.Path.home() / ".cache")
    return pathlib.Path(base) / "forwarder-compiled"


def find_compiler() -> str | None:
    """``$CC`` when set and found, else gcc or cc on the PATH; None without a compiler."""
    cc = os.environ.get("CC")
    if cc and shutil.which(cc):
        return shutil.which(cc)
    return shutil.which("gcc") or shutil.which("cc")


@dataclass(frozen=True)
class CLibrary:
    """One shared library: its file stem, C sources, headers (hashed, not compiled) and include folders."""

    name: str
    sources: tuple[pathlib.Path, ...]
    headers: tuple[pathlib.Path, ...] = ()
    include_dirs: tuple[pathlib.Path, ...] = ()
    cflags: tuple[str, ...] = CFLAGS

    @property
    def filename(self) -> str:
        return f"lib{self.name}.so"

    def source_hash(self, cc: str | None) -> str:
        """Cache key: sources, headers, flags and the compiler path; ``cc=None``: the compiler-independent key of
        an exported (prebuilt) library."""
        h = hashlib.sha256()
        for path in (*self.headers, *self.sources):
            h.update(path.name.encode() + b"\0" + pathlib.Path(path).read_bytes())
        h.update(" ".join(((cc,) if cc else ()) + self.cflags).encode())
        return h.hexdigest()[:16]

    def prebuilt(self) -> pathlib.Path | None:
        """The exported library for these sources under ``$FORWARDER_COMPILED_PREBUILT``, if there is one."""
        root = os.environ.get("FORWARDER_COMPILED_PREBUILT")
        if not root:
            return None
        path = pathlib.Path(root) / self.source_hash(None) / self.filename
        return path if path.is_file() else None

    def build(self, cc: str | None) -> pathlib.Path:
        """Compile into the cache (if not there yet) with compiler ``cc`` and return the library path;
        ``cc=None`` (no compiler): the matching prebuilt library, else :class:`CompiledBuildError`."""
        if not cc:
            pre = self.prebuilt()
            if pre is not None:
                return pre
            raise CompiledBuildError(f"no C compiler (gcc/cc) found to build {self.filename} and no prebuilt "
                                     "library for these sources ($FORWARDER_COMPILED_PREBUILT)")
        out = cache_dir() / self.source_hash(cc) / self.filename
        if out.exists():
            return out
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
        os.close(fd)
        cmd = [cc, *self.cflags, *(f"-I{d}" for d in self.include_dirs), *(str(s) for s in self.sources),
               "-o", tmp, "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            os.unlink(tmp)
            raise CompiledBuildError(f"compilation failed ({' '.join(cmd)}):\n{res.stderr}")
        os.replace(tmp, out)
        return out

    def export(self, directory: pathlib.Path, cc: str | None) -> pathlib.Path:
        """Compile here with ``cc`` and copy the library to ``directory/<sources hash>/`` for a machine without a
        compiler (atomically: temporary file + rename)."""
        lib = self.build(cc)
        out = pathlib.Path(directory) / self.source_hash(None) / self.filename
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
        os.close(fd)
        shutil.copyfile(lib, tmp)
        os.replace(tmp, out)
        return out
