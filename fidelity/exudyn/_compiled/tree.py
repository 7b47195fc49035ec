"""The crane's kinematic tree in the compiled hot path (``FwdTree`` of ``forwarder_compiled.h``).

One job: hold the tree's frames as the C struct and call its two functions — the world state of every link
(``fwd_link_states``: rotation, origin, origin velocity, angular velocity) and the generalized joint forces of
world wrenches on the links (``fwd_joint_forces``, Jᵀ·(F, T)) — with the frames of
:func:`fidelity.exudyn.model.forward_kinematics` (spec convention, rad and m).
"""

from __future__ import annotations

import ctypes

import numpy as np

from fidelity.exudyn._compiled import build


class CompiledTree:
    """The tree of ``frames`` (:class:`fidelity.exudyn.model.TreeFrame` list, parents before children) for the
    loaded library ``lib``; :attr:`s` is the ``FwdTree`` struct (its arrays are kept alive here)."""

    def __init__(self, frames, lib) -> None:
        self.lib, self.n = lib, len(frames)
        i32 = np.int32
        axis = np.array([f.axis for f in frames], dtype=float)
        ax_index = np.argmax(np.abs(axis), axis=1)
        self._keep = keep = dict(
            parent=np.array([f.parent for f in frames], dtype=i32),
            prismatic=np.array([f.prismatic for f in frames], dtype=i32),
            axis_index=ax_index.astype(i32), axis_sign=np.sign(axis[np.arange(len(frames)), ax_index]),
            axis=np.ascontiguousarray(axis), rot=np.ascontiguousarray([np.asarray(f.rotation, float).reshape(9)
                                                                       for f in frames]),
            offset=np.ascontiguousarray([f.offset_m for f in frames], dtype=float),
            all_links=np.arange(len(frames), dtype=i32))
        dp, ip = build._dp, build._ip
        self.s = build.FwdTree(self.n, *(keep[k].ctypes.data_as(ip) for k in ("parent", "prismatic", "axis_index")),
                               *(keep[k].ctypes.data_as(dp) for k in ("axis_sign", "axis", "rot", "offset")))
        self._ref = ctypes.byref(self.s)
        #: (n) int32 pointer 0 .. n - 1, for a wrench on every link
        self.all_links = keep["all_links"].ctypes.data_as(ip)

    def link_states(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray) -> np.ndarray:
        """World (R body→world row-major (9), origin (3), origin velocity (3), angular velocity (3)) of every link
        for the joint values ``q`` and rates ``qd`` (n each, float64, C-contiguous) into ``out`` (n, 18)."""
        self.lib.fwd_link_states(self._ref, q.ctypes.data, qd.ctypes.data, out.ctypes.data)
        return out

    def joint_forces(self, link_states: np.ndarray, wrench: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Generalized joint forces (n, spec convention) of the world wrenches ``wrench`` (n, 6: force at the link
        origin, torque) on every link at ``link_states`` (:meth:`link_states`), written to ``tau``."""
        self.lib.fwd_joint_forces(self._ref, link_states.ctypes.data, self.n, self._keep["all_links"].ctypes.data,
                                  wrench.ctypes.data, tau.ctypes.data)
        return tau
