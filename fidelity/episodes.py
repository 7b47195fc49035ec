"""The episode runner of every evaluator and the scoring of its episodes.

:func:`run_episodes` plays seeded episodes of a :class:`fidelity.env.LogLoadingEnv` with an actor and returns an
:class:`EpisodeResult` (one schema, :meth:`EpisodeResult.to_dict`); ``policies.evaluate``, ``transfer.evaluation``,
``benchmarks/compare_fidelity.py``, both oracle command lines (``python -m fidelity.oracle``,
``python -m fidelity.exudyn --oracle``) and the convergence study's episodes play through it.

An actor is a callable ``actor(obs) -> actions`` (obs: the env's observation TensorDict, actions (N, 6)); one with a
``reset(mask)`` method (a stateful controller such as :class:`fidelity.oracle.OracleActor`, an rsl-rl policy) has it
called with every world at the start of a batch and with the worlds whose episode ended after each step that ended
some.

A batch starts every world of the env at an episode start (``env.reset()``, or the worlds as they are where
``reuse_fresh_worlds`` is set and all of them are at one) and steps it ``env.max_episode_length`` control periods.
Every world plays one scored episode per batch, which ends at the world's first episode end in the batch:

* a timeout: the outcome is that of the episode's end, success or a reason of
  :data:`fidelity.task.FAILURE_REASONS`;
* a broken world (NaN or overflow found by the env's check, an Exudyn solver or FMU failure): the outcome is
  :data:`SOLVER_FAILURE`, neither a success nor a task failure.

The env resets an ended world at once and it plays on until the batch ends; nothing of what it plays after that
reset is scored: not its outcome, not its solver failures (neither counted nor printed), not its hydraulic energy
or chamber pressures. So the counts agree with each other: the outcomes sum to the episodes, the successes are
the success rates times the episodes, ``counts[SOLVER_FAILURE]`` is the number of broken scored episodes and the
energy is that of the scored episodes (:class:`EpisodeScorer` books them).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from fidelity.crane_drives import FUNCTIONS, crane_supply
from fidelity.task import FAILURE_REASONS, RELIEF_BAND_PA, wilson_interval
from hydraulics.fatigue import count_cycles

#: The outcome of a world whose simulation broke (NaN/overflow, solver or FMU failure): neither a success nor a task
#: failure.
SOLVER_FAILURE = "solver_failure"
#: Every outcome of a scored episode.
OUTCOMES = (*FAILURE_REASONS, SOLVER_FAILURE)
#: Pressure cycles are counted (rainflow, :mod:`hydraulics.fatigue`) when their range exceeds this (Pa).
PRESSURE_CYCLE_RANGE_PA = 5.0e6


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
    highest chamber pressures A/B of the six functions in the scored episodes), the per-episode records
    :attr:`episode_strict`, :attr:`episode_outcome` (a name of :data:`OUTCOMES`), :attr:`episode_time_s` (the
    episode's entry of :attr:`times_s`, None for an episode without one) and :attr:`episode_peak_pa` (its highest
    chamber pressure, 0 where none was measured), :attr:`relief_arrivals` ((6,) arrivals of a chamber at relief per
    function in the scored episodes, with ``relief_pressure_pa``; see :meth:`step`), :attr:`failure_messages` (first
    line of each scored solver failure → count) and :attr:`unscored_failures` (failures after a scored episode's
    end, or of unscored worlds).

    Inside the ``with`` block an env with a ``print_failures`` switch (:class:`fidelity.exudyn.env.ExudynVecEnv`)
    prints none of its failures; the scorer prints one line per scored solver failure
    (:func:`solver_failure_line`) and, after a batch with unscored failures, one line with their number."""

    def __init__(self, env, relief_pressure_pa: float | None = None) -> None:
        """``relief_pressure_pa``: the supply's relief setting (Pa), for :attr:`relief_arrivals`; None: not
        counted."""
        self.env = env
        self.relief_pressure_pa = relief_pressure_pa
        self.relief_arrivals = np.zeros(6, dtype=np.int64)
        self.pressure_cycles = np.zeros(6)  # rainflow cycles above PRESSURE_CYCLE_RANGE_PA per function
        self.episode_pressure_cycles: list[float] = []
        self.counts = dict.fromkeys(OUTCOMES, 0)
        self.episodes = self.paper = self.strict = 0
        self.times_s: list[float] = []
        self.energy_j = 0.0
        self.episode_energy_j: list[float] = []
        self.episode_paper: list[bool] = []
        self.episode_strict: list[bool] = []
        self.episode_outcome: list[str] = []
        self.episode_time_s: list[float | None] = []
        self.episode_peak_pa: list[float] = []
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
        self._batch_peak_pa = np.zeros(n)
        self._at_relief = np.zeros((n, 2, 6), dtype=bool)  # a chamber at relief in the last sample (reset: not)
        self._samples: list[tuple[np.ndarray, np.ndarray]] = []  # (pressures (N, 2, 6), still running (N,)) per step
        scored = np.zeros(n, dtype=bool)
        scored[:take] = True
        self._scored_host = scored

    def step(self, done: torch.Tensor, extras: dict, energy_j: np.ndarray | None = None,
             pressures_pa: np.ndarray | None = None) -> None:
        """Book one ``env.step``: ``done`` and ``extras`` as it returned them, ``energy_j`` (N,) the pump energy of
        the period just stepped as the simulator reports it after the step and ``pressures_pa`` (N, 2, 6) the
        chamber pressures after it (either None: not measured). A world's energy counts in the steps its scored
        episode runs in, the one it ends in included (an Exudyn world reset at its end reports 0 for it); its
        pressures count while the episode still runs after the step (an ended world's are its reset state's).
        A relief arrival (with ``relief_pressure_pa``) is a chamber within :data:`RELIEF_BAND_PA` of the relief
        setting after a step that was below that before it (the first sample after the reset compares with the
        reset state taken as below); the pressures are samples at the end of control periods, so an arrival and
        its release within one period are not seen."""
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
                    p = np.asarray(pressures_pa)
                    self.peak_pa = np.maximum(self.peak_pa, p[still].max(axis=0))
                    if self.relief_pressure_pa is not None:
                        at = p >= self.relief_pressure_pa - RELIEF_BAND_PA
                        arrived = at & ~self._at_relief & still[:, None, None]
                        self.relief_arrivals += arrived.sum(axis=(0, 1))
                        self._at_relief = at
                    self._batch_peak_pa = np.where(still, np.maximum(self._batch_peak_pa,
                                                                     p.reshape(len(p), -1).max(axis=1)),
                                                   self._batch_peak_pa)
                    self._samples.append((np.array(p, dtype=float), still))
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
        self.episode_strict += strict.cpu().tolist()
        self.episode_outcome += [OUTCOMES[i] for i in reason.cpu().tolist()]
        self.episode_peak_pa += self._batch_peak_pa[:t].tolist()
        self._count_pressure_cycles(t)
        for i, name in enumerate(OUTCOMES):
            self.counts[name] += int((reason == i).sum())
        f = self._first[:t]
        timed = paper & (f > 0)
        self.times_s += f[timed].tolist()
        self.episode_time_s += [x if ok else None for x, ok in zip(f.cpu().tolist(), timed.cpu().tolist())]
        self.episodes += t
        self.unscored_failures += self._batch_unscored
        if self._batch_unscored and self._print_before is not None:
            print(f"[exudyn] {self._batch_unscored} more solver failure(s) in this batch, of worlds whose scored "
                  "episode had ended (not scored)", file=sys.stderr)


    def _count_pressure_cycles(self, take: int) -> None:
        """Rainflow cycles above :data:`PRESSURE_CYCLE_RANGE_PA` of every chamber over each scored episode's
        samples (the control-period ends while it ran), per function and per episode (all chambers)."""
        if not self._samples:
            return
        p = np.stack([s[0] for s in self._samples])  # (T, N, 2, 6)
        still = np.stack([s[1] for s in self._samples])  # (T, N)
        for i in range(take):
            series = p[still[:, i], i]  # (T_i, 2, 6)
            per_fn = np.array([sum(count_cycles(series[:, c, j], PRESSURE_CYCLE_RANGE_PA) for c in range(2))
                               for j in range(6)])
            self.pressure_cycles += per_fn
            self.episode_pressure_cycles.append(float(per_fn.sum()))


