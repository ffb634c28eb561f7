"""No setup simulated twice (issue 13): setups compared on the grid, the sampler that avoids
held setups, duplicates marked and never evaluated (also between two processes racing on one
journal), the budget counting setups, reports listing each setup once. A stand-in
evaluation (no simulation) keeps these fast."""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import Counter
from pathlib import Path

import optuna
import pytest
from optuna.distributions import FloatDistribution, IntDistribution
from optuna.trial import TrialState, create_trial

from tuner.search import Options, prepare, run
from tuner.search.distinct import DistinctSampler
from tuner.search.objective import DuplicateSetupError, Objective
from tuner.search.report import counts, counts_text, ranked, summarize, table
from tuner.search.runner import open_study
from tuner.search.setups import DUPLICATE_ATTR, Setups, grid_key, key_of, unique
from tuner.search.storage import open_storage, setup_lock

STUDY = """
[study]
name = "tiny"
[space]
primary_added_mass_g = {{ low = 10.0, high = 11.0, step = 0.5 }}
preload_half_turns = {{ low = 2, high = 4 }}
[sampler]
kind = "{sampler}"
seed = 3
n_startup_trials = 3
[budget]
trials = {trials}
top = 9
"""
SPACE = 9  # 3 x 3 setups


def setup(ps) -> tuple[float, int]:
    return ps.setup["fingers"]["added_mass_g"][0], ps.setup["clutch"]["preload_half_turns"]


class Counting:
    """A stand-in evaluation that counts what it was asked for (best at 10.5 g, 3 turns)."""

    def __init__(self):
        self.calls: Counter = Counter()

    def __call__(self, ps) -> dict[str, float]:
        g, p = setup(ps)
        self.calls[(g, p)] += 1
        return {"et_1320ft_s": 4.4 + 0.01 * abs(g - 10.5) + 0.02 * abs(p - 3)}


def write(tmp_path: Path, trials: int, sampler: str = "tpe") -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(STUDY.format(trials=trials, sampler=sampler))
    return path


def sweep(path: Path, out: Path, evaluate: Counting, **opts):
    ctx = prepare(path, Options(output=out, progress=False, **opts), evaluate=evaluate)
    result = run(ctx)
    return ctx, result, open_study(ctx)


def test_setups_compare_on_the_grid_not_by_float_equality():
    dists = {"g": FloatDistribution(8.0, 22.0, step=0.5), "p": IntDistribution(0, 8)}
    assert grid_key({"g": 8.5, "p": 3}, dists) == grid_key({"g": 8.500000000000002, "p": 3},
                                                           dists) == (("g", 1), ("p", 3))
    assert grid_key({"g": 9.0, "p": 3}, dists) != grid_key({"g": 8.5, "p": 3}, dists)


def _trial(g: float, p: int, value: float = 4.0, state=TrialState.COMPLETE, **attrs):
    dists = {"primary_added_mass_g": FloatDistribution(10.0, 11.0, step=0.5),
             "preload_half_turns": IntDistribution(2, 4)}
    return create_trial(state=state, value=value if state == TrialState.COMPLETE else None,
                        params={"primary_added_mass_g": g, "preload_half_turns": p},
                        distributions=dists,
                        user_attrs={"run": {}, **attrs} if state == TrialState.COMPLETE
                        else attrs,
                        constraints={"limits": 0.0} if state == TrialState.COMPLETE else None)


def test_reports_list_each_setup_once_and_count_duplicates_apart(tmp_path):
    ctx = prepare(write(tmp_path, 9), Options(output=tmp_path / "out", progress=False),
                  evaluate=Counting())  # also the baseline's evaluation (summarize)
    st = optuna.create_study()
    # a study of the old code: one setup in three COMPLETE trials (float noise in one)
    for t in (_trial(10.5, 3, 4.40), _trial(10.0, 2, 4.45), _trial(10.5, 3, 4.40),
              _trial(10.500000000000002, 3, 4.40),
              _trial(10.0, 2, state=TrialState.FAIL, **{DUPLICATE_ATTR: 1}),
              _trial(11.0, 4, state=TrialState.FAIL)):  # a worker that died
        st.add_trial(t)
    assert [t.number for t in unique(st.trials)] == [0, 1, 5]
    assert [t.number for t in ranked(st)] == [0, 1]
    n = counts(st)
    assert (n["n_trials"], n["n_feasible"], n["n_failed"], n["n_duplicates"]) == (6, 4, 1, 1)
    assert "1 failed, 1 duplicate (asked again, not simulated)" in counts_text(n)
    summary = summarize(ctx, st, 0.0)
    assert [e["trial"] for e in summary["top"]] == [0, 1]
    assert (summary["n_setups"], summary["space_setups"], summary["exhausted"]) == (2, 9, False)
    assert len(table(summary).splitlines()) == 1 + 2


