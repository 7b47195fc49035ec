"""Every entry point's ``--help`` shows every option's default (an option whose default is not None or False).

Each entry point's ``main`` is run in-process with ``argparse.ArgumentParser.parse_args`` replaced by a function
that hands back the parser it was called on, so no command does any work; every option of that parser (and of its
sub-commands) is then formatted as ``--help`` formats it.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = ("fidelity.oracle", "fidelity.exudyn.env", "fidelity.lowfi.mjcf", "fidelity.lowfi.render",
           "policies.train", "policies.evaluate", "policies.pretrain", "policies.select", "policies.export",
           "transfer.finetune", "transfer.report", "fidelity.crane_fmu", "hydraulics.fmus.build",
           "hydraulics._core.binding")
BENCHMARKS = tuple(sorted(p.stem for p in (ROOT / "benchmarks").glob("*.py")))


class _Parser(BaseException):
    """Carries the parser out of ``main`` (a BaseException: no ``except Exception`` of a command stops it)."""

    def __init__(self, parser: argparse.ArgumentParser) -> None:
        super().__init__()
        self.parser = parser


def _hand_back(self, args=None, namespace=None):
    raise _Parser(self)


def _main(name: str):
    if name in BENCHMARKS:
        spec = importlib.util.spec_from_file_location(f"benchmark_{name}", ROOT / "benchmarks" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up while it is being executed
        spec.loader.exec_module(module)
        return module.main
    return importlib.import_module(name).main


def _parsers(parser: argparse.ArgumentParser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def _help_of(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The option's entry in ``--help``, whitespace collapsed (one option, so line wrapping does not matter)."""
    return " ".join(parser._get_formatter()._format_action(action).split())


@pytest.mark.parametrize("name", MODULES + BENCHMARKS)
def test_help_shows_every_default(name, monkeypatch):
    main = _main(name)
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", _hand_back)
    monkeypatch.setenv("COLUMNS", "10000")  # no line wrapping (it would split hyphenated defaults)
    with pytest.raises(_Parser) as caught:
        main([])
    checked = 0
    for parser in _parsers(caught.value.parser):
        for action in parser._actions:
            default = action.default
            if not action.option_strings or default is None or default is False or default is argparse.SUPPRESS:
                continue
            text = _help_of(parser, action)
            assert f"(default: {default})" in text, f"{parser.prog} {action.option_strings}: {text}"
            checked += 1
    assert checked or name in {"hydraulics._core.binding", "policies.select"}, "no option with a default found"


def test_an_option_without_help_text_still_shows_its_default():
    from infra import cli

    p = cli.ArgumentParser(prog="x")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--json", default=None, help="output")
    p.add_argument("--flag", action="store_true", help="a switch")
    text = " ".join(p.format_help().split())
    assert "--episodes EPISODES (default: 50)" in text
    assert "(default: None)" not in text and "(default: False)" not in text
