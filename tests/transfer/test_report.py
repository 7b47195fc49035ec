"""The fine-tuning report (transfer.report) and the demo budget the documentation states."""

from __future__ import annotations

import copy
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from transfer import finetune, report
from transfer.evaluation import energy_per_log_interval

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "transfer" / "results" / "demo"


@pytest.fixture()
def demo_report() -> dict:
    return json.loads((DEMO / "report.json").read_text())


def test_the_committed_demo_report_rebuilds_to_itself(tmp_path):
    """report.md is rendered from report.json alone: rebuilding the committed run gives the committed files."""
    run = tmp_path / "demo"
    run.mkdir()
    for name in ("report.json", "metrics.csv"):
        shutil.copy(DEMO / name, run / name)
    report.main([str(run)])
    assert (run / "report.md").read_text() == (DEMO / "report.md").read_text()
    assert json.loads((run / "report.json").read_text()) == json.loads((DEMO / "report.json").read_text())
    assert (run / "success_vs_iteration.png").stat().st_size > 0


def test_the_report_names_each_rate_and_no_absolute_path(demo_report):
    text = report.markdown(demo_report)
    assert "paper + strict 2.000" not in text and "2.000" not in text  # two rates are never summed in the report
    assert "learner success paper 1.000, strict 1.000" in text
    assert "/work/" not in text and "`policies/checkpoints/dart_dr.pt`" in text


def test_the_report_says_when_zero_shot_already_met_the_goal(demo_report):
    assert "zero-shot policy already met the goal" in report.markdown(demo_report)
    worse = copy.deepcopy(demo_report)
    worse["before"]["success_rate_paper"] = 0.5
    assert "already met the goal" not in report.markdown(worse)


def test_portable_report_paths_and_rounds_without_oracle_episodes(tmp_path, demo_report):
    out = tmp_path / "run"
    rep = copy.deepcopy(demo_report)
    rep["checkpoint"] = str(tmp_path / "repo" / "policies" / "checkpoints" / "dart_dr.pt")
    rep["after"]["checkpoint"] = str(out / "finetuned.pt")
    rep["before"]["checkpoint"] = "/elsewhere/policy.pt"
    rep["finetune"]["rounds"][-1]["oracle_success_strict"] = 0.0  # beta 0: every episode was learner-driven
    fixed = report.portable_report(rep, out, root=tmp_path / "repo")
    assert fixed["checkpoint"] == "policies/checkpoints/dart_dr.pt"
    assert fixed["after"]["checkpoint"] == "finetuned.pt"
    assert fixed["before"]["checkpoint"] == "/elsewhere/policy.pt"  # outside both: as recorded
    last = fixed["finetune"]["rounds"][-1]
    assert last["learner_episodes"] == last["episodes"] and last["oracle_success_strict"] is None
    assert fixed["finetune"]["rounds"][0]["oracle_success_strict"] == 1.0  # a round with oracle episodes keeps it


def test_energy_interval_row(demo_report):
    rep = copy.deepcopy(demo_report)
    rep["before"].pop("ci95_hydraulic_energy_per_loaded_log_j", None)  # a run that did not record it
    rep["after"]["ci95_hydraulic_energy_per_loaded_log_j"] = [190e3, 215e3]
    row = next(line for line in report.markdown(rep).splitlines() if line.startswith("| 95 % interval, energy"))
    assert row == "| 95 % interval, energy per loaded log (kJ) | not recorded | 190.0–215.0 |"


def test_energy_per_log_interval():
    rng = np.random.default_rng(3)
    energy = rng.normal(200e3, 20e3, size=64)
    loaded = rng.random(64) < 0.9
    lo, hi = energy_per_log_interval(energy, loaded)
    point = energy.sum() / loaded.sum()
    assert lo < point < hi and hi - lo < 0.3 * point
    assert energy_per_log_interval(energy, loaded) == [lo, hi]  # seeded: the same interval every time
    assert energy_per_log_interval(energy, np.zeros(64, dtype=bool)) is None
    assert energy_per_log_interval([], []) is None


def test_success_plot_has_whole_round_ticks(tmp_path, demo_report, monkeypatch):
    seen = {}
    plt = report._plt()
    savefig = plt.Figure.savefig

    def keep_ticks(fig, *args, **kwargs):
        seen["ticks"] = list(fig.axes[0].get_xticks())
        return savefig(fig, *args, **kwargs)

    monkeypatch.setattr(plt.Figure, "savefig", keep_ticks)
    shutil.copy(DEMO / "metrics.csv", tmp_path / "metrics.csv")
    report.success_curve(tmp_path, demo_report["before"], demo_report["after"], 3, 4800, dagger=True, deployed_at=1)
    assert seen["ticks"] and all(float(t).is_integer() for t in seen["ticks"]), seen


def test_transfer_readme_states_the_budget_defaults():
    """The demo and --full budgets in transfer/README.md and the Makefile are the ones transfer.finetune uses."""
    demo, full = finetune.DEMO_BUDGET, finetune.FULL_BUDGET
    args = finetune.build_parser().parse_args([])
    assert {k: getattr(args, k) for k in demo} == demo
    text = " ".join((ROOT / "transfer" / "README.md").read_text().split())
    m = re.search(r"demo budget \((\d+) evaluation episodes, (\d+) DAgger refit rounds \+ 1 measuring round of (\d+) "
                  r"episodes, (\d+) anchor demonstrations\); `--full` sets the budget of the recorded runs \((\d+) "
                  r"evaluation episodes, (\d+) \+ 1 rounds of (\d+) episodes, (\d+) anchor demonstrations\)", text)
    assert m, "transfer/README.md no longer states the budgets in the checked form"
    keys = ("episodes", "dagger_rounds", "dagger_episodes", "anchor_episodes")
    assert [int(x) for x in m.groups()] == [demo[k] for k in keys] + [full[k] for k in keys]
    make = " ".join(line.lstrip("# ") for line in (ROOT / "Makefile").read_text().splitlines())
    assert (f"{demo['episodes']} evaluation episodes before and after, {demo['dagger_rounds']} refit rounds + 1 "
            f"measuring round of {demo['dagger_episodes']} episodes, {demo['anchor_episodes']} low-fi anchor "
            "demonstrations") in make
    assert (f"{full['episodes']} evaluation episodes, {full['dagger_rounds']} + 1 rounds of {full['dagger_episodes']} "
            f"episodes, {full['anchor_episodes']} anchor demonstrations") in make


def test_a_report_of_an_older_run_with_the_old_time_key_reads_the_same(tmp_path, demo_report):
    """Runs written before the one result schema named the time to success ``mean_cycle_time_s``: the report
    renders it in the same row and a rebuild writes it under the schema's name."""
    old = copy.deepcopy(demo_report)
    for side in ("before", "after"):
        old[side]["mean_cycle_time_s"] = old[side].pop("mean_time_to_success_s")
    assert report.markdown(old) == report.markdown(demo_report)
    t_before, t_after = (demo_report[side]["mean_time_to_success_s"] for side in ("before", "after"))
    assert f"| mean time to success (s) | {t_before:.3f} | {t_after:.3f} |" in report.markdown(old)
    fixed = report.portable_report(old, tmp_path)
    assert fixed["before"]["mean_time_to_success_s"] == pytest.approx(t_before, abs=1e-9)
    assert "mean_cycle_time_s" not in fixed["after"]