def energy_per_log_interval(energy_j, loaded, level: float = 0.95, resamples: int = 2000,
                            seed: int = 0) -> list[float] | None:
    """Percentile-bootstrap interval (J) of the energy per loaded log, ``sum(energy) / sum(loaded)``, resampling
    the episodes (``energy_j``: each episode's hydraulic energy, ``loaded``: whether it loaded its log by the paper
    criterion); resamples without a loaded log are dropped. Seeded, so a report recomputes the same interval.
    None with no loaded log."""
    e = np.asarray(energy_j, dtype=float)
    ok = np.asarray(loaded, dtype=float)
    if e.size == 0 or ok.sum() == 0:
        return None
    idx = np.random.default_rng(seed).integers(0, e.size, size=(resamples, e.size))
    logs = ok[idx].sum(axis=1)
    ratios = e[idx].sum(axis=1)[logs > 0] / logs[logs > 0]
    tail = 50.0 * (1.0 - level)
    return [float(np.percentile(ratios, tail)), float(np.percentile(ratios, 100.0 - tail))]


@dataclass
class EpisodeResult:
    """The scored episodes of a :func:`run_episodes` call (see the module docstring); :meth:`to_dict` is the result
    schema every evaluator writes. Per-episode lists are in play order."""

    episodes: int
    episode_steps: int
    control_dt_s: float
    paper: int  #: episodes that succeeded by the paper criterion
    strict: int  #: episodes that succeeded by the strict criterion
    failure_reasons: dict[str, int]  #: scored episodes per outcome of :data:`OUTCOMES`
    solver_failure_reasons: dict[str, int]  #: first line of each scored solver failure → count
    unscored_solver_failures: int  #: solver failures after a scored episode's end or of unscored worlds
    times_to_success_s: list[float]  #: time to the first paper success of each episode that ended as one
    hydraulic: bool  #: chamber pressures (and the pump energy, where reported) were measured
    hydraulic_energy_j: float | None  #: pump energy of the scored episodes; None: not measured or not reported
    peak_pressure_pa: np.ndarray | None  #: (2, 6) highest chamber pressures A/B per function; None: not measured
    episode_success_paper: list[bool]
    episode_success_strict: list[bool]
    episode_outcome: list[str]
    episode_time_to_success_s: list[float | None]
    episode_energy_j: list[float] | None  #: None where :attr:`hydraulic_energy_j` is
    episode_peak_pressure_pa: list[float] | None  #: None where :attr:`peak_pressure_pa` is
    wall_time_s: float
    traces: dict | None = field(default=None, repr=False)  #: first batch's traces (``traces=True``)
    relief_pressure_pa: float | None = None  #: the relief setting the arrivals count against; None: not counted
    relief_arrivals: np.ndarray | None = None  #: (6,) chamber arrivals at relief per function (:class:`EpisodeScorer`)
    #: (6,) rainflow cycles of the chamber pressures with a range above :data:`PRESSURE_CYCLE_RANGE_PA` per function
    pressure_cycles: np.ndarray | None = None
    episode_pressure_cycles: list[float] | None = None  #: each episode's cycles (all chambers)

    @property
    def success_rate_paper(self) -> float:
        return self.paper / self.episodes

    @property
    def success_rate_strict(self) -> float:
        return self.strict / self.episodes

    @property
    def solver_failures(self) -> int:
        """Scored episodes ended by a solver failure."""
        return self.failure_reasons[SOLVER_FAILURE]

    @property
    def mean_time_to_success_s(self) -> float | None:
        t = self.times_to_success_s
        return sum(t) / len(t) if t else None

    @property
    def simulated_s(self) -> float:
        return self.episodes * self.episode_steps * self.control_dt_s

    def energy_per_loaded_log(self) -> tuple[float | None, list[float] | None]:
        """Hydraulic energy per loaded log (paper criterion, J) and its bootstrap 95 % interval
        (:func:`energy_per_log_interval`); None without energy or without a loaded log."""
        if self.hydraulic_energy_j is None or not self.paper:
            return None, None
        return (self.hydraulic_energy_j / self.paper,
                energy_per_log_interval(self.episode_energy_j, self.episode_success_paper))

    def to_dict(self) -> dict:
        """The result schema: counts, rates with Wilson 95 % intervals, outcomes, solver failures, time to success,
        peak pressures and energy per loaded log (None where not measured), wall time and real-time factor."""
        per_log, per_log_ci = self.energy_per_loaded_log()
        peak, wall = self.peak_pressure_pa, self.wall_time_s
        return {
            "episodes": self.episodes, "episode_steps": self.episode_steps,
            "success_rate_paper": self.success_rate_paper, "success_rate_strict": self.success_rate_strict,
            "ci95_paper": list(wilson_interval(self.paper, self.episodes)),
            "ci95_strict": list(wilson_interval(self.strict, self.episodes)),
            "mean_time_to_success_s": self.mean_time_to_success_s,
            "failure_reasons": dict(self.failure_reasons), "nan_resets": self.solver_failures,
            "solver_failures": self.solver_failures, "solver_failure_reasons": dict(self.solver_failure_reasons),
            "peak_pressure_pa": (None if peak is None else {f"{fn}_{ch}": float(peak[c, j])
                                                            for j, fn in enumerate(FUNCTIONS)
                                                            for c, ch in enumerate("AB")}),
            "peak_pressure_max_pa": None if peak is None else float(peak.max()),
            "hydraulic_energy_j": self.hydraulic_energy_j, "loaded_logs": self.paper,
            "hydraulic_energy_per_loaded_log_j": per_log, "ci95_hydraulic_energy_per_loaded_log_j": per_log_ci,
            "wall_time_s": wall, "simulated_s": self.simulated_s,
            "real_time_factor": self.simulated_s / wall if wall > 0 else None,
            **self.relief_dict(), **self.pressure_cycle_dict(),
        }

    def pressure_cycle_dict(self) -> dict:
        """``pressure_cycle_range_pa``, ``pressure_cycles`` (function → rainflow cycles of its two chambers above
        that range in the scored episodes), ``pressure_cycles_per_loaded_log`` (function → cycles / paper
        successes) and ``pressure_cycles_per_loaded_log_total``; None where the pressures were not measured or no
        log was loaded."""
        if self.pressure_cycles is None:
            return {"pressure_cycle_range_pa": None, "pressure_cycles": None, "pressure_cycles_per_loaded_log": None,
                    "pressure_cycles_per_loaded_log_total": None}
        cycles = {fn: float(n) for fn, n in zip(FUNCTIONS, self.pressure_cycles)}
        return {"pressure_cycle_range_pa": PRESSURE_CYCLE_RANGE_PA, "pressure_cycles": cycles,
                "pressure_cycles_per_loaded_log": ({fn: n / self.paper for fn, n in cycles.items()} if self.paper
                                                   else None),
                "pressure_cycles_per_loaded_log_total": (sum(cycles.values()) / self.paper if self.paper else None)}

    def relief_dict(self) -> dict:
        """``relief_pressure_pa``, ``relief_arrivals`` (function → arrivals of a chamber at relief in the scored
        episodes) and ``relief_arrivals_per_loaded_log`` (function → arrivals / paper successes; None without a
        loaded log); all None where the arrivals were not counted."""
        if self.relief_arrivals is None:
            return {"relief_pressure_pa": None, "relief_arrivals": None, "relief_arrivals_per_loaded_log": None}
        hits = {fn: int(n) for fn, n in zip(FUNCTIONS, self.relief_arrivals)}
        return {"relief_pressure_pa": self.relief_pressure_pa, "relief_arrivals": hits,
                "relief_arrivals_per_loaded_log": ({fn: n / self.paper for fn, n in hits.items()} if self.paper
                                                   else None)}


