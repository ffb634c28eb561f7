"""Run a sweep: create or resume the optuna study, share the remaining setups among local
worker processes (each builds its model once), cap the total across all workers.

The budget (``[budget] trials``, ``--trials``) counts setups tried: trials that are not
duplicates (``setups.py``), finished or running, read from the storage. A study ends when it
has that many, when every setup of the (discrete) space is held, or at ``ASK_FACTOR`` asks per
setup of the budget (duplicates included); ``budget_notes`` says which."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing as mp
import os
import re
import signal
import sys
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import optuna
from optuna.trial import TrialState

from .. import interrupt
from ..errors import UserError
from ..memory import keep_freed_memory
from ..output import check_folder, check_writable
from .conditions import baseline, objective_metric
from .distinct import DistinctSampler
from .identity import Version, fingerprint, resolve, stamp
from .objective import INTERRUPTED, DuplicateSetupError, Evaluate, Objective
from .setups import Setups, is_duplicate
from .space import Space
from .storage import (
    Workers,
    fail_dead_local_trials,
    is_url,
    journal_path,
    open_storage,
    setup_lock,
)
from .study_file import Study, load_study

COUNTED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
STOP_S = 1.0  # Ctrl-C: how long a worker may take to mark its trial failed before SIGKILL
ASK_FACTOR = 3  # a study holds at most this many trials (duplicates too) per budgeted setup


@dataclass(frozen=True)
class Options:
    """Command-line choices over the study file's defaults."""

    trials: int | None = None  # setups the study should have tried (a cap across workers)
    workers: int | None = None
    storage: str | None = None  # URL or journal path; default: journal in the output folder
    output: Path | None = None
    seed: int | None = None
    progress: bool = True
    fsync: bool = False  # journal: fsync after every append (survives a machine crash)
    fresh: bool = False  # a changed study or car: start a new version beside the old ones
    study_name: str | None = None  # the version to run as resolved (child processes, demo)
    car: str | None = None  # a car file in place of the study's (the demo's fitted car)


@dataclass
class Context:
    """Everything a process needs to run trials of one study."""

    study: Study
    options: Options
    output: Path
    space: Space
    metric: str
    evaluate: Evaluate | None = None
    notes: list[str] = field(default_factory=list)
    study_name: str = ""  # the optuna study (identity.py: <name> or <name>.v<k>)
    identity: dict = field(default_factory=dict)  # the fingerprint stored with the study
    version: int = 1

    @property
    def name(self) -> str:
        return self.study_name or self.study.name

    @property
    def total_trials(self) -> int:
        return self.options.trials or self.study.trials

    @property
    def n_workers(self) -> int:
        return self.options.workers or self.study.workers

    @property
    def seed(self) -> int | None:
        return self.options.seed if self.options.seed is not None else self.study.seed


@dataclass
class RunResult:
    wall_s: float
    n_new: int  # new trials (duplicates included)
    recovered: list[int]
    worker_errors: list[str]
    n_duplicates: int = 0  # of them, duplicates (asked again, not simulated)


def prepare(study_path: str | Path, options: Options = Options(),
            evaluate: Evaluate | None = None) -> Context:
    """Read and check the study file; resolve the output folder."""
    study = load_study(study_path)
    if options.car is not None:  # every worker process gets the same car
        study = dataclasses.replace(study, car=options.car)
    if options.trials is not None and options.trials < 1:
        raise UserError("--trials must be at least 1")
    if options.workers is not None and options.workers < 1:
        raise UserError("--workers must be at least 1")
    output = Path(options.output) if options.output else study.default_output
    check_folder(output)  # before any work: one line if the outputs cannot be written
    if not is_url(options.storage):
        journal = journal_path(output, options.storage)
        check_folder(journal.parent)
        if journal.exists():
            check_writable(journal)
    base = baseline(study)
    space = Space(study, base)
    ident = fingerprint(study, base)
    if options.study_name:  # resolved already (a child process of this sweep, the demo)
        version = Version(0, options.study_name, output, True)
    else:  # the stored version with this fingerprint, a new one, or one line and exit 2
        version = resolve(study, output, options.storage, ident, options.fresh)
    ctx = Context(study, options, version.output, space, objective_metric(study, base),
                  evaluate, study_name=version.name, identity=ident, version=version.number)
    if options.fresh and not options.study_name and version.number > 1:
        ctx.notes.append(f"--fresh: new study {version.name!r} in {version.output}; the "
                         f"earlier versions and their trials are untouched")
    return ctx


