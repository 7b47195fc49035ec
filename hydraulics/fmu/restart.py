"""A restart point of an instantiated co-simulation FMU: its whole state saved and put back through the FMI state
functions (``fmi2GetFMUstate`` / ``fmi2SetFMUstate`` / ``fmi2FreeFMUstate``, FMI 3 ``fmi3GetFMUState`` …).

One job: let a host step an FMU over the same communication interval a second time (a co-simulation corrector).
The state is saved into one buffer the FMU allocates on the first save and overwrites in place afterwards (FMI
allows a non-NULL state to be updated), so saving every step does not allocate. Only FMUs whose model description
sets ``canGetAndSetFMUstate`` have these functions (:func:`supports_restart`).
"""

from __future__ import annotations

import ctypes

from hydraulics.fmu.errors import FmuError

__all__ = ["FmuRestartPoint", "Restartable", "supports_restart"]


def supports_restart(model_description) -> bool:
    """The FMU can save and restore its state (``canGetAndSetFMUstate`` of its co-simulation interface)."""
    cs = getattr(model_description, "coSimulation", None)
    return bool(cs is not None and getattr(cs, "canGetAndSetFMUstate", False))


class FmuRestartPoint:
    """The saved state of one FMU instance (``slave``: fmpy's FMU2Slave / FMU3Slave, instantiated)."""

    def __init__(self, slave, fmi3: bool, label: str) -> None:
        dll, vp = slave.dll, ctypes.c_void_p
        names = (("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState") if fmi3 else
                 ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate"))
        try:
            self._get, self._set, self._free = (dll[n] for n in names)
        except AttributeError as exc:
            raise FmuError(f"{label}: declares canGetAndSetFMUstate but lacks {exc}") from None
        for fn, args in ((self._get, [vp, ctypes.POINTER(vp)]), (self._set, [vp, vp]),
                         (self._free, [vp, ctypes.POINTER(vp)])):
            fn.argtypes, fn.restype = args, ctypes.c_int
        self._component = vp(slave.component)
        self._state = vp()
        self.label = label
        self.saved = False

    def save(self) -> None:
        """Save the FMU's current state (overwrites the last saved one)."""
        if self._get(self._component, ctypes.byref(self._state)) > 1:  # OK = 0, Warning = 1
            raise FmuError(f"{self.label}: saving the FMU state failed")
        self.saved = True

    def restore(self) -> None:
        """Put the saved state back."""
        if not self.saved:
            raise FmuError(f"{self.label}: no saved FMU state to restore")
        if self._set(self._component, self._state) > 1:
            raise FmuError(f"{self.label}: restoring the FMU state failed")

    def free(self) -> None:
        """Release the saved state (before the FMU instance is freed)."""
        if self._state.value:
            self._free(self._component, ctypes.byref(self._state))
        self._state = ctypes.c_void_p()
        self.saved = False


class Restartable:
    """``can_restart`` / ``save`` / ``restore`` of an FMU wrapper that has ``_restart`` (an :class:`FmuRestartPoint`,
    or None when the FMU cannot save its state), ``_call(what, fn)`` (its FMI-call error wrapping) and ``label``;
    the attributes named in ``_restart_attributes`` (the host-side time, cached outputs) are saved with the FMU."""

    _restart: FmuRestartPoint | None = None
    _restart_attributes: tuple[str, ...] = ("_t",)

    @property
    def can_restart(self) -> bool:
        """The FMU saves and restores its state (``canGetAndSetFMUstate``): :meth:`save` / :meth:`restore`."""
        return self._restart is not None

    def save(self) -> None:
        """Save the state at the current communication point, for :meth:`restore`."""
        if self._restart is None:
            raise FmuError(f"{self.label}: the FMU cannot save its state (canGetAndSetFMUstate)")
        self._call("getFMUstate", self._restart.save)
        self._restart_saved = tuple(getattr(self, a) for a in self._restart_attributes)

    def restore(self) -> None:
        """Back to the last :meth:`save` (the next step repeats that step)."""
        if self._restart is None:
            raise FmuError(f"{self.label}: the FMU cannot save its state (canGetAndSetFMUstate)")
        self._call("setFMUstate", self._restart.restore)
        for name, value in zip(self._restart_attributes, self._restart_saved):
            setattr(self, name, value)

    def _free_restart(self) -> None:
        """Release the saved FMU state (before the instance is freed); errors are ignored (closing)."""
        restart, self._restart = self._restart, None
        if restart is not None:
            try:
                restart.free()
            except Exception:
                pass
