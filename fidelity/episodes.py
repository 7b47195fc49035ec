"""Scoring of evaluation episodes played in batches, shared by the evaluators (``policies.evaluate``,
``transfer.evaluation`` and the Exudyn oracle ``python -m fidelity.exudyn --oracle``).

A batch resets every world of a :class:`fidelity.env.LogLoadingEnv` and steps it ``env.max_episode_length``
control periods. Every world plays one scored episode per batch, which ends at the world's first episode end in
the batch:

* a timeout: the outcome is that of the episode's end, success or a reason of
  :data:`fidelity.task.FAILURE_REASONS`;
* a broken world (NaN or overflow found by the env's check, an Exudyn solver or FMU failure): the outcome is
  :data:`SOLVER_FAILURE`, neither a success nor a task failure.

The env resets an ended world at once and it plays on until the batch ends; nothing of what it plays after that
reset is scored: not its outcome, not its solver failures (neither counted nor printed), not its hydraulic energy
or chamber pressures. So the counts agree with each other: the outcomes sum to the episodes, the successes are
the success rates times the episodes, ``counts[SOLVER_FAILURE]`` is the number of broken scored episodes and the
energy is that of the scored episodes.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from fidelity.task import FAILURE_REASONS

#: The outcome of a world whose simulation broke (NaN/overflow, solver or FMU failure): neither a success nor a task
#: failure.
SOLVER_FAILURE = "solver_failure"
#: Every outcome of a scored episode.
OUTCOMES = (*FAILURE_REASONS, SOLVER_FAILURE)


def solver_failure_line(world: int, reason: str) -> str:
    """The stderr line of a world's episode ended by a solver failure (the reason's first line, at most 300
    characters)."""
    return f"[exudyn env {world}] episode ended by solver failure: {reason.splitlines()[0][:300]}"


class EpisodeScorer:
    """The scored episodes of batches on ``env`` and their totals (see the module docstring)::

        with EpisodeScorer(env) as scorer:
            while scorer.episodes < episodes:
                obs = env.reset()
                scorer.start_batch(min(env.num_envs, episodes - scorer.episodes))
                for _ in range(env.max_episode_length):
                    obs, _, done, extras = env.step(policy(obs))
                    scorer.step(done, extras, energy_j=..., pressures_pa=...)
                scorer.end_batch()

    The first ``take`` worlds of a batch are scored; the others play along unscored. Totals: :attr:`episodes`,
    :attr:`paper` and :attr:`strict` (successes), :attr:`counts` (scored episodes per outcome of
    :data:`OUTCOMES`), :attr:`times_s` (time to the first paper success of each episode that ends as one, where it
    came before the last step), :attr:`energy_j` (pump energy of the scored episodes; per episode, in order,
    :attr:`episode_energy_j` with :attr:`episode_paper`, its paper success), :attr:`peak_pa` ((2, 6)
    highest chamber pressures A/B of the six functions in the scored episodes), :attr:`failure_messages` (first
    line of each scored solver failure → count) and :attr:`unscored_failures` (failures after a scored episode's
    end, or of unscored worlds).

    Inside the ``with`` block an env with a ``print_failures`` switch (:class:`fidelity.exudyn.env.ExudynVecEnv`)
    prints none of its failures; the scorer prints one line per scored solver failure
    (:func:`solver_failure_line`) and, after a batch with unscored failures, one line with their number."""

    def __init__(self, env) -> None:
        self.env = env
        self.counts = dict.fromkeys(OUTCOMES, 0)
        self.episodes = self.paper = self.strict = 0
        self.times_s: list[float] = []
        self.energy_j = 0.0
        self.episode_energy_j: list[float] = []
        self.episode_paper: list[bool] = []
        self.peak_pa = np.zeros((2, 6))
        self.failure_messages: dict[str, int] = {}
        self.unscored_failures = 0
        self._print_before: bool | None = None
        self._take = 0

    def __enter__(self) -> EpisodeScorer:
        if hasattr(self.env, "print_failures"):
            self._print_before, self.env.print_failures = self.env.print_failures, False
        return self

    def __exit__(self, *exc) -> None:
        if self._print_before is not None:
            self.env.print_failures = self._print_before
            self._print_before = None

    def start_batch(self, take: int) -> None:
        """Begin a batch (call right after ``env.reset()``); the first ``take`` worlds' episodes are scored."""
        n, dev = self.env.num_envs, self.env.device
        if not 0 < take <= n:
            raise ValueError(f"take must be in [1, {n}], got {take}")
        self._take, self._k = take, 0
        self._ended = torch.zeros(n, dtype=torch.bool, device=dev)  # the world's scored episode has ended
        self._paper, self._strict, self._broken = (torch.zeros(n, dtype=torch.bool, device=dev) for _ in range(3))
        self._reason = torch.full((n,), -1, dtype=torch.long, device=dev)
        self._first = torch.full((n,), -1.0, device=dev)
        self._seen = getattr(self.env, "last_outcome", None)
        self._batch_unscored = 0
        self._batch_energy_j = np.zeros(n)
        scored = np.zeros(n, dtype=bool)
        scored[:take] = True
        self._scored_host = scored

    def step(self, done: torch.Tensor, extras: dict, energy_j: np.ndarray | None = None,
             pressures_pa: np.ndarray | None = None) -> None:
        """Book one ``env.step``: ``done`` and ``extras`` as it returned them, ``energy_j`` (N,) the pump energy of
        the period just stepped as the simulator reports it after the step and ``pressures_pa`` (N, 2, 6) the
        chamber pressures after it (either None: not measured). A world's energy counts in the steps its scored
        episode runs in, the one it ends in included (an Exudyn world reset at its end reports 0 for it); its
        pressures count while the episode still runs after the step (an ended world's are its reset state's)."""
        env = self.env
        running = ~self._ended  # the worlds whose scored episode ran in this step
        out = getattr(env, "last_outcome", None)
        if out is not self._seen:  # the env replaced it: some episodes ended in this step (no GPU sync needed)
            self._seen = out
            new = done.bool() & running
            self._paper = torch.where(new, out["success_paper"], self._paper)
            self._strict = torch.where(new, out["success_strict"], self._strict)
            self._broken = torch.where(new, out["nan_reset"].to(env.device), self._broken)
            self._reason = torch.where(new, out["reason"], self._reason)
            self._ended = self._ended | new
        failures = extras.get("solver_failures", ())
        if failures or energy_j is not None or pressures_pa is not None:
            ran = running.cpu().numpy() & self._scored_host
            for i, reason in failures:
                if ran[i]:
                    line = reason.splitlines()[0][:300]
                    self.failure_messages[line] = self.failure_messages.get(line, 0) + 1
                    if self._print_before is not None:
                        print(solver_failure_line(i, reason), file=sys.stderr)
                else:
                    self._batch_unscored += 1
            if energy_j is not None:
                e = np.where(ran, np.asarray(energy_j, dtype=float), 0.0)
                self.energy_j += float(e.sum())
                self._batch_energy_j += e
            if pressures_pa is not None:
                still = (~self._ended).cpu().numpy() & self._scored_host
                if still.any():
                    self.peak_pa = np.maximum(self.peak_pa, np.asarray(pressures_pa)[still].max(axis=0))
        if self._k < env.max_episode_length - 1:  # the last step's state is the next episode's reset state
            ok = env.task.success_paper(env.sim.state()) & (self._first < 0) & ~self._ended
            self._first = torch.where(ok, torch.full_like(self._first, (self._k + 1) * env.cfg.control_dt_s),
                                      self._first)
        self._k += 1

    def end_batch(self) -> None:
        """Add the batch's scored episodes to the totals (call after its last step)."""
        t = self._take
        ended = self._ended[:t]
        if not bool(ended.all()):
            raise RuntimeError(f"{int((~ended).sum())} of {t} scored episodes did not end within the batch's "
                               f"{self._k} steps (the env's episode length is {self.env.max_episode_length})")
        broken = self._broken[:t]
        paper, strict = self._paper[:t] & ~broken, self._strict[:t] & ~broken
        reason = torch.where(broken, OUTCOMES.index(SOLVER_FAILURE), self._reason[:t])
        self.paper += int(paper.sum())
        self.strict += int(strict.sum())
        self.episode_energy_j += self._batch_energy_j[:t].tolist()
        self.episode_paper += paper.cpu().tolist()
        for i, name in enumerate(OUTCOMES):
            self.counts[name] += int((reason == i).sum())
        f = self._first[:t]
        self.times_s += f[paper & (f > 0)].tolist()
        self.episodes += t
        self.unscored_failures += self._batch_unscored
        if self._batch_unscored and self._print_before is not None:
            print(f"[exudyn] {self._batch_unscored} more solver failure(s) in this batch, of worlds whose scored "
                  "episode had ended (not scored)", file=sys.stderr)
