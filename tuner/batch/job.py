"""Batch job files (``studies/*.batch.toml``): which runs, how they are fitted (each alone,
jointly, leave one out, or in named groups), and the options every fit takes.

A job is validated like every other file: an unknown key, a glob that matches nothing, a bad
mode or a bad option is one line naming the file and the key (``UserError``, exit 2)."""

from __future__ import annotations

import glob
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UserError

MODES = ("each", "joint", "leave_one_out", "groups")
# [batch.fit] keys: what ``tuner fit`` takes, by its ``fit()`` name and the expected type
FIT_OPTIONS: dict[str, type | tuple[type, ...]] = {
    "car": str, "setup": str, "track": str, "channel_map": str, "window": list,
    "sigma": dict, "hessian": str, "intervals_per_s": (int, float), "degree": int,
    "max_rate_hz": (int, float), "skip_start": (int, float), "max_iter": int,
    "multiplier_step": (int, float), "covariance": bool,
}
HESSIANS = ("gn-exact", "gauss-newton", "exact", "lbfgs")
FILE_OPTIONS = ("car", "setup", "track", "channel_map")  # resolved against the job's folder


@dataclass(frozen=True)
class Task:
    """One fit of the job: ``fit_runs`` fitted together; with ``predict``, the run left out
    and predicted by the fitted car (leave-one-out)."""

    id: str
    mode: str
    fit_runs: tuple[str, ...]
    predict: str | None = None

    def to_dict(self) -> dict:
        return {"id": self.id, "mode": self.mode, "fit_runs": list(self.fit_runs),
                "predict": self.predict}


@dataclass
class Job:
    path: Path
    name: str
    mode: str
    runs: list[Path]
    free: list[str]
    fit: dict
    groups: list[tuple[str, list[Path]]] = field(default_factory=list)

    def tasks(self) -> list[Task]:
        """The fits the job asks for, each with a stable id (the resume key)."""
        names = [_run_id(p) for p in self.runs]
        paths = [str(p) for p in self.runs]
        if self.mode == "each":
            return [Task(f"each-{n}", "each", (p,)) for n, p in zip(names, paths, strict=True)]
        if self.mode == "joint":
            return [Task("joint", "joint", tuple(paths))]
        if self.mode == "leave_one_out":
            return [Task(f"loo-{n}", "leave_one_out",
                         tuple(q for q in paths if q != p), p)
                    for n, p in zip(names, paths, strict=True)]
        return [Task(f"group-{g}", "groups", tuple(str(p) for p in ps)) for g, ps in self.groups]

    def fingerprint(self) -> dict[str, str]:
        """What the results depend on, key by key: the job's settings and the content of every
        run file (and its sidecar) and of every car, setup or track file it names."""
        out = {"batch.mode": self.mode, "batch.free": ",".join(self.free)}
        for k, v in sorted(self.fit.items()):
            out[f"batch.fit.{k}"] = json.dumps(v, sort_keys=True)
            if k in FILE_OPTIONS and Path(v).is_file():
                out[f"file {Path(v).name}"] = _digest(Path(v))
        for g, ps in self.groups:
            out[f"batch.group.{g}"] = ",".join(_run_id(p) for p in ps)
        for p in self.runs:
            out[f"run {_run_id(p)}"] = _digest(p)
            side = p.with_suffix(".toml")
            if side.is_file():
                out[f"sidecar {side.name}"] = _digest(side)
        return out


def _run_id(path: Path | str) -> str:
    return Path(path).stem


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _expand(src: Path, key: str, patterns, base: Path) -> list[Path]:
    if isinstance(patterns, str):
        patterns = [patterns]
    if not isinstance(patterns, list) or not patterns or not all(
            isinstance(x, str) for x in patterns):
        raise UserError(f"{src}: {key}: expected a list of file globs")
    out: list[Path] = []
    for pat in patterns:
        hits = sorted(glob.glob(str(base / pat)))
        hits = [h for h in hits if not h.endswith(".toml")]  # sidecars sit beside the logs
        if not hits:
            raise UserError(f"{src}: {key}: {pat!r} matches no run file")
        out += [Path(h).resolve() for h in hits if Path(h).resolve() not in out]
    return out


