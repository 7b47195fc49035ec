"""Start states recorded along scripted-oracle episodes, to restart training episodes from (an exploration aid).

Plain PPO through the paper's curriculum reaches the log and hovers over it with open jaws: it never finds the
grasp by random exploration within the budgets of docs/training.md. Restarting a share of the training
episodes from states the scripted oracle (:mod:`fidelity.oracle`) passed through — grapple over the log, jaws
closing, log lifted, log over the bunk — lets the learner meet the rewards of the later task phases early
("reset to demonstration states": Nair et al. 2018; the reverse curriculum of Florensa et al. 2017, which the
paper cites). The policy still learns from the rewards alone (random initial weights, no imitation loss); the
rest of the episodes start from the paper's reset distribution, and evaluation uses only that one.

A :class:`StartStates` holds full simulator states (qpos, qvel in the generated model's layout), the joint goals
and the task's per-episode trackers of every recorded step; it restores onto worlds of the same model and the
nominal scene only (a state recorded with one log does not fit another).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import torch

from fidelity.oracle import Oracle
from fidelity.task import TaskError
from infra.files import atomic_output


@dataclass
class StartStates:
    """M recorded states (machine frame, SI units). ``step``: the control step of its episode it was taken at."""

    qpos: torch.Tensor  # (M, nq)
    qvel: torch.Tensor  # (M, nv)
    goal: torch.Tensor  # (M, 7) joint goals of the active joints
    a_l: torch.Tensor  # (M,) running maximum of a_l so far
    reached: torch.Tensor  # (M,) bool
    grasped: torch.Tensor  # (M,) bool
    start_z: torch.Tensor  # (M,) height of the log centre at the episode's start, m
    step: torch.Tensor  # (M,) long

    def __post_init__(self) -> None:
        m = self.qpos.shape[0]
        if m == 0:
            raise TaskError("start states: none recorded (did the oracle load any log?)")
        for f in fields(self):
            t = getattr(self, f.name)
            if not isinstance(t, torch.Tensor) or t.shape[0] != m:
                raise TaskError(f"start states: field {f.name!r} must be a tensor with {m} rows")
        if self.goal.shape[1:] != (7,) or self.qpos.dim() != 2 or self.qvel.dim() != 2:
            raise TaskError("start states: qpos (M, nq), qvel (M, nv) and goal (M, 7) expected")
        if not (torch.isfinite(self.qpos).all() and torch.isfinite(self.qvel).all()):
            raise TaskError("start states: non-finite qpos/qvel")

    def __len__(self) -> int:
        return self.qpos.shape[0]

    def to(self, device: torch.device | str) -> StartStates:
        return StartStates(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def select(self, index: torch.Tensor) -> StartStates:
        return StartStates(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def phase(self, name: str) -> StartStates:
        """The states of one task phase: ``all``, or ``grasp`` — the tool point has come within the task's reach
        distance of the log but the log is not lifted yet (descending, aligning, closing: where PPO from random
        weights stalls, hovering over the log with open jaws)."""
        if name == "all":
            return self
        if name == "grasp":
            return self.select(self.reached & ~self.grasped)
        raise TaskError(f"unknown start-state phase {name!r}; choose 'all' or 'grasp'")

    def check_model(self, nq: int, nv: int) -> None:
        if self.qpos.shape[1] != nq or self.qvel.shape[1] != nv:
            raise TaskError(f"start states were recorded on a model with nq={self.qpos.shape[1]}, "
                            f"nv={self.qvel.shape[1]}; this model has nq={nq}, nv={nv}")

    def save(self, path: Path) -> None:
        with atomic_output(path) as tmp:  # a run killed mid-write keeps the previous file
            torch.save({f.name: getattr(self, f.name).cpu() for f in fields(self)}, tmp)

    @staticmethod
    def load(path: Path) -> StartStates:
        """Read a file written by :meth:`save` (tensors only: ``weights_only=True``) and validate it."""
        path = Path(path)
        if not path.is_file():
            raise TaskError(f"start states file {path} does not exist")
        data = torch.load(path, map_location="cpu", weights_only=True)
        names = {f.name for f in fields(StartStates)}
        if not isinstance(data, dict) or set(data) != names:
            raise TaskError(f"{path} is not a start-states file (needs exactly the keys {sorted(names)})")
        return StartStates(**data)


def record_start_states(env, episodes: int, every: int = 3, successful_only: bool = True,
                        progress: bool = True) -> tuple[StartStates, dict]:
    """Run the memoryless scripted oracle in ``env`` (a nominal-scene :class:`fidelity.env.LogLoadingEnv`) for
    ``episodes`` episodes and keep the state of every ``every``-th control step of the episodes that ended in
    strict success (all of them with ``successful_only=False``), up to the step the log first reaches the target
    (paper criterion). Returns the states and recording statistics."""
    if not env.randomization.is_nominal:
        raise TaskError("start states are recorded (and restored) on the nominal scene only")
    if every <= 0 or episodes <= 0:
        raise TaskError("episodes and every must be positive")
    n_env, dev = env.num_envs, env.device
    oracle = Oracle(n_env, dev, env.spec, env.cfg.control_dt_s, memoryless=True)
    everyone = torch.ones(n_env, dtype=torch.bool, device=dev)
    kept: list[StartStates] = []
    n = n_ok = 0
    while n < episodes:
        env.reset()
        oracle.reset(everyone)
        rows: list[StartStates] = []
        before_goal: list[torch.Tensor] = []
        at_goal = torch.zeros(n_env, dtype=torch.bool, device=dev)
        for k in range(env.max_episode_length):
            env.step(oracle.act(env.sim.state()))
            if k == env.max_episode_length - 1:  # this step's state is already reset
                break
            # states once the log has reached the target teach nothing new (the oracle is done): not recorded
            at_goal |= env.task.success_paper(env.sim.state())
            if k % every == 0:
                t = env.task
                before_goal.append(~at_goal)
                rows.append(StartStates(
                    qpos=env.sim.qpos(), qvel=env.sim.qvel(), goal=env.goal.clone(), a_l=t.a_l.clone(),
                    reached=t.reached.clone(), grasped=t.grasped.clone(), start_z=t.start_z.clone(),
                    step=torch.full((n_env,), k + 1, dtype=torch.long, device=dev)))
        take = torch.zeros(n_env, dtype=torch.bool, device=dev)
        take[: min(n_env, episodes - n)] = True
        ok = env.last_outcome["success_strict"] & take
        keep = (ok if successful_only else take).repeat(len(rows)) & torch.cat(before_goal)
        stacked = StartStates(**{f.name: torch.cat([getattr(r, f.name) for r in rows]) for f in fields(StartStates)})
        if bool(keep.any()):
            kept.append(stacked.select(keep))
        n += int(take.sum())
        n_ok += int(ok.sum())
        if progress:
            print(f"start states: {n}/{episodes} oracle episodes, {n_ok} loaded", flush=True)
    if not kept:
        raise TaskError(f"the oracle loaded none of {n} logs: no start states to record")
    states = StartStates(**{f.name: torch.cat([getattr(s, f.name) for s in kept]) for f in fields(StartStates)})
    return states, {"episodes": n, "oracle_success_strict": n_ok / n, "states": len(states), "every": every,
                    "successful_only": successful_only}
