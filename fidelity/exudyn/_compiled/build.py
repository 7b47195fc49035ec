"""Compile (at first use) and load the C hot path of the Exudyn forwarder (``fidelity/exudyn/_compiled/*.c`` plus the
hydraulic core ``hydraulics/_core/core.c``) with ctypes.

One job: declare the library (:data:`LIBRARY`, built by :mod:`hydraulics._core.builder` into the per-user cache
keyed by a hash of the sources, headers, flags and compiler), load it once per process and declare the function
signatures. ``load()`` returns None (with one warning per process) when no C compiler is found or compilation
fails; the callers then keep the numpy/Python reference code of the kinematics, contact and servo layer
(``fidelity.exudyn.contact.LogContactModel``, the methods of ``ExudynForwarderModel`` and ``HydraulicActuation``);
the hydraulic circuit itself always runs on the core (:mod:`hydraulics._core.binding`).

Cache: ``$FORWARDER_COMPILED_CACHE`` or ``$XDG_CACHE_HOME/forwarder-compiled``
(default ``~/.cache/forwarder-compiled``), one ``<hash>/libforwarder_compiled.so`` per source version (nothing is
written into the repository).

Machines without a compiler (the GPU image): ``python -m fidelity.exudyn._compiled.build --export DIR`` on a machine
with gcc writes ``DIR/<sources hash>/libforwarder_compiled.so`` and the hydraulic core
``DIR/<hash>/libhydraulics_core.so``; with ``$FORWARDER_COMPILED_PREBUILT=DIR`` a compiler-less machine loads those
libraries — only if they were built from exactly these sources and flags (the hash is the key).
"""

from __future__ import annotations

import ctypes
import pathlib
import warnings

from hydraulics._core import binding as core
from hydraulics._core.builder import CLibrary, CompiledBuildError, find_compiler
from infra import cli

SRC_DIR = pathlib.Path(__file__).resolve().parent
SOURCES = ("hydraulics.c", "contact.c", "kinematics.c", "coupling.c")
HEADER = "forwarder_compiled.h"
LIBRARY = CLibrary("forwarder_compiled", sources=(core.CORE_SOURCE, *(SRC_DIR / s for s in SOURCES)),
                   headers=(core.CORE_HEADER, SRC_DIR / HEADER), include_dirs=(SRC_DIR, core.CORE_DIR))

_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)
#: doubles per function state block (the core's HC_NSTATE; checked against its layout when the library loads)
NSTATE = 6


# ---------------------------------------------------------------- ctypes mirrors of forwarder_compiled.h (same order)
class FwdActuation(ctypes.Structure):
    _fields_ = [("circuit", ctypes.POINTER(core.HcCircuit)), ("states", ctypes.c_void_p), ("circuit_out", _dp),
                ("lift", _dp), ("tilt", _dp), ("lift_dead", ctypes.c_double),
                ("tilt_dead", ctypes.c_double), ("lever", ctypes.c_double), ("ff_gain", ctypes.c_double),
                ("jaw_lower", _dp), ("tau_servo", _dp), ("speed_ext", _dp), ("speed_ret", _dp),
                ("qd_start", _dp), ("vel_start", _dp), ("friction", _dp), ("secant", _dp),
                ("arm_last", ctypes.c_double * 6), ("vel_last", ctypes.c_double * 6)]


class FwdContact(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("k", "c", "k_grapple", "c_grapple", "k_t", "c_t", "radius",
                                                "half_axis", "near_distance", "jaw_margin", "tine_mu")] + [
        ("n_pts", ctypes.c_int), ("axis_x", _dp), ("nb", ctypes.c_int), ("aligned", ctypes.c_int),
        ("s_c", _dp), ("s_r", _dp), ("s_h", _dp), ("s_mu", _dp), ("nm", ctypes.c_int), ("m_slot", _ip),
        ("m_jaw", _ip), ("m_c", _dp), ("m_r", _dp), ("m_h", _dp), ("m_mu", _dp), ("nf", ctypes.c_int),
        ("floor_idx", _ip), ("nt", ctypes.c_int), ("t_slot", _ip), ("t_count", _ip), ("t_loc", _dp),
        ("n_links", ctypes.c_int), ("u_static", _dp), ("u_moving", _dp), ("u_tine", _dp)]


class FwdObstacle(ctypes.Structure):
    _fields_ = [("k", ctypes.c_double), ("c", ctypes.c_double), ("slip_v", ctypes.c_double),
                ("reach_link", ctypes.c_int), ("nm", ctypes.c_int), ("m_link", _ip), ("m_c", _dp), ("m_r", _dp),
                ("m_h", _dp), ("m_mu", _dp), ("m_off", _ip), ("m_pts", _dp), ("ns", ctypes.c_int), ("s_c", _dp),
                ("s_r", _dp), ("s_h", _dp), ("s_mu", _dp), ("s_ext", _dp), ("reach_lo", _dp), ("reach_hi", _dp),
                ("s_off", _ip), ("s_pts", _dp)]


class FwdTree(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("parent", _ip), ("prismatic", _ip), ("axis_index", _ip),
                ("axis_sign", _dp), ("axis", _dp), ("rot", _dp), ("offset", _dp)]


class FwdCoupling(ctypes.Structure):
    _fields_ = [("tree", ctypes.POINTER(FwdTree)), ("contact", ctypes.POINTER(FwdContact)), ("ltg", _ip),
                ("sign", _dp), ("ode2_log", ctypes.c_int), ("grapple_link", ctypes.c_int),
                ("n_contact_links", ctypes.c_int), ("contact_links", _ip), ("log_damping", ctypes.c_double),
                ("low_z", ctypes.c_double), ("passive", _ip), ("lower", _dp), ("upper", _dp),
                ("k_limit", ctypes.c_double), ("d_limit", ctypes.c_double), ("n_obstacles", ctypes.c_int),
                ("obstacles", ctypes.POINTER(FwdObstacle)), ("all_links", _ip)]