def reports_hydraulics(env) -> bool:
    """Whether the env's simulator reports chamber pressures and pump energy: an Exudyn world with hydraulic or FMU
    actuators (its config's actuation back-end is not ``ideal``) or a mujoco-warp world with hydraulic actuators."""
    if getattr(env.sim, "hydraulics", None) is not None:
        return True
    act = getattr(getattr(env.sim, "cfg", None), "actuation", None)
    return act is not None and act.backend != "ideal"


def relief_pressure_pa(env) -> float:
    """The relief setting of the crane's supply (Pa; the spec's :attr:`~fidelity.spec.ForwarderSpec.hydraulic_supply`,
    which the hydraulic back-ends of both simulators run on; an FMU function with a supply of its own is counted
    against the same setting)."""
    return float(crane_supply(env.spec).relief_pressure_pa)


def _host(x) -> np.ndarray:
    """A simulator reading (numpy array or torch tensor on any device) as a numpy array."""
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def _period_energy_j(env) -> np.ndarray | None:
    """(N,) pump energy of each world's last control period (J), or None where the simulator reports none."""
    energy = getattr(env.sim, "energy", None)
    e = None if energy is None else energy()
    return None if e is None else _host(e)


def _all_fresh(env) -> bool:
    """Whether every world of the env is at the start of an episode."""
    return bool((env.episode_length_buf == 0).all())