def base_sampler(ctx: Context, worker: int = 0) -> optuna.samplers.BaseSampler:
    """The study's sampler as optuna has it; worker ``k`` uses seed + k. Constraints reach
    the samplers through ``trial.set_constraint`` (objective.py)."""
    s = ctx.study
    seed = None if ctx.seed is None else ctx.seed + worker
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if s.sampler == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        if s.sampler == "nsga2":
            return optuna.samplers.NSGAIISampler(seed=seed)
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=s.n_startup_trials,
                                          multivariate=s.multivariate)


def make_sampler(ctx: Context, worker: int = 0) -> optuna.samplers.BaseSampler:
    """The study's sampler, proposing only setups the study does not hold (distinct.py)."""
    seed = None if ctx.seed is None else ctx.seed + worker
    return DistinctSampler(base_sampler(ctx, worker), ctx.space, seed)


def open_study(ctx: Context, worker: int = 0) -> optuna.Study:
    """Create the study or resume it (``load_if_exists``)."""
    storage = open_storage(ctx.options.storage, ctx.output, fsync=ctx.options.fsync)
    directions = ["minimize", "minimize"] if ctx.study.multi_objective else ["minimize"]
    try:
        st = optuna.create_study(storage=storage, sampler=make_sampler(ctx, worker),
                                 study_name=ctx.name, directions=directions,
                                 load_if_exists=True)
    except ValueError as exc:  # e.g. the stored study has other directions
        raise UserError(f"study {ctx.name!r} in the storage: {exc}") from None
    if worker == 0 and ctx.identity:
        stamp(st, ctx.identity)
    if worker == 0:
        st.set_user_attr("objective_metric", ctx.metric)
        st.set_user_attr("study_file", str(ctx.study.path))
    return st


def count(st: optuna.Study, states=COUNTED) -> int:
    """Trials in ``states`` that tried a setup (duplicates, never simulated, left out)."""
    return sum(not is_duplicate(t) for t in st.get_trials(deepcopy=False, states=states))


@dataclass(frozen=True)
class Tally:
    """Where a study stands against its budget, read from the storage."""

    tried: int  # trials that tried a setup, finished or running (the budget counts these)
    asks: int  # every trial, duplicates included
    held: int  # distinct setups held (a result, or a simulation under way)


def tally(st: optuna.Study, setups: Setups) -> Tally:
    trials = st.get_trials(deepcopy=False)
    return Tally(setups.tried(trials), len(trials), len(setups.held(trials)))


