"""Shared fixtures of the Exudyn tests: the faulty-FMU test world (the vendor test cylinder on boom_lift, healthy
and with a failure switch set)."""

from __future__ import annotations

import importlib.util
import pathlib
import shutil
import sys

import pytest

VENDOR_SRC = pathlib.Path(__file__).resolve().parents[1] / "hydraulics" / "vendor_fmus"

#: mapping name → (vendor cylinder test switch, value in s of the FMU instance's time, fail once for the whole run):
#: ``nan_force``: the force output turns NaN from 0.5 s on, in every instance (a world rebuilt after its failure
#: fails again 0.5 s after its reset); ``step_error_once``: doStep returns an error in the first step past 1 s of
#: the first instance to get there, and never again (every other world, and the rebuilt one, runs on healthy)
FAULTS = {"nan_force": ("test.nan_at_s", 0.5, False), "step_error_once": ("test.fail_at_s", 1.0, True)}


@pytest.fixture(scope="session")
def vendor_builder():
    """tests/hydraulics/vendor_fmus/vendor.py, the builder of the vendor test FMUs (imported once)."""
    name = "vendor_fmus_builder"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, VENDOR_SRC / "vendor.py")
        sys.modules[name] = mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    return sys.modules[name]


@pytest.fixture(scope="session")
def _faulty_fmu_files(tmp_path_factory, vendor_builder) -> tuple[dict[str, pathlib.Path], pathlib.Path]:
    """The vendor cylinder FMU built with the C compiler (once more with the fail-once marker) and its machine
    mappings (see :func:`faulty_fmu_mappings`); the marker file's path."""
    vendor = vendor_builder
    out = tmp_path_factory.mktemp("faulty_fmus")
    once = out / "once"
    once.mkdir()
    marker = out / "failed_once.marker"
    try:
        vendor.build("cylinder", out)
        vendor.build("cylinder", once, defines={"VENDOR_FAIL_ONCE_MARKER": f'"{marker}"'})
    except vendor.CompilerMissing as exc:
        pytest.skip(str(exc))
    base = VENDOR_SRC / "machine_boom_lift.toml"
    shutil.copy(base, out / "healthy.toml")
    text = base.read_text()
    maps = {"healthy": out / "healthy.toml"}
    for name, (switch, t, fail_once) in FAULTS.items():
        entry = f'switch = {{ name = "{switch}", value = {t}, unit = "s" }}'
        edited = text.replace("[functions.boom_lift.state]", f"{entry}\n\n[functions.boom_lift.state]")
        assert edited != text
        maps[name] = (once if fail_once else out) / f"{name}.toml"
        maps[name].write_text(edited)
    return maps, marker


@pytest.fixture
def faulty_fmu_mappings(_faulty_fmu_files) -> dict[str, pathlib.Path]:
    """Machine mappings of the vendor test cylinder FMU on boom_lift, every other function on the model: ``healthy``
    (machine_boom_lift.toml as it is) and the faulty ones of :data:`FAULTS`. The fail-once FMU is armed again for
    each test (its marker file removed)."""
    maps, marker = _faulty_fmu_files
    marker.unlink(missing_ok=True)
    return maps


@pytest.fixture
def rearm_failure_once(_faulty_fmu_files):
    """A callable that arms the fail-once FMU of ``faulty_fmu_mappings["step_error_once"]`` again (it removes the
    marker file its failure left)."""
    return lambda: _faulty_fmu_files[1].unlink(missing_ok=True)
