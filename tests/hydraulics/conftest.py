"""Fixtures for the hydraulics tests: a mass-load co-simulation helper and the reference FMU."""

from __future__ import annotations

import pathlib
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # plain `pytest` without the repo root on sys.path
    sys.path.insert(0, str(REPO))


class MassLoad:
    """Explicit co-simulation of an actuator driving a point mass (or inertia).

    m·a = F_act − F_load; semi-implicit Euler: the actuator integrates over
    [t, t+dt] with the velocity at t, then the mass is advanced with the
    returned force.  Records per step: t, s, v, and the actuator output."""

    def __init__(self, actuator, mass: float, load=0.0, position: float = 0.0, velocity: float = 0.0):
        self.act = actuator
        self.m = mass
        self.load = load if callable(load) else (lambda t, s, v, _l=load: _l)
        self.s = position
        self.v = velocity
        self.t = 0.0
        self.log = []

    def run(self, u, duration: float, dt: float):
        n = int(round(duration / dt))
        for _ in range(n):
            ui = u(self.t) if callable(u) else u
            s0, v0 = self.s, self.v
            out = self.act.step(ui, s0, v0, dt)
            acc = (out.force - self.load(self.t, s0, v0)) / self.m
            self.v = v0 + acc * dt
            self.s = s0 + self.v * dt
            self.t += dt
            self.log.append((self.t, s0, v0, out))
        return self


@pytest.fixture
def mass_load():
    return MassLoad


@pytest.fixture(scope="session")
def reference_fmu(tmp_path_factory):
    """Build the reference hydraulic-cylinder FMU once per test run (gcc)."""
    from hydraulics.fmus.build import build_fmu

    out = tmp_path_factory.mktemp("fmu")
    return build_fmu(out)