class Budget:
    """Stops this worker's ``optimize``: its share of setups simulated, or, for the study as
    a whole (other workers, other machines), the budget reached, every setup of the space
    held, or ``ASK_FACTOR`` asks per budgeted setup."""

    def __init__(self, ctx: Context, objective: Objective, share: int):
        self.ctx, self.objective, self.share = ctx, objective, share
        self.size = ctx.space.size()
        self.setups = objective.setups  # one cache of the setups' keys per process

    def __call__(self, st: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        if self.objective.n_simulated >= self.share:
            st.stop()
            return
        t = tally(st, self.setups)
        if (t.tried >= self.ctx.total_trials or t.held >= self.size
                or t.asks >= ASK_FACTOR * self.ctx.total_trials):
            st.stop()


def budget_notes(ctx: Context, st: optuna.Study) -> list[str]:
    """Why the study has fewer setups than its budget, or that the space has none left."""
    size, total = ctx.space.size(), ctx.total_trials
    t = tally(st, Setups(ctx.space.names()))
    if t.held >= size:
        asked = f" (the budget asked for {total})" if total > size else ""
        return [f"the space is exhausted: all {size} of its setups tried{asked}"]
    if t.tried < total and t.asks >= ASK_FACTOR * total:
        return [f"stopped at the cap of {ASK_FACTOR * total} asks ({ASK_FACTOR} x the budget): "
                f"{t.tried} of {total} setups tried, the sampler kept proposing setups "
                "already tried"]
    return []


class _QuietWhenInterrupted(logging.Filter):
    """Optuna logs a trial stopped by Ctrl-C with its traceback: not after an interrupt."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not interrupt.requested()


_QUIET = _QuietWhenInterrupted()
_TRIAL_FAILED = re.compile(r"Trial (\d+) failed")


class _QuietDuplicates(logging.Filter):
    """Optuna logs a duplicate (a FAIL trial) as a failure, twice: not these."""

    def __init__(self, numbers: set[int]):
        super().__init__()
        self.numbers = numbers

    def filter(self, record: logging.LogRecord) -> bool:
        m = _TRIAL_FAILED.match(str(record.msg))
        return not (m and int(m.group(1)) in self.numbers)


class Progress:
    """One bar over the trials of every worker (the study's finished trials since the start),
    refreshed after each trial of worker 0 and while it waits for the others."""

    def __init__(self, st: optuna.Study, before: int, total: int):
        from tqdm.auto import tqdm

        self.st, self.before = st, before
        self.bar = tqdm(total=total, desc="trials", unit="trial", file=sys.stderr)

    def update(self, st: optuna.Study | None = None) -> None:
        done = count(st or self.st) - self.before
        self.bar.update(max(0, min(done, self.bar.total) - self.bar.n))

    def close(self) -> None:
        self.bar.close()


def _stop_if_interrupted(st: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
    interrupt.check()  # a Ctrl-C between trials (sampler, journal): stop before the next


def run_worker(ctx: Context, worker: int, n_trials: int, progress: Progress | None = None
               ) -> int:
    """Simulate up to ``n_trials`` new setups in this process (at most ``ASK_FACTOR`` times
    as many asks); returns how many setups it tried. A Ctrl-C (``interrupt.Interrupted``)
    stops it with the trial in flight marked FAIL."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    log = logging.getLogger("optuna.study._optimize")
    log.addFilter(_QUIET)
    st = open_study(ctx, worker)
    if not is_url(ctx.options.storage):
        Workers(journal_path(ctx.output, ctx.options.storage)).register()
    objective = Objective(ctx.study, ctx.space, ctx.metric, ctx.evaluate,
                          lock=setup_lock(st._storage, ctx.name))
    quiet = _QuietDuplicates(objective.duplicates)
    log.addFilter(quiet)
    before = count(st)
    callbacks = [Budget(ctx, objective, n_trials), _stop_if_interrupted]
    if progress is not None:
        callbacks.append(lambda s, t: progress.update(s))
    try:
        if n_trials > 0:
            st.optimize(objective, n_trials=ASK_FACTOR * n_trials, callbacks=callbacks,
                        catch=(DuplicateSetupError,))
    finally:
        log.removeFilter(quiet)
    ctx.notes.extend(n for n in objective.notes if n not in ctx.notes)
    return count(st) - before


def _child(study_path: str, options: Options, worker: int, n_trials: int) -> None:
    interrupt.install()  # a spawned child; a forked one has it already
    keep_freed_memory()  # likewise (tuner/memory.py)
    # a process group of its own: the parent passes a Ctrl-C on, and a SIGKILL to the group
    # takes the compiler this worker may be running too (``_stopped``)
    with contextlib.suppress(OSError):
        os.setpgid(0, 0)
    try:
        ctx = prepare(study_path, options)
        run_worker(ctx, worker, n_trials)
    except BaseException:  # the parent forwards Ctrl-C: the trial is marked, quietly out
        if interrupt.requested():
            sys.exit(interrupt.EXIT_CODE)
        raise


def shares(remaining: int, workers: int) -> list[int]:
    """Split ``remaining`` setups as evenly as possible among ``workers``."""
    return [remaining // workers + (1 if k < remaining % workers else 0) for k in range(workers)]


def run(ctx: Context) -> RunResult:
    """Try the remaining setups of the study in child worker processes (a custom evaluation,
    for tests, in this one): the budget less the setups tried, at most as many as the space
    has left. A dead child is reported; its completed trials are kept."""
    t0 = time.perf_counter()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    st = open_study(ctx)
    journal = None if is_url(ctx.options.storage) else journal_path(ctx.output,
                                                                      ctx.options.storage)
    recovered = fail_dead_local_trials(st, journal)
    if journal is not None:
        Workers(journal).register()
    before = count(st)
    first = len(st.get_trials(deepcopy=False))  # this run's trials are numbered from here
    t = tally(st, Setups(ctx.space.names()))
    cap = ASK_FACTOR * ctx.total_trials - t.asks
    remaining = max(0, min(ctx.total_trials - t.tried, ctx.space.size() - t.held, cap))
    n_workers = max(1, min(ctx.n_workers, remaining)) if remaining else 1
    share = shares(remaining, n_workers)
    procs: list[mp.process.BaseProcess] = []
    # every worker is a child process and this one only watches: it never compiles or
    # simulates, passes a Ctrl-C on, and kills a worker that does not stop (``_stopped``),
    # compiler and all (a worker's process group)
    in_process = ctx.evaluate is not None
    if in_process and n_workers > 1:
        raise UserError("a custom evaluation runs in one process only (workers = 1)")
    if not in_process and remaining:
        method = "spawn" if is_url(ctx.options.storage) else "fork"
        mpc = mp.get_context(method if method in mp.get_all_start_methods() else "spawn")
        opts = replace(ctx.options, output=ctx.output, progress=False, study_name=ctx.name)
        for k in range(n_workers):
            p = mpc.Process(target=_child, args=(str(ctx.study.path), opts, k, share[k]),
                            name=f"sweep-worker-{k}", daemon=False)
            p.start()
            procs.append(p)
    errors: list[str] = []
    bar = Progress(st, before, remaining) if ctx.options.progress and remaining else None
    try:
        try:
            if in_process:
                run_worker(ctx, 0, share[0], progress=bar)
        finally:
            _wait(procs, bar)  # the other workers finish their shares (Ctrl-C: Interrupted)
    except KeyboardInterrupt:
        raise _stopped(ctx, procs, journal, first) from None
    finally:
        if bar is not None:
            bar.close()
    for k, p in enumerate(procs):
        if p.exitcode:
            how = (f"signal {-p.exitcode}" if p.exitcode < 0 else f"exit code {p.exitcode}")
            errors.append(f"worker {k} stopped with {how}; its completed trials are "
                          "kept, rerun to resume")
    st = open_study(ctx)
    ctx.notes.extend(n for n in budget_notes(ctx, st) if n not in ctx.notes)
    new = st.get_trials(deepcopy=False)[first:]
    return RunResult(time.perf_counter() - t0, len(new), recovered, errors,
                     sum(is_duplicate(t) for t in new))


def _wait(procs: list[mp.process.BaseProcess], bar: Progress | None) -> None:
    """Join the child workers, refreshing the bar; a Ctrl-C meanwhile raises Interrupted."""
    while any(p.is_alive() for p in procs):
        interrupt.check()
        for p in procs:
            p.join(0.25)
            interrupt.check()
        if bar is not None:
            bar.update()
    for p in procs:
        p.join()


def _stopped(ctx: Context, procs: list[mp.process.BaseProcess], journal: Path | None,
             first: int) -> interrupt.Interrupted:
    """After Ctrl-C: pass it on to the child workers (each marks its trial FAIL and exits),
    SIGKILL those still running after ``STOP_S`` (a worker compiling its model does not see
    SIGINT), mark FAIL what they left RUNNING; the interrupt to raise, saying what is kept."""
    for p in procs:
        if p.is_alive() and p.pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGINT)
    deadline = time.monotonic() + STOP_S
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            with contextlib.suppress(OSError):  # the worker's group: its compiler as well
                os.killpg(p.pid, signal.SIGKILL)
            p.kill()
            p.join()
    st = open_study(ctx)
    killed = fail_dead_local_trials(st, journal)
    trials = st.get_trials(deepcopy=False)
    done = sum(t.state == TrialState.COMPLETE for t in trials)
    stopped = len(killed) + sum(t.system_attrs.get("fail_reason") == INTERRUPTED
                                for t in trials[first:])
    return interrupt.Interrupted(
        f"{done} completed trials kept in the study, {stopped} stopped in flight and marked "
        f"failed; rerun the same command to resume")