def test_budget_counts_distinct_setups_each_evaluated_once(tmp_path):
    evaluate = Counting()
    ctx, result, st = sweep(write(tmp_path, 7), tmp_path / "out", evaluate)
    assert sum(evaluate.calls.values()) == len(evaluate.calls) == 7
    assert len({key_of(t) for t in st.trials if t.state == TrialState.COMPLETE}) == 7
    assert result.n_new == 7 and not ctx.notes


@pytest.mark.parametrize("sampler", ["tpe", "random"])
def test_a_budget_over_the_space_ends_saying_it_is_exhausted(tmp_path, sampler):
    evaluate = Counting()
    ctx, result, st = sweep(write(tmp_path, 20, sampler), tmp_path / "out", evaluate)
    assert sorted(evaluate.calls) == [(g, p) for g in (10.0, 10.5, 11.0) for p in (2, 3, 4)]
    assert set(evaluate.calls.values()) == {1}
    assert len(st.trials) == SPACE and result.n_duplicates == 0
    assert ctx.notes == ["the space is exhausted: all 9 of its setups tried (the budget "
                         "asked for 20)"]
    summary = summarize(ctx, st, 0.0)
    assert summary["exhausted"] and summary["n_setups"] == 9
    assert len(summary["top"]) == 9
    # a rerun has nothing left to try and says so again
    evaluate2 = Counting()
    ctx, result, _ = sweep(write(tmp_path, 20, sampler), tmp_path / "out", evaluate2)
    assert not evaluate2.calls and result.n_new == 0 and "exhausted" in ctx.notes[0]


def test_a_resumed_sweep_evaluates_none_of_the_first_runs_setups(tmp_path):
    evaluate = Counting()
    sweep(write(tmp_path, 4), tmp_path / "out", evaluate)
    first = set(evaluate.calls)
    assert len(first) == 4
    evaluate2 = Counting()
    _, result, st = sweep(write(tmp_path, 4), tmp_path / "out", evaluate2, trials=8)
    assert not first & set(evaluate2.calls) and sum(evaluate2.calls.values()) == 4
    assert result.n_new == 4 and len(unique(st.trials)) == len(st.trials) == 8


class Stuck(optuna.samplers.BaseSampler):
    """A sampler that proposes one setup, again and again (a TPE sure of its best)."""

    def infer_relative_search_space(self, study, trial):
        return {}

    def sample_relative(self, study, trial, search_space):
        return {}

    def sample_independent(self, study, trial, name, dist):
        return 10.5 if name == "primary_added_mass_g" else 3


def test_a_proposal_held_already_moves_to_the_nearest_free_setup(tmp_path):
    ctx = prepare(write(tmp_path, 9), Options(output=tmp_path / "out", progress=False))
    sampler = DistinctSampler(Stuck(), ctx.space, seed=0)
    st = optuna.create_study(sampler=sampler)
    evaluate = Counting()
    st.optimize(Objective(ctx.study, ctx.space, ctx.metric, evaluate), n_trials=SPACE)
    first, second = (tuple(st.trials[k].params.values()) for k in (0, 1))
    assert first == (10.5, 3)
    # one step of one parameter: 0.5 g (of 3 values) or one half-turn (of 3 values)
    assert sorted([abs(second[0] - 10.5) / 0.5, abs(second[1] - 3)]) == [0, 1]
    assert len(evaluate.calls) == SPACE and set(evaluate.calls.values()) == {1}
    assert sampler.n_moved == SPACE - 1
    # the space is exhausted: the proposal is a duplicate, stored FAIL, never evaluated
    st.optimize(Objective(ctx.study, ctx.space, ctx.metric, evaluate), n_trials=1,
                catch=(DuplicateSetupError,))
    last = st.trials[-1]
    assert last.state == TrialState.FAIL and last.user_attrs[DUPLICATE_ATTR] == 0
    assert "run" not in last.user_attrs and sum(evaluate.calls.values()) == SPACE


def _racer(study_path: str, out: str, seed: int, log: str) -> None:
    """One of two processes asking a plain random sampler (repeats galore) for setups."""
    ctx = prepare(study_path, Options(output=Path(out), progress=False, study_name="tiny"))
    storage = open_storage(None, Path(out))
    st = optuna.load_study(study_name="tiny", storage=storage,
                           sampler=optuna.samplers.RandomSampler(seed=seed))

    def evaluate(ps):
        with open(log, "a") as fh:  # one short append per evaluation
            fh.write(f"{setup(ps)}\n")
        return {"et_1320ft_s": 4.4}

    obj = Objective(ctx.study, ctx.space, ctx.metric, evaluate,
                    lock=setup_lock(storage, "tiny"))
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    st.optimize(obj, n_trials=15, catch=(DuplicateSetupError,))


