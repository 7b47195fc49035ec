"""The crane's hydraulic functions, in circuit order, and the kind of actuator each one is: names only (the
machine's spec states what each must do, ``fidelity.crane_drives`` sizes them)."""

from __future__ import annotations

__all__ = ["FUNCTION_KINDS", "FUNCTIONS"]

#: function → actuator kind ("cylinder" | "motor"), in circuit order
FUNCTION_KINDS: dict[str, str] = {"slew": "motor", "boom_lift": "cylinder", "jib_tilt": "cylinder",
                                  "telescope": "cylinder", "rotator": "motor", "grapple": "cylinder"}
#: the functions in circuit order
FUNCTIONS: tuple[str, ...] = tuple(FUNCTION_KINDS)
