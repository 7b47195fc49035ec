"""Progress bars of the fine-tuning run's phases (tqdm on stderr; ``--no-progress`` turns them off)."""

from __future__ import annotations

from tqdm import tqdm


class StepProgress:
    """An env whose every ``step`` advances a tqdm bar; all other attributes are the wrapped env's."""

    def __init__(self, env, bar: tqdm) -> None:
        self._env, self._bar = env, bar

    def step(self, actions):
        result = self._env.step(actions)
        self._bar.update(1)
        return result

    def __getattr__(self, name: str):
        return getattr(self._env, name)


def bar(total: int, desc: str, unit: str, enabled: bool = True) -> tqdm:
    """A tqdm bar on stderr (``enabled`` False: a disabled one, whose updates do nothing)."""
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled)