def test_two_processes_on_one_journal_never_evaluate_one_setup_twice(tmp_path):
    path, out, log = write(tmp_path, 9), tmp_path / "out", tmp_path / "evaluated.txt"
    optuna.create_study(study_name="tiny", storage=open_storage(None, out))
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_racer, args=(str(path), str(out), seed, str(log)))
             for seed in (1, 1)]  # the same seed: the same proposals, at the same time
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    evaluated = Counter(log.read_text().splitlines())
    assert evaluated and set(evaluated.values()) == {1}, evaluated
    trials = open_study(prepare(path, Options(output=out, study_name="tiny"))).trials
    dups = [t for t in trials if DUPLICATE_ATTR in t.user_attrs]
    assert len(dups) + len(evaluated) == len(trials) == 30
    held = Setups(["primary_added_mass_g", "preload_half_turns"]).held(trials)
    for t in dups:
        assert t.state == TrialState.FAIL and "run" not in t.user_attrs
        assert held[key_of(t)] == t.user_attrs[DUPLICATE_ATTR]
    assert os.path.exists(f"{out / 'journal.log'}.setups.flock")


def test_the_setup_lock_fits_the_storage(tmp_path):
    journal = open_storage(None, tmp_path / "j")
    with setup_lock(journal, "s")() as lock:
        assert lock._path == f"{tmp_path / 'j' / 'journal.log'}.setups.flock"
    sqlite = open_storage(f"sqlite:///{tmp_path / 't.db'}", tmp_path)
    with setup_lock(optuna.storages.get_storage(sqlite), "s")() as lock:  # as in a study
        assert lock._path == f"{tmp_path / 't.db'}.setups.flock"
    with setup_lock(optuna.storages.InMemoryStorage(), "s")() as lock:
        assert lock is None


def _held_ref(trials, names, exclude=None) -> dict:
    """What ``Setups.held`` answers, read from every trial (the rule, without its cache)."""
    out: dict = {}
    for t in trials:
        if (t.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)
                and t.number != exclude and DUPLICATE_ATTR not in t.user_attrs
                and set(names) <= t.params.keys()):
            k = key_of(t)
            out[k] = min(out.get(k, t.number), t.number)
    return out


def _tried_ref(trials) -> int:
    return sum(DUPLICATE_ATTR not in t.user_attrs for t in trials
               if t.state != TrialState.WAITING)


def test_the_setups_read_once_answer_as_the_whole_study_read_again():
    """``Setups`` reads a finished trial once and the list from its first unfinished trial:
    at every step of a study whose trials finish out of order, as COMPLETE, PRUNED or FAIL,
    some duplicates, some without every parameter, its first trial running for most of it,
    it answers what reading every trial answers, with a trial left out too (also a finished
    one). Control: the steps hold what a cache that missed a change would get wrong."""
    import random

    names = ["a", "b"]
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    rng = random.Random(7)
    setups = Setups(names)
    first = study.ask()  # running until step 300: the list's first trial is unfinished
    for n in names:
        first.suggest_int(n, 0, 2)
    running: list[optuna.Trial] = []
    out_of_order = live_only = finished_left_out = 0
    for step in range(400):
        if step == 300:
            study.tell(first, 1.0)
        elif running and (len(running) > 3 or rng.random() < 0.5):
            tr = running.pop(rng.randrange(len(running)))
            out_of_order += any(r.number < tr.number for r in running)
            state = rng.choice([TrialState.COMPLETE] * 3 + [TrialState.PRUNED,
                                                           TrialState.FAIL])
            study.tell(tr, 1.0 if state == TrialState.COMPLETE else None, state=state)
        else:
            tr = study.ask()
            if rng.random() < 0.9:  # (a few stay without every parameter)
                for n in names:
                    tr.suggest_int(n, 0, 2)
            if rng.random() < 0.15:
                tr.set_user_attr(DUPLICATE_ATTR, 0)
            running.append(tr)
        trials = study.get_trials(deepcopy=False)
        ref = _held_ref(trials, names)
        assert setups.held(trials) == ref, step
        assert setups.tried(trials) == _tried_ref(trials), step
        ex = rng.choice(trials)
        assert setups.held(trials, exclude=ex.number) == _held_ref(trials, names,
                                                                   ex.number), step
        finished_left_out += ex.state.is_finished() and ex.number in ref.values()
        live_only += any(trials[n].state == TrialState.RUNNING for n in ref.values())
    assert out_of_order > 20 and live_only > 20 and finished_left_out > 20
