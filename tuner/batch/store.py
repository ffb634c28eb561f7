"""A batch's output folder: what lasts when a worker, the client or the machine dies.

``DIR/job.json``        the job's fingerprint (a rerun of a changed job is refused)
``DIR/fits/<id>/``      per finished fit: car.toml, one setup TOML per run, result.json
``DIR/results.parquet`` one row per finished fit (SI; units in the column names)

Only the client writes here, one finished fit at a time: the fit's folder first (built
beside it, then renamed into place), then its row (the table rewritten to a temporary file
and renamed). A fit with a row is finished; a folder without a row is redone."""

from __future__ import annotations

import datetime
import json
import os
import shutil
import tempfile
from pathlib import Path

import pandas as pd

from ..errors import UserError
from ..output import atomic_write, dumps, write_table
from ..units import column_unit

TABLE = "results.parquet"
KEY_COLUMNS = ["id", "mode", "runs", "status", "reason", "cost", "method", "wall_s", "worker",
               "finished_utc"]


class Store:
    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            (self.root / "fits").mkdir(exist_ok=True)
            probe = tempfile.NamedTemporaryFile(dir=self.root, prefix=".probe-", delete=True)
            probe.close()
        except OSError as exc:
            raise UserError(f"--output {self.root}: cannot write there: "
                            f"{exc.strerror or exc}") from None

    # -- the job's identity ---------------------------------------------------------------
    def check_job(self, name: str, fingerprint: dict[str, str], fresh: bool) -> str | None:
        """Record the job, or compare with the recorded one. With ``fresh``, earlier results
        are moved aside into ``previous-<time>/`` (nothing is deleted); returns that folder."""
        path = self.root / "job.json"
        moved = None
        if path.is_file():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                raise UserError(f"{path}: unreadable job record; use --fresh to start "
                                f"again beside it") from None
            changed = _changes(old.get("fingerprint", {}), fingerprint)
            if changed and not fresh:
                raise UserError(f"{self.root}: the job changed since its results were written "
                                f"({', '.join(changed[:4])}{', ...' if len(changed) > 4 else ''})"
                                f"; use --fresh to start again (the old results are kept "
                                f"aside) or another --output")
            if fresh:
                moved = self._move_aside()
        elif fresh and any(self.root.iterdir()):
            moved = self._move_aside()
        if moved or not path.is_file():
            atomic_write(path, lambda tmp: Path(tmp).write_text(dumps({
                "name": name, "created_utc": _now(), "fingerprint": fingerprint}),
                encoding="utf-8"))
        return moved

    def _move_aside(self) -> str:
        dest = self.root / f"previous-{datetime.datetime.now():%Y%m%d-%H%M%S-%f}"
        dest.mkdir()
        for p in list(self.root.iterdir()):
            if p != dest and not p.name.startswith("previous-"):
                shutil.move(str(p), dest / p.name)
        (self.root / "fits").mkdir()
        return str(dest)

    # -- results --------------------------------------------------------------------------
    def table(self) -> pd.DataFrame:
        path = self.root / TABLE
        if not path.is_file():
            return pd.DataFrame(columns=KEY_COLUMNS)
        try:
            return pd.read_parquet(path)
        except Exception as exc:
            raise UserError(f"{path}: unreadable results table ({exc}); use --fresh") from None

    def finished(self) -> dict[str, str]:
        """Finished fit ids and their status."""
        t = self.table()
        return dict(zip(t["id"], t["status"], strict=True)) if len(t) else {}

    def record(self, out: dict, task: dict) -> dict:
        """Write one finished fit: its folder, then its row. Returns the row."""
        fid = out["id"]
        final = self.root / "fits" / fid
        tmp = Path(tempfile.mkdtemp(dir=self.root / "fits", prefix=f".{fid}."))
        try:
            for name, text in out.get("files", {}).items():
                (tmp / name).write_text(text, encoding="utf-8")
            info = {k: out[k] for k in ("id", "mode", "status", "reason", "wall_s", "worker")}
            info["task"] = task
            info["result"] = out.get("result", {})
            (tmp / "result.json").write_text(dumps(info), encoding="utf-8")
            for p in tmp.iterdir():
                os.chmod(p, 0o644)
            os.chmod(tmp, 0o755)
            if final.exists():  # left by a fit whose row was never written: redone now
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        row = {"id": fid, "mode": out["mode"],
               "runs": ",".join(Path(p).stem for p in task["fit_runs"]),
               "status": out["status"], "reason": out["reason"],
               "cost": out["row"].get("cost", float("nan")),
               "method": out["row"].get("method", ""), "wall_s": float(out["wall_s"]),
               "worker": out["worker"], "finished_utc": _now()}
        if task.get("predict"):
            row["predicted_run"] = Path(task["predict"]).stem
        row.update({k: v for k, v in out["row"].items() if k not in row})
        old = self.table()
        old = old[old["id"] != fid]
        new = pd.DataFrame([row])
        t = new if old.empty else pd.concat([old, new], ignore_index=True)
        write_table(t, self.root / TABLE, units=table_units(t.columns))  # unit metadata
        return row


def table_units(columns) -> dict[str, str]:
    """Each results column's unit (Parquet field metadata): from its name's suffix, misfits
    in sigmas, parameters by their own names (``param__setup.timers.fire_s[1]``: s)."""
    out = {}
    for c in map(str, columns):
        if "rms_sigma__" in c:
            out[c] = "sigma"
        elif c.startswith(("param__", "stderr__")):
            out[c] = column_unit(c.split("__", 1)[1].split("[", 1)[0])
        else:
            out[c] = column_unit(c)
    return out


def _changes(old: dict[str, str], new: dict[str, str]) -> list[str]:
    keys = sorted(set(old) | set(new))
    out = []
    for k in keys:
        if k not in old:
            out.append(f"{k} added")
        elif k not in new:
            out.append(f"{k} removed")
        elif old[k] != new[k]:
            out.append(f"{k} changed")
    return out


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
