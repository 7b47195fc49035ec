"""Names of the model's bodies, geoms and sites that code outside the MJCF writer looks up.

:mod:`fidelity.lowfi.mjcf` writes them into the generated MJCF; the simulator backends (:mod:`fidelity.backend`),
the renderer and the tests find the log, the grapple and the jaws by them.
"""

LOG_BODY = "log"
LOG_GEOM = "log"
GROUND_GEOM = "ground"
GRAPPLE_BODY = "grapple"
TCP_SITE = "tcp"
JAW_SIDES = ("left", "right")


def jaw_part(side: str, part: str) -> str:
    """The name of a jaw's ``part`` (``arm`` or ``tip`` geom, ``tip`` site) on ``side`` (``left`` or ``right``)."""
    return f"jaw_{side}_{part}"


JAW_TIP_SITES = tuple(jaw_part(side, "tip") for side in JAW_SIDES)
JAW_GEOMS = tuple(jaw_part(side, part) for side in JAW_SIDES for part in ("arm", "tip"))
ROUGH_GEOM_PREFIX = "rough"
