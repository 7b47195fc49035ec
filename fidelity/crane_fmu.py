"""The crane's FMU tools: the hydraulics library's FMU check and circuit-FMU build on the crane's sized drives
(:mod:`fidelity.crane_drives`; the library itself knows no machine).

Usage::

    python -m fidelity.crane_fmu check MAP.toml [--valve-step 0.4] [--load-fraction 0.5]   # hydraulics.fmu.check
    python -m fidelity.crane_fmu build-circuit [--out DIR] [--fmi-version 3] [--force]       # the circuit FMU
    python -m fidelity.crane_fmu sizing                                                      # the sizing table

Each takes ``--machine FILE`` (:func:`fidelity.machine.add_machine`): the drives are those of that machine file's
crane (default: the shipped paper forwarder).

``check``: every FMU of the mapping beside the model actuator of its function (:mod:`hydraulics.fmu.check`; exit
code 0 pass, 1 flags, 2 bad input). ``build-circuit``: the reference circuit FMU with the crane's six functions as
start values (:func:`hydraulics.fmus.build.build_circuit_fmu`; ``--circuit`` of :mod:`hydraulics.fmus.build`, the
cylinder FMU without it). ``sizing``: the Markdown sizing table of hydraulics/README.md.
"""

from __future__ import annotations

import sys

from fidelity.crane_drives import (
    crane_model_circuit,
    crane_sizing,
    crane_sizing_table,
    crane_supply,
)
from fidelity.machine import add_machine, machine_from_args
from hydraulics.fmu import check
from hydraulics.fmus import build
from infra import cli

PROG = "python -m fidelity.crane_fmu"


def main(argv: list[str] | None = None) -> int:
    """Read ``--machine``, then dispatch ``build-circuit`` and ``sizing``; everything else is the ``check`` command
    line."""
    argv = sys.argv[1:] if argv is None else list(argv)
    machine_flag = cli.ArgumentParser(prog=PROG, add_help=False)
    add_machine(machine_flag)
    known, argv = machine_flag.parse_known_args(argv)
    spec = machine_from_args(known).spec
    if argv[:1] == ["build-circuit"]:
        return build.main(["--circuit", *argv[1:]], circuit=crane_model_circuit(spec), prog=f"{PROG} build-circuit")
    if argv[:1] == ["sizing"]:
        print(crane_sizing_table(spec))
        return 0
    return check.main(argv, crane_sizing(spec), crane_supply(spec), prog=PROG)


if __name__ == "__main__":
    raise SystemExit(main())