def _check_fit(src: Path, fit: dict, base: Path) -> dict:
    out = {}
    for k, v in fit.items():
        if k not in FIT_OPTIONS:
            raise UserError(f"{src}: unknown key batch.fit.{k} (keys: {', '.join(FIT_OPTIONS)})")
        want = FIT_OPTIONS[k]
        if isinstance(v, bool) and want is not bool or not isinstance(v, want):
            raise UserError(f"{src}: batch.fit.{k} = {v!r}: wrong type")
        if isinstance(v, (int, float)) and not isinstance(v, bool) and not (
                math.isfinite(v) and v >= 0):
            raise UserError(f"{src}: batch.fit.{k} = {v!r}: must be a finite, non-negative "
                            f"number")
        if k == "hessian" and v not in HESSIANS:
            raise UserError(f"{src}: batch.fit.hessian = {v!r}: one of {', '.join(HESSIANS)}")
        if k == "window" and not (len(v) == 2 and all(
                isinstance(x, (int, float)) for x in v) and v[0] < v[1]):
            raise UserError(f"{src}: batch.fit.window = {v!r}: expected [T0, T1] in s, T0 < T1")
        if k == "sigma":
            for c, s in v.items():
                if not (isinstance(s, (int, float)) and s > 0):
                    raise UserError(f"{src}: batch.fit.sigma.{c} = {s!r}: a positive number "
                                    f"in SI")
        if k in FILE_OPTIONS and (base / v).is_file():
            v = str((base / v).resolve())
        elif k in ("setup", "channel_map"):
            raise UserError(f"{src}: batch.fit.{k} = {v!r}: no such file")
        out[k] = v
    return out


def load_job(path: str | Path) -> Job:
    """Read and check a batch job file."""
    from ..identify.fit import parse_groups

    src = Path(path)
    if not src.is_file():
        raise UserError(f"{src}: no such batch job file")
    try:
        doc = tomllib.loads(src.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{src}: not a valid TOML file: {exc}") from None
    extra = set(doc) - {"batch"}
    if extra or "batch" not in doc:
        raise UserError(f"{src}: expected one [batch] table"
                        + (f", not {sorted(extra)[0]!r}" if extra else ""))
    b = dict(doc["batch"])
    known = {"name", "runs", "mode", "free", "fit", "group"}
    for k in b:
        if k not in known:
            raise UserError(f"{src}: unknown key batch.{k} (keys: {', '.join(sorted(known))})")
    base = src.resolve().parent
    mode = b.get("mode", "each")
    if mode not in MODES:
        raise UserError(f"{src}: batch.mode = {mode!r}: one of {', '.join(MODES)}")
    name = b.get("name", src.stem.removesuffix(".batch"))
    if not isinstance(name, str) or not name.replace("_", "").replace("-", "").isalnum():
        raise UserError(f"{src}: batch.name = {name!r}: letters, digits, - and _ only")
    free = b.get("free", ["clutch_mu", "aero"])
    try:
        free = parse_groups(free if isinstance(free, (str, list)) else [])
    except UserError as exc:
        raise UserError(f"{src}: batch.free: {exc}") from None
    fit = _check_fit(src, b.get("fit", {}), base)
    groups: list[tuple[str, list[Path]]] = []
    if mode == "groups":
        raw = b.get("group")
        if not isinstance(raw, list) or not raw:
            raise UserError(f"{src}: mode 'groups' needs [[batch.group]] tables with name and "
                            f"runs")
        for i, g in enumerate(raw):
            bad = set(g) - {"name", "runs"}
            if bad or "name" not in g or "runs" not in g:
                raise UserError(f"{src}: batch.group[{i}]: expected keys name and runs"
                                + (f", not {sorted(bad)[0]!r}" if bad else ""))
            if any(g["name"] == h for h, _ in groups):
                raise UserError(f"{src}: batch.group[{i}]: the name {g['name']!r} is used twice")
            groups.append((str(g["name"]), _expand(src, f"batch.group[{i}].runs", g["runs"],
                                                   base)))
        runs = [p for _, ps in groups for p in ps]
        runs = list(dict.fromkeys(runs))
    else:
        if "group" in b:
            raise UserError(f"{src}: batch.group is only read in mode 'groups'")
        if "runs" not in b:
            raise UserError(f"{src}: batch.runs: missing (a list of file globs)")
        runs = _expand(src, "batch.runs", b["runs"], base)
    ids = [_run_id(p) for p in runs]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup:
        raise UserError(f"{src}: two run files are both named {dup!r}: fit ids must be unique")
    if mode in ("joint", "leave_one_out") and len(runs) < 2:
        raise UserError(f"{src}: mode {mode!r} needs at least two runs, the globs give "
                        f"{len(runs)}")
    return Job(src, name, mode, runs, free, fit, groups)
