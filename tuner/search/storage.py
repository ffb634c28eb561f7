"""Where trials live: a journal file by default (several processes on one machine), or an
RDB URL (``postgresql://...``, ``sqlite:///...``) for many machines. Studies resume."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.util
import json
import os
import socket
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import JournalStorage, RDBStorage
from optuna.storages._cached_storage import _CachedStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

from ..errors import UserError

JOURNAL_NAME = "journal.log"
HEARTBEAT_S = 20  # RDB only: a trial silent for GRACE_S is failed by optuna
GRACE_S = 60


def is_url(storage: str | None) -> bool:
    return bool(storage) and "://" in storage


def journal_path(output_dir: Path, storage: str | None = None) -> Path:
    """The journal file: ``--storage PATH`` if given as a path, else in the output folder."""
    if storage and not is_url(storage):
        return Path(storage)
    return Path(output_dir) / JOURNAL_NAME


class FlockLock:
    """An exclusive ``flock`` on ``<journal>.flock``. The kernel drops it when its holder dies,
    so a worker killed inside a write (SIGKILL) cannot leave the journal locked, as optuna's
    symlink lock would; waiting blocks in the kernel instead of sleeping with back-off. (The
    lock protocol of optuna's journal backend: ``acquire`` and ``release``.) For a
    local file system (the journal is the one-machine storage). Every process of a sweep uses
    this lock; do not append to the journal with optuna's default lock at the same time."""

    def __init__(self, journal_path: str):
        self._path = journal_path + ".flock"
        self._fd: int | None = None

    def acquire(self) -> bool:
        fd = os.open(self._path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return True

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def __enter__(self) -> FlockLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class AdvisoryLock:
    """A PostgreSQL session advisory lock on its own connection (the server drops it when
    the connection of a dead worker goes)."""

    def __init__(self, engine: Any, name: str):
        digest = hashlib.sha256(name.encode()).digest()
        self.engine, self.key = engine, int.from_bytes(digest[:8], "big", signed=True)
        self._conn: Any = None

    def __enter__(self) -> AdvisoryLock:
        from sqlalchemy import text

        conn = self.engine.connect()
        try:
            conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": self.key})
        except BaseException:
            conn.invalidate()
            raise
        self._conn = conn
        return self

    def __exit__(self, *exc: object) -> None:
        from sqlalchemy import text

        conn, self._conn = self._conn, None
        try:
            conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": self.key})
            conn.commit()
            conn.close()
        except BaseException:
            conn.invalidate()  # the server drops the lock with the connection
            raise


class JournalFile(JournalFileBackend):
    """Optuna's journal file, with the fsync after each append made optional.

    Each append is one ``write`` of whole lines under the journal's lock, so a process killed
    with SIGKILL never leaves half a record (the kernel holds what was written); only a machine
    crash can lose the last records or tear a line, which ``repair_journal`` cuts off. Without
    the fsync a trial costs about 12 writes less disk latency (25 ms a trial measured here)."""

    def __init__(self, file_path: str, fsync: bool = False):
        super().__init__(file_path, lock_obj=FlockLock(file_path))
        self.fsync = fsync

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        if self.fsync:
            return super().append_logs(logs)
        text = "".join(json.dumps(log, separators=(",", ":")) + "\n" for log in logs)
        self._lock.acquire()
        try:
            with open(self._file_path, "ab") as fh:
                fh.write(text.encode("utf-8"))
        finally:
            self._lock.release()


def open_storage(storage: str | None, output_dir: Path,
                 fsync: bool = False) -> optuna.storages.BaseStorage:
    """Open (creating if needed) the storage of a sweep; one clear line if impossible."""
    if is_url(storage):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(rdb_url(storage), heartbeat_interval=HEARTBEAT_S,
                                  grace_period=GRACE_S, engine_kwargs={"pool_pre_ping": True})
        except Exception as exc:  # sqlalchemy / driver errors: many types
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(f"--storage {_redact(storage)}: cannot open: {first}") from None
    path = journal_path(output_dir, storage)
    path.parent.mkdir(parents=True, exist_ok=True)
    repair_journal(path)
    return JournalStorage(JournalFile(str(path), fsync=fsync))


def setup_lock(storage: optuna.storages.BaseStorage, study_name: str
               ) -> Callable[[], contextlib.AbstractContextManager]:
    """The lock under which a worker checks which setups the study holds and records its own
    (objective.py), so that two workers never simulate one setup: an ``flock`` beside the
    journal or SQLite file, a PostgreSQL advisory lock; none for other storages (in memory:
    one process; MySQL: a race may then make two trials of one setup, reported once)."""
    if isinstance(storage, _CachedStorage):  # how optuna wraps an RDBStorage in a study
        storage = storage._backend
    if isinstance(storage, JournalStorage):
        path = getattr(getattr(storage, "_backend", None), "_file_path", None)
        if path:
            return lambda: FlockLock(f"{path}.setups")
    elif isinstance(storage, RDBStorage):
        url = storage.engine.url
        if url.get_backend_name() == "postgresql":
            return lambda: AdvisoryLock(storage.engine, f"tuner-setups:{study_name}")
        if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
            return lambda: FlockLock(f"{url.database}.setups")
    return contextlib.nullcontext


def rdb_url(url: str) -> str:
    """``postgresql://`` with the installed driver: SQLAlchemy 2.1 picks psycopg 3 for a bare
    scheme; the project ships psycopg2-binary."""
    if url.startswith(("postgresql://", "postgres://")):
        if importlib.util.find_spec("psycopg") is None and \
                importlib.util.find_spec("psycopg2") is not None:
            return "postgresql+psycopg2://" + url.split("://", 1)[1]
    return url


def repair_journal(path: Path) -> bool:
    """Drop a torn last line (a writer killed mid-append) so later appends stay readable.
    Done under the journal's own lock. Returns True if something was cut."""
    if not path.exists() or path.stat().st_size == 0:
        return False
    lock = FlockLock(str(path))
    lock.acquire()
    try:
        with open(path, "rb+") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 1))
            if fh.read(1) == b"\n":
                return False
            fh.seek(0)
            data = fh.read()
            keep = data.rfind(b"\n") + 1
            fh.truncate(keep)
            return True
    finally:
        lock.release()