def run_episodes(env, actor: Callable, episodes: int, *, seed: int | None = None, reuse_fresh_worlds: bool = False,
                 hydraulic: bool | None = None, traces: bool = False,
                 progress: Callable[[EpisodeScorer], None] | None = None) -> EpisodeResult:
    """Play ``episodes`` scored episodes of ``env`` with ``actor`` in batches of ``env.num_envs`` worlds (see the
    module docstring) and return their :class:`EpisodeResult`.

    ``seed``: re-seed the env's generator at the first batch's ``env.reset`` (None: continue its stream).
    ``reuse_fresh_worlds``: a batch whose worlds are all at an episode start (a new env, or every world timed out in
    the last step) plays them as they are instead of calling ``env.reset()``, continuing the env's own draws.
    ``hydraulic``: read the chamber pressures and pump energy after every step (None: :func:`reports_hydraulics`).
    ``traces``: keep the first batch's traces in :attr:`EpisodeResult.traces`: ``p_gb`` (N, T, 3) grapple positions
    of every world before each step, ``qpos`` (T, nq) of world 0 before each step (None where the simulator has no
    qpos), ``pressures`` (T − 1, 2, 6) Pa of world 0 after each step but the last (None without ``hydraulic``) and
    ``dt``. ``progress``: called with the :class:`EpisodeScorer` after each batch."""
    n, T = env.num_envs, env.max_episode_length
    hydraulic = reports_hydraulics(env) if hydraulic is None else hydraulic
    reset_actor = getattr(actor, "reset", None)
    energy_ok = hydraulic
    trace: dict = {"dt": env.cfg.control_dt_s}
    t0 = time.time()
    relief = relief_pressure_pa(env) if hydraulic else None
    with torch.inference_mode(), EpisodeScorer(env, relief) as score:
        while score.episodes < episodes:
            first = score.episodes == 0
            if (first and seed is not None) or not (reuse_fresh_worlds and _all_fresh(env)):
                obs = env.reset(seed if first else None)
            else:
                obs = env.get_observations()
            if reset_actor is not None:
                reset_actor(torch.ones(n, dtype=torch.bool, device=env.device))
            record = traces and first
            p_gb, qpos, press = [], [], []
            score.start_batch(min(n, episodes - score.episodes))
            seen = getattr(env, "last_outcome", None)
            for k in range(T):
                if record:
                    p_gb.append(env.sim.state().p_gb.detach().cpu().numpy().copy())
                    if hasattr(env.sim, "qpos"):
                        qpos.append(np.asarray(env.sim.qpos()[0].detach().cpu().numpy(), dtype=np.float64).copy())
                obs, _, done, extras = env.step(actor(obs))
                p = ej = None
                if hydraulic:
                    p = _host(env.sim.pressures())
                    if record and k < T - 1:  # the last step's state is the next episode's reset state
                        press.append(np.array(p[0], dtype=np.float64))
                    ej = _period_energy_j(env)
                    energy_ok = energy_ok and ej is not None
                score.step(done, extras, energy_j=ej, pressures_pa=p)
                if reset_actor is not None:
                    out = getattr(env, "last_outcome", None)
                    if out is not seen:  # some episodes ended in this step
                        seen = out
                        reset_actor(done.bool())
            score.end_batch()
            if record:
                trace.update(p_gb=np.stack(p_gb, axis=1), qpos=np.stack(qpos) if qpos else None,
                             pressures=np.stack(press) if press else None)
            if progress is not None:
                progress(score)
    return EpisodeResult(
        episodes=score.episodes, episode_steps=T, control_dt_s=env.cfg.control_dt_s, paper=score.paper,
        strict=score.strict, failure_reasons=score.counts, solver_failure_reasons=score.failure_messages,
        unscored_solver_failures=score.unscored_failures, times_to_success_s=score.times_s, hydraulic=hydraulic,
        hydraulic_energy_j=score.energy_j if energy_ok else None,
        peak_pressure_pa=score.peak_pa if hydraulic else None,
        episode_success_paper=score.episode_paper, episode_success_strict=score.episode_strict,
        episode_outcome=score.episode_outcome, episode_time_to_success_s=score.episode_time_s,
        episode_energy_j=score.episode_energy_j if energy_ok else None,
        episode_peak_pressure_pa=score.episode_peak_pa if hydraulic else None,
        wall_time_s=time.time() - t0, traces=trace if traces else None, relief_pressure_pa=relief,
        relief_arrivals=score.relief_arrivals.copy() if hydraulic else None,
        pressure_cycles=score.pressure_cycles.copy() if hydraulic else None,
        episode_pressure_cycles=score.episode_pressure_cycles if hydraulic else None)
