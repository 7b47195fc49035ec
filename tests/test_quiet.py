"""Library start-up noise is off once an entry point has parsed its command line, and ``--verbose`` keeps it.

Subprocesses (Warp initializes once per process): Warp's banner, its ``Module … load`` lines and — on a machine
without the CUDA driver — its driver warning; rsl-rl's print of the networks.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from infra.quiet import CUDA_DRIVER_WARNING, cuda_driver_present, stderr_without

ROOT = Path(__file__).resolve().parents[1]

# parse a command line, then import Warp (as a command that imports it late) and load one kernel module
SCRIPT = """
import sys
from infra import cli
p = cli.ArgumentParser(prog="probe")
cli.add_verbose(p)
p.parse_args(sys.argv[1:])
import warp as wp

@wp.kernel
def double(a: wp.array(dtype=float)):
    a[wp.tid()] = 2.0 * a[wp.tid()]

x = wp.ones(4, dtype=float, device="cpu")
wp.launch(double, dim=4, inputs=[x], device="cpu")
print(x.numpy().sum())
import rsl_rl.algorithms.ppo as ppo
getattr(ppo, "print", print)("network")  # how the module looks print up: its globals, then builtins
"""


def _run(tmp: Path, *argv: str) -> subprocess.CompletedProcess:
    script = tmp / "probe.py"  # Warp kernels need a source file
    script.write_text(SCRIPT)
    return subprocess.run([sys.executable, str(script), *argv], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_library_noise_is_off_by_default(tmp_path):
    r = _run(tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["8.0"]  # the kernel ran; rsl-rl's module prints nothing
    assert "initialized" not in r.stderr and "Module" not in r.stderr and CUDA_DRIVER_WARNING not in r.stderr


def test_verbose_keeps_it(tmp_path):
    r = _run(tmp_path, "--verbose")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "network" in r.stdout
    out = r.stdout + r.stderr  # Warp's log goes to stdout, its native warning to stderr
    assert "Warp" in out and "initialized" in out
    if not cuda_driver_present():
        assert CUDA_DRIVER_WARNING in r.stderr


def test_stderr_without_drops_only_the_named_lines(capfd):
    import os

    with stderr_without("drop me"):
        os.write(2, b"keep this\nplease drop me now\nand this\n")
    assert capfd.readouterr().err == "keep this\nand this\n"


@pytest.mark.parametrize("flag", [[], ["--verbose"]])
def test_a_parsed_command_line_without_warp_does_not_import_it(flag):
    code = ("import sys; from infra import cli; p = cli.ArgumentParser(prog='x'); cli.add_verbose(p); "
            "p.parse_args(sys.argv[1:]); print('warp' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code, *flag], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "False", r.stderr
