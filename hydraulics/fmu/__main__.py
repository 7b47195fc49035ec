"""``python -m hydraulics.fmu check MAP.toml`` (see :mod:`hydraulics.fmu.check`)."""

from .check import main

raise SystemExit(main())
