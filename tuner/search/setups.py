"""Which setups a study holds. A setup is a point of the space's discrete grid, compared by
its grid indices (never by float equality: 8.5 g and 8.500000000000002 g are one setup).

A trial that asks for a setup another trial already holds (finished, or in simulation on
another worker) is a duplicate: it carries the user attr ``duplicate_of`` (that trial's
number), is stored FAIL and is never simulated (``distinct.py`` says why FAIL). Keys of
finished trials are cached: a study of thousands of trials is read once per trial, not
recomputed.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from optuna.distributions import (
    BaseDistribution,
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.trial import FrozenTrial, TrialState

DUPLICATE_ATTR = "duplicate_of"
#: a setup is held by a trial in these states (a FAIL one, interrupted or killed, has no result)
HOLDING = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)

Key = tuple[tuple[str, Any], ...]


def grid_index(value: Any, dist: BaseDistribution) -> Any:
    """The value's index on the distribution's grid (a continuous value stands for itself)."""
    if isinstance(dist, (IntDistribution, FloatDistribution)) and dist.step is not None:
        return round((value - dist.low) / dist.step)
    if isinstance(dist, CategoricalDistribution):
        return dist.choices.index(value)
    return value


def grid_value(index: int, dist: IntDistribution | FloatDistribution) -> int | float:
    """The grid point ``index`` of a stepped distribution, without float noise."""
    if isinstance(dist, IntDistribution):
        return int(dist.low + index * dist.step)
    return round(dist.low + index * dist.step, 9)


def grid_key(params: dict[str, Any], distributions: dict[str, BaseDistribution]) -> Key:
    """The setup of a parameter set, by grid index, in name order."""
    return tuple((n, grid_index(params[n], distributions[n])) for n in sorted(params))


def key_of(trial: FrozenTrial) -> Key:
    return grid_key(trial.params, trial.distributions)


def is_duplicate(trial: FrozenTrial) -> bool:
    """A trial that asked again for a setup the study holds (not simulated)."""
    return DUPLICATE_ATTR in trial.user_attrs


def unique(trials: Iterable[FrozenTrial]) -> list[FrozenTrial]:
    """The first trial (lowest number) of each setup, in the given order; duplicates out (a
    study written before duplicates were marked may hold one setup in several trials).
    Trials without parameters are kept: they are no setup."""
    trials = [t for t in trials if not is_duplicate(t)]
    first: dict[Key, int] = {}
    for t in sorted(trials, key=lambda t: t.number):
        first.setdefault(key_of(t), t.number)
    return [t for t in trials if not t.params or first[key_of(t)] == t.number]


class Setups:
    """The setups held by the trials of one study of a space with parameters ``names``.

    Finished trials no longer change: each is read once (its setup, whether it holds it),
    and a study's trial list, which only grows, is read from the first trial not finished
    at the last call (a list that does not continue the last one is read from its start).
    A call costs a look at the trials from there and a copy of the setups held, not a read
    of every trial (``held`` was 0.74 ms a call at 600 trials, three calls a trial). Every
    call passes every trial of one study (``get_trials``): what was read stays held."""

    def __init__(self, names: Iterable[str]):
        self.names = frozenset(names)
        self._keys: dict[int, Key | None] = {}  # finished trials (they no longer change)
        self._done: dict[Key, int] = {}  # setups held by finished trials: the lowest number
        self._done_ids: set[int] = set()  # the finished trials read
        self._done_numbers: set[int] = set()  # ... by number, those that hold a setup
        self._n_done_tried = 0  # ... that tried a setup (not a duplicate)
        self._prefix: tuple[int, int] = (0, -1)  # leading finished trials: count, last id

    def key(self, trial: FrozenTrial) -> Key | None:
        """The trial's setup, or None while it has not every parameter of the space."""
        if trial._trial_id in self._keys:
            return self._keys[trial._trial_id]
        key = key_of(trial) if self.names <= trial.params.keys() else None
        if trial.state.is_finished():
            self._keys[trial._trial_id] = key
        return key

    def _read(self, trials: Iterable[FrozenTrial]) -> list[FrozenTrial]:
        """Takes in the finished trials not read yet; returns the unfinished ones."""
        trials = trials if isinstance(trials, list) else list(trials)
        n, last = self._prefix
        if not (n <= len(trials) and (n == 0 or trials[n - 1]._trial_id == last)):
            n = 0  # another list: read from its start (a trial read once is not read again)
        live = []
        for t in trials[n:]:
            if t._trial_id in self._done_ids:
                continue
            if not t.state.is_finished():
                live.append(t)
                continue
            self._done_ids.add(t._trial_id)
            if is_duplicate(t):
                continue
            self._n_done_tried += 1
            key = self.key(t) if t.state in HOLDING else None
            if key is not None:
                self._done_numbers.add(t.number)
                if key not in self._done or t.number < self._done[key]:
                    self._done[key] = t.number
        while n < len(trials) and trials[n]._trial_id in self._done_ids:
            n += 1
        self._prefix = (n, trials[n - 1]._trial_id if n else -1)
        return live

    def held(self, trials: Iterable[FrozenTrial], exclude: int | None = None
             ) -> dict[Key, int]:
        """Setups held (result or simulation under way): key -> the lowest trial number."""
        trials = trials if isinstance(trials, list) else list(trials)
        live = self._read(trials)
        if exclude in self._done_numbers:  # a finished trial left out: read them all
            return self._holding({}, trials, exclude)
        return self._holding(dict(self._done), live, exclude)

    def tried(self, trials: Iterable[FrozenTrial]) -> int:
        """Trials that tried a setup, finished or running (duplicates are not)."""
        live = self._read(trials)
        return self._n_done_tried + sum(t.state == TrialState.RUNNING and not is_duplicate(t)
                                        for t in live)

    def _holding(self, out: dict[Key, int], trials: Iterable[FrozenTrial],
                 exclude: int | None) -> dict[Key, int]:
        """``out`` with the setups the ``trials`` hold (the lowest number of each)."""
        for t in trials:
            if t.state not in HOLDING or t.number == exclude or is_duplicate(t):
                continue
            key = self.key(t)
            if key is not None and (key not in out or t.number < out[key]):
                out[key] = t.number
        return out

    def owner(self, trials: Iterable[FrozenTrial], trial: FrozenTrial | Any) -> int | None:
        """The number of another trial holding this trial's setup, or None."""
        key = grid_key(trial.params, trial.distributions)
        return self.held(trials, exclude=trial.number).get(key)
