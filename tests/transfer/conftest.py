"""A tiny low-fidelity checkpoint trained in the fixture (a few CPU PPO iterations), so the transfer tests do not
depend on the shipped policy."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def lowfi_checkpoint(tmp_path_factory) -> Path:
    from policies import train as tr

    out = tmp_path_factory.mktemp("lowfi")
    args = tr.build_parser().parse_args(["--device", "cpu", "--num-envs", "16", "--out", str(out),
                                         "--stage-iterations", "2", "2", "--chunk", "2", "--seed", "0"])
    tr.train(args)
    return out / "last.pt"
