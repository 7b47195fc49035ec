"""The error and warning types of the FMU plug-in."""

from __future__ import annotations

__all__ = ["FmuError", "FmuUnitWarning"]


class FmuError(RuntimeError):
    """Any problem with an FMU or its mapping (the message is one line naming the problem)."""


class FmuUnitWarning(UserWarning):
    """Mapped variables whose unit the FMU does not declare: the mapping's unit stands unchecked."""