class Workers:
    """The live worker processes of one journal: each holds an ``flock`` on its own file in
    ``<journal>.workers/`` for its lifetime, which the kernel drops when it dies."""

    _held: dict[str, int] = {}  # files this process holds (one per journal)

    def __init__(self, journal: Path):
        self.dir = Path(str(journal) + ".workers")

    def register(self) -> None:
        """Mark this process a live worker of the journal (idempotent)."""
        path = self.dir / f"{socket.gethostname()}-{os.getpid()}"
        if str(path) in Workers._held:
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        Workers._held[str(path)] = fd

    def alive(self) -> int:
        """How many other registered workers still live (their files of the dead removed)."""
        n = 0
        for path in self.dir.glob("*") if self.dir.is_dir() else ():
            if str(path) in Workers._held:
                continue
            fd = os.open(path, os.O_RDWR)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                n += 1
            else:
                path.unlink(missing_ok=True)
            finally:
                os.close(fd)
        return n


def fail_dead_local_trials(study: optuna.Study, journal: Path | None = None) -> list[int]:
    """Mark FAIL the RUNNING trials of dead workers (killed with SIGKILL, power cut): those
    whose ``worker`` tag (``host:pid``) is this machine's and no longer alive, and, with a
    journal and no other live worker on it, every RUNNING trial (a worker can die between
    creating a trial and tagging it). Call before registering this process. Returns numbers."""
    host = socket.gethostname()
    nobody_else = journal is not None and Workers(journal).alive() == 0
    failed = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        tag = t.user_attrs.get("worker", "")
        h, _, pid = tag.rpartition(":")
        dead = h == host and pid.isdigit() and not _alive(int(pid))
        if not (dead or nobody_else):
            continue
        try:
            study._storage.set_trial_system_attr(t._trial_id, "fail_reason",
                                                 f"worker {tag or '(untagged)'} died")
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        except Exception:  # finished meanwhile by its owner: nothing to do
            continue
        failed.append(t.number)
    return failed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie child is dead for our purpose
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def _redact(url: str) -> str:
    """The URL without its password."""
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        cred, host = rest.rsplit("@", 1)
        user = cred.split(":", 1)[0]
        return f"{scheme}://{user}:***@{host}" if ":" in cred else url
    return url
