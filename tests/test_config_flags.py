"""The command lines of policies.train and transfer.finetune are made from their settings dataclasses: one flag per
field (and no other but --help/--verbose) with the field's default and docstring; the settings stored with a run
are the result-shaping dataclass's fields."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields

import pytest

from fidelity.machine import load_machine
from infra import cli
from policies import train as tr
from policies.config import TrainConfig, TrainControl
from transfer import finetune as ft
from transfer.config import FinetuneConfig, FinetuneControl

COMMANDS = [(tr.build_parser, (TrainConfig, TrainControl), ["--out", "x"]),
            (ft.build_parser, (FinetuneConfig, FinetuneControl), [])]


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions if a.option_strings and a.dest not in ("help", "verbose")}


@pytest.mark.parametrize("build, classes, required", COMMANDS)
def test_every_field_is_a_flag_with_its_default_and_docstring(build, classes, required):
    parser = build()
    actions = _options(parser)
    names = [f.name for cls in classes for f in fields(cls)]
    assert sorted(actions) == sorted(names)  # a flag for every field, and a field for every flag
    parsed = vars(parser.parse_args(required))
    for cls in classes:
        docs = cli.field_docs(cls)
        for f in fields(cls):
            action = actions[f.name]
            assert action.option_strings == [cli.flag_name(f.name)]
            assert action.help == docs[f.name] and action.help
    defaults = [cls(**({"out": parsed["out"]} if cls is TrainControl else {})) for cls in classes]  # out: required
    assert {k: v for d in defaults for k, v in vars(d).items()} == {k: parsed[k] for k in names}
    assert [cli.options_from(cls, argparse.Namespace(**parsed)) for cls in classes] == defaults


def test_train_stores_every_run_setting_and_the_world_size():
    # the machine file is stored as its name and content hash (forwarder), not its path
    assert tr.CONFIG_KEYS == (*(f.name for f in fields(TrainConfig) if f.name != "machine"), "forwarder", "world_size")
    assert not {f.name for f in fields(TrainControl)} & set(tr.CONFIG_KEYS)
    cfg, _ = tr.settings(tr.build_parser().parse_args(["--out", "x", "--init-from", "a.pt", "--dr"]))
    config = tr.run_config(cfg, 2)
    assert list(config) == list(tr.CONFIG_KEYS) and config["init_from"] == "a.pt" and config["world_size"] == 2
    meta = tr.checkpoint_meta(config, cfg.ppo(), None)
    assert meta["domain_randomization"] is True and "dr" not in meta and meta["init_from"] == "a.pt"
    assert {tr._META_CONFIG[k]: v for k, v in config.items()} == {k: v for k, v in meta.items()
                                                                  if k not in ("ppo", "start_states")}


def test_finetune_stores_every_run_setting():
    assert ft.CONFIG_KEYS == (*(f.name for f in fields(FinetuneConfig) if f.name != "machine"), "forwarder")
    args = ft.build_parser().parse_args(["--checkpoint", "c.pt", "--verbose", "--workers", "0"])
    defaults = {k: v for k, v in cli.json_values(FinetuneConfig()).items() if k != "machine"}
    forwarder = load_machine().identity()
    assert ft._config(args) == {**defaults, "checkpoint": "c.pt", "forwarder": forwarder}  # no process setting


def test_a_field_without_docstring_is_refused():
    @dataclass
    class Settings:
        documented: int = cli.option(1, type=cli.positive_int)
        """a documented setting"""
        bare: int = cli.option(2, type=cli.positive_int)

    with pytest.raises(TypeError, match="fields without a docstring: bare"):
        cli.add_options(cli.ArgumentParser(), Settings)
