"""A sampler that proposes only setups the study does not hold yet (the space is discrete:
TPE alone re-proposes a setup it likes, 24 % of the asks of a 1500-trial demo sweep).

Why avoid the repeat rather than reuse its result: a repeat told its value again (optuna's
COMPLETE) is one more observation at that point, so TPE's density of good setups l(x) gets
a second kernel there and proposes it yet more often, which is how the repeats grow with the
study. A PRUNED repeat is no better in optuna 5: TPE reads COMPLETE and PRUNED trials, ranks
a pruned trial without intermediate values after every complete one (in the density of bad
setups g(x): a good setup would repel the search) and counts it towards its startup trials.
FAIL trials are ignored by TPE, NSGA-II and the intersection search space. So: the proposal
of the study's sampler is checked against the setups held (``setups.py``); a held one is
asked again (``RETRIES`` times: TPE draws fresh candidates each time), then replaced by the
nearest free setup on the grid (normalised steps, ties at random), which is where TPE wanted
to look. Only a race between workers (both proposing one setup at once) or an
exhausted space makes a duplicate trial; the objective then stores it FAIL with
``duplicate_of``, which the samplers ignore.

Every parameter is proposed jointly (the whole space is the relative search space): what is
not sampled relatively by the study's sampler (its startup trials, univariate TPE, random) is
drawn from its ``sample_independent`` here, so the check sees the whole setup.
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Sequence
from typing import Any

from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler
from optuna.study import Study
from optuna.trial import FrozenTrial, TrialState

from .setups import Key, Setups, grid_index, grid_key, grid_value
from .space import Space

RETRIES = 1  # asks of the study's sampler after a held proposal, before the nearest free one
# (benchmarks/sweep.py, demo space, 20 seeds: 0, 1 and 3 retries reach the best setup found
# in 128, 119 and 126 distinct setups on average, the old loop in 139; all within seed noise)


class DistinctSampler(BaseSampler):
    """Wraps the study's sampler; see the module docstring."""

    def __init__(self, base: BaseSampler, space: Space, seed: int | None = None):
        self.base = base
        self.dists = space.distributions()
        self.size = space.size()
        self.sizes = {n: len(space.grid_values(n)) for n in self.dists}
        self.setups = Setups(self.dists)
        self._rng = random.Random(seed)
        self.n_retried = 0  # proposals asked again (this process)
        self.n_moved = 0  # proposals moved to the nearest free setup

    def infer_relative_search_space(self, study: Study, trial: FrozenTrial
                                    ) -> dict[str, BaseDistribution]:
        return dict(self.dists)

    def sample_relative(self, study: Study, trial: FrozenTrial,
                        search_space: dict[str, BaseDistribution]) -> dict[str, Any]:
        held = self.setups.held(study.get_trials(deepcopy=False), exclude=trial.number)
        params = self._propose(study, trial)
        if len(held) >= self.size:  # exhausted: the objective marks the duplicate
            return params
        for _ in range(RETRIES):
            if grid_key(params, self.dists) not in held:
                return params
            self.n_retried += 1
            params = self._propose(study, trial)
        if grid_key(params, self.dists) not in held:
            return params
        self.n_moved += 1
        return self._nearest_free(params, held)

    def sample_independent(self, study: Study, trial: FrozenTrial, param_name: str,
                           param_distribution: BaseDistribution) -> Any:
        return self.base.sample_independent(study, trial, param_name, param_distribution)

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        self.base.before_trial(study, trial)

    def after_trial(self, study: Study, trial: FrozenTrial, state: TrialState,
                    values: Sequence[float] | None) -> None:
        self.base.after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        self.base.reseed_rng()
        self._rng.seed()

    # -- helpers ---------------------------------------------------------------------------
    def _propose(self, study: Study, trial: FrozenTrial) -> dict[str, Any]:
        """One whole setup from the study's sampler, on the grid."""
        space = self.base.infer_relative_search_space(study, trial)
        params = dict(self.base.sample_relative(study, trial, space)) if space else {}
        out = {}
        for name, dist in self.dists.items():
            if name in params:
                value = params[name]
            elif dist.single():
                value = dist.low
            else:
                value = self.base.sample_independent(study, trial, name, dist)
            out[name] = grid_value(grid_index(value, dist), dist)
        return out

    def _nearest_free(self, params: dict[str, Any], held: dict[Key, int]) -> dict[str, Any]:
        """The free setup nearest to ``params`` (a step of a parameter with n values costs
        1/(n-1): the unit cube TPE works in); Dijkstra over the grid, ties at random."""
        names = sorted(self.dists)
        sizes = [self.sizes[n] for n in names]
        cost = [1.0 / (s - 1) if s > 1 else 0.0 for s in sizes]
        start = tuple(grid_index(params[n], self.dists[n]) for n in names)
        taken = {tuple(i for _, i in key) for key in held}
        heap = [(0.0, self._rng.random(), start)]
        seen = {start}
        while heap:
            dist, _, node = heapq.heappop(heap)
            if node not in taken:
                return {n: grid_value(i, self.dists[n]) for n, i in zip(names, node,
                                                                       strict=True)}
            for k, size in enumerate(sizes):
                for step in (-1, 1):
                    j = node[k] + step
                    if 0 <= j < size:
                        nb = node[:k] + (j,) + node[k + 1:]
                        if nb not in seen:
                            seen.add(nb)
                            heapq.heappush(heap, (dist + cost[k], self._rng.random(), nb))
        return params  # every setup held (not reached: the caller checks the size)