class FwdPrestep(ctypes.Structure):
    _fields_ = [("coupling", ctypes.POINTER(FwdCoupling)), ("act", ctypes.POINTER(FwdActuation)), ("d0", _dp),
                ("control_dt", ctypes.c_double), ("rate_tolerance", ctypes.c_double), ("t0", ctypes.c_double),
                ("goal_prev", ctypes.c_double * 7), ("goal", ctypes.c_double * 7),
                ("start_t", ctypes.c_double), ("prev_t", ctypes.c_double), ("start_qd", ctypes.c_double * 9),
                ("prev_qd", ctypes.c_double * 9), ("goal_now", ctypes.c_double * 7),
                ("goal_rate", ctypes.c_double * 7), ("energy_j", ctypes.c_double),
                ("max_pressure_pa", ctypes.c_double), ("snap_states", ctypes.c_double * (6 * NSTATE)),
                ("snap_energy_j", ctypes.c_double), ("snap_max_pressure_pa", ctypes.c_double)]


#: length of the fwd_coupling output before the contact output (forwarder_compiled.h)
COUPLING_HEAD = 64


def source_hash(cc: str | None) -> str:
    """Cache key of the library (``cc=None``: the compiler-independent key of an exported library)."""
    return LIBRARY.source_hash(cc)


def prebuilt() -> pathlib.Path | None:
    """The exported library for these sources under ``$FORWARDER_COMPILED_PREBUILT``, if there is one."""
    return LIBRARY.prebuilt()


def export(directory: pathlib.Path, cc: str | None = None) -> pathlib.Path:
    """Compile here and copy the library (and the hydraulic core library) to ``directory/<sources hash>/`` for a
    machine without a compiler; returns the path of this library."""
    cc = cc or find_compiler()
    core.LIBRARY.export(directory, cc)
    return LIBRARY.export(directory, cc)


def build(cc: str | None = None) -> pathlib.Path:
    """Compile the library into the cache (if not there yet) and return its path; without a compiler, the
    matching prebuilt library (``$FORWARDER_COMPILED_PREBUILT``) if there is one."""
    return LIBRARY.build(cc or find_compiler())


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    vp, d, i = ctypes.c_void_p, ctypes.c_double, ctypes.c_int
    lib.fwd_actuation_step.argtypes = [vp, vp, vp, vp, vp, vp, d, vp]
    lib.fwd_actuation_step.restype = i
    lib.fwd_actuation_inputs.argtypes = [vp] * 6 + [d] + [vp] * 4
    lib.fwd_actuation_inputs.restype = None
    lib.fwd_actuation_outputs.argtypes = [vp] * 6
    lib.fwd_actuation_outputs.restype = None
    lib.fwd_contact.argtypes = [vp, vp, vp, i, d, vp]
    lib.fwd_contact.restype = None
    lib.fwd_obstacle.argtypes = [vp, vp, vp, vp]
    lib.fwd_obstacle.restype = i
    lib.fwd_link_states.argtypes = [vp, vp, vp, vp]
    lib.fwd_link_states.restype = None
    lib.fwd_joint_forces.argtypes = [vp, vp, i, vp, vp, vp]
    lib.fwd_joint_forces.restype = None
    lib.fwd_coupling.argtypes = [vp, vp, vp, d, vp, vp]
    lib.fwd_coupling.restype = None
    lib.fwd_joint_pd.argtypes = [i] + [vp] * 7
    lib.fwd_joint_pd.restype = None
    lib.fwd_prestep_begin.argtypes = [vp, vp, vp, d, d, vp, vp]
    lib.fwd_prestep_begin.restype = None
    lib.fwd_prestep_end.argtypes = [vp, vp, vp, d, vp]
    lib.fwd_prestep_end.restype = None
    lib.fwd_prestep.argtypes = [vp, vp, vp, d, d, vp, vp, vp, vp, vp]
    lib.fwd_prestep.restype = i
    lib.fwd_prestep_defect.argtypes = [vp, vp]
    lib.fwd_prestep_defect.restype = d
    lib.fwd_prestep_restart.argtypes = [vp, vp, vp]
    lib.fwd_prestep_restart.restype = None
    lib.fwd_prestep_redo.argtypes = [vp, vp, d, vp, vp, vp, vp]
    lib.fwd_prestep_redo.restype = i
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
            if len(core.layout().state) != NSTATE:
                raise CompiledBuildError(f"the core's state has {len(core.layout().state)} fields, FwdPrestep {NSTATE}")
        except (CompiledBuildError, OSError) as exc:
            warnings.warn(f"fidelity.exudyn._compiled: compiled hot path unavailable, using the numpy reference code "
                          f"({exc})", RuntimeWarning, stacklevel=2)
            _LIB = None
    return _LIB


def main(argv: list[str] | None = None) -> None:
    parser = cli.ArgumentParser(prog="python -m fidelity.exudyn._compiled.build",
                                description="Build the compiled hot path; --export copies it and the hydraulic core "
                                            "for a compiler-less machine ($FORWARDER_COMPILED_PREBUILT).")
    parser.add_argument("--export", type=pathlib.Path, default=None, metavar="DIR",
                        help="copy the built library here; none: only build it")
    args = parser.parse_args(argv)
    print(export(args.export) if args.export else build())


if __name__ == "__main__":
    cli.run_main(main)
