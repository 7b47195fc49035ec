"""Compile (at first use) and load the C hot path of the Exudyn forwarder (``fidelity/exudyn/_compiled/*.c``) with ctypes.

One job: turn the C sources into a shared library in a per-user cache directory keyed by a hash of the sources
and the compiler command, load it once per process and declare the function signatures. ``load()`` returns None
(with one warning per process) when no C compiler is found or compilation fails; the callers then keep the
numpy/Python reference code (``fidelity.exudyn.hydraulics_fast.FastCircuit``,
``fidelity.exudyn.contact.LogContactModel``).

Cache: ``$FORWARDER_COMPILED_CACHE`` or ``$XDG_CACHE_HOME/forwarder-compiled`` (default ``~/.cache/forwarder-compiled``),
one ``<hash>/libforwarder_compiled.so`` per source version (nothing is written into the repository).

Machines without a compiler (the GPU image): ``python -m fidelity.exudyn._compiled.build --export DIR`` on a machine with gcc
writes ``DIR/<sources hash>/libforwarder_compiled.so``; with ``$FORWARDER_COMPILED_PREBUILT=DIR`` a compiler-less
machine loads that library — only if it was built from exactly these sources and flags (the hash is the key).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import pathlib
import shutil
import subprocess
import tempfile
import warnings

SRC_DIR = pathlib.Path(__file__).resolve().parent
SOURCES = ("hydraulics.c", "contact.c", "kinematics.c", "coupling.c")
HEADER = "forwarder_native.h"
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror")

_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)


class CompiledBuildError(RuntimeError):
    """No C compiler, or the compilation failed."""


# ---------------------------------------------------------------- ctypes mirrors of forwarder_native.h (same order)
class FwdCircuit(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("newton", ctypes.c_int), ("max_substep", ctypes.c_double),
                ("max_flow", ctypes.c_double), ("standby", ctypes.c_double), ("relief", ctypes.c_double),
                ("params", _dp)]


class FwdActuation(ctypes.Structure):
    _fields_ = [("circuit", FwdCircuit), ("lift", _dp), ("tilt", _dp), ("lift_dead", ctypes.c_double),
                ("tilt_dead", ctypes.c_double), ("lever", ctypes.c_double), ("ff_gain", ctypes.c_double),
                ("jaw_lower", _dp), ("tau_servo", _dp), ("speed_ext", _dp), ("speed_ret", _dp)]


class FwdContact(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("k", "c", "k_grapple", "c_grapple", "k_t", "c_t", "radius",
                                                "half_axis", "near_distance", "jaw_margin", "tine_mu")] + [
        ("n_pts", ctypes.c_int), ("axis_x", _dp), ("nb", ctypes.c_int), ("aligned", ctypes.c_int),
        ("s_c", _dp), ("s_r", _dp), ("s_h", _dp), ("s_mu", _dp), ("nm", ctypes.c_int), ("m_slot", _ip),
        ("m_jaw", _ip), ("m_c", _dp), ("m_r", _dp), ("m_h", _dp), ("m_mu", _dp), ("nf", ctypes.c_int),
        ("floor_idx", _ip), ("nt", ctypes.c_int), ("t_slot", _ip), ("t_count", _ip), ("t_loc", _dp),
        ("n_links", ctypes.c_int), ("u_static", _dp), ("u_moving", _dp), ("u_tine", _dp)]


class FwdTree(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("parent", _ip), ("prismatic", _ip), ("axis_index", _ip),
                ("axis_sign", _dp), ("axis", _dp), ("rot", _dp), ("offset", _dp)]


class FwdCoupling(ctypes.Structure):
    _fields_ = [("tree", ctypes.POINTER(FwdTree)), ("contact", ctypes.POINTER(FwdContact)), ("ltg", _ip),
                ("sign", _dp), ("ode2_log", ctypes.c_int), ("grapple_link", ctypes.c_int),
                ("n_contact_links", ctypes.c_int), ("contact_links", _ip), ("log_damping", ctypes.c_double),
                ("low_z", ctypes.c_double), ("passive", _ip), ("lower", _dp), ("upper", _dp),
                ("k_limit", ctypes.c_double), ("d_limit", ctypes.c_double), ("jaw_a", ctypes.c_int),
                ("jaw_b", ctypes.c_int)]


#: length of the fwd_coupling output before the contact output (forwarder_native.h)
COUPLING_HEAD = 64


def cache_dir() -> pathlib.Path:
    """Per-user cache root of the compiled libraries."""
    env = os.environ.get("FORWARDER_COMPILED_CACHE")
    if env:
        return pathlib.Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(pathlib.Path.home() / ".cache")
    return pathlib.Path(base) / "forwarder-compiled"


def find_compiler() -> str | None:
    """gcc (or cc), as ``hydraulics.fmus.build`` finds it; ``$CC`` wins when set."""
    cc = os.environ.get("CC")
    if cc and shutil.which(cc):
        return shutil.which(cc)
    return shutil.which("gcc") or shutil.which("cc")


def source_hash(cc: str | None) -> str:
    """Hash of the sources, the header, the flags and the compiler path (the cache key); ``cc=None``: the
    compiler-independent key of an exported (prebuilt) library."""
    h = hashlib.sha256()
    for name in (HEADER, *SOURCES):
        h.update(name.encode() + b"\0" + (SRC_DIR / name).read_bytes())
    h.update(" ".join(((cc,) if cc else ()) + CFLAGS).encode())
    return h.hexdigest()[:16]


def prebuilt() -> pathlib.Path | None:
    """The exported library for these sources under ``$FORWARDER_COMPILED_PREBUILT``, if there is one."""
    root = os.environ.get("FORWARDER_COMPILED_PREBUILT")
    if not root:
        return None
    path = pathlib.Path(root) / source_hash(None) / "libforwarder_compiled.so"
    return path if path.is_file() else None


def export(directory: pathlib.Path, cc: str | None = None) -> pathlib.Path:
    """Compile here and copy the library to ``directory/<sources hash>/`` for a machine without a compiler."""
    lib = build(cc)
    out = pathlib.Path(directory) / source_hash(None) / "libforwarder_compiled.so"
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(lib, out)
    return out


def build(cc: str | None = None) -> pathlib.Path:
    """Compile the library into the cache (if not there yet) and return its path; without a compiler, the
    matching prebuilt library (``$FORWARDER_COMPILED_PREBUILT``) if there is one."""
    cc = cc or find_compiler()
    if not cc:
        pre = prebuilt()
        if pre is not None:
            return pre
        raise CompiledBuildError("no C compiler (gcc/cc) found and no prebuilt library for these sources "
                               "($FORWARDER_COMPILED_PREBUILT)")
    out = cache_dir() / source_hash(cc) / "libforwarder_compiled.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    # compile into a temporary file next to the target, then rename: concurrent workers never load a partial file
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    cmd = [cc, *CFLAGS, f"-I{SRC_DIR}", *(str(SRC_DIR / s) for s in SOURCES), "-o", tmp, "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        os.unlink(tmp)
        raise CompiledBuildError(f"compilation failed ({' '.join(cmd)}):\n{res.stderr}")
    os.replace(tmp, out)
    return out


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    vp, d, i = ctypes.c_void_p, ctypes.c_double, ctypes.c_int
    lib.fwd_circuit_step.argtypes = [vp, vp, vp, vp, vp, d, vp]
    lib.fwd_circuit_step.restype = i
    lib.fwd_actuation_step.argtypes = [vp, vp, vp, vp, vp, vp, vp, d, vp]
    lib.fwd_actuation_step.restype = i
    lib.fwd_contact.argtypes = [vp, vp, vp, i, d, vp]
    lib.fwd_contact.restype = None
    lib.fwd_link_states.argtypes = [vp, vp, vp, vp]
    lib.fwd_link_states.restype = None
    lib.fwd_joint_forces.argtypes = [vp, vp, i, vp, vp, vp]
    lib.fwd_joint_forces.restype = None
    lib.fwd_coupling.argtypes = [vp, vp, vp, d, vp, vp]
    lib.fwd_coupling.restype = None
    return lib


_LIB: ctypes.CDLL | None = None
_TRIED = False


def load() -> ctypes.CDLL | None:
    """The loaded library, or None (one warning per process) when it cannot be built."""
    global _LIB, _TRIED
    if not _TRIED:
        _TRIED = True
        try:
            _LIB = _declare(ctypes.CDLL(str(build())))
        except (CompiledBuildError, OSError) as exc:
            warnings.warn(f"fidelity.exudyn._compiled: compiled hot path unavailable, using the numpy reference code ({exc})",
                          RuntimeWarning, stacklevel=2)
            _LIB = None
    return _LIB


def ptr(a) -> int:
    """Address of a C-contiguous numpy array (the caller keeps the array alive)."""
    if not a.flags["C_CONTIGUOUS"]:
        raise ValueError("native buffers must be C-contiguous")
    return a.ctypes.data


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="Build the native hot path; --export copies it for a "
                                                 "compiler-less machine ($FORWARDER_COMPILED_PREBUILT).")
    parser.add_argument("--export", type=pathlib.Path, default=None, metavar="DIR")
    args = parser.parse_args()
    print(export(args.export) if args.export else build())
