"""Study identity: which stored study a sweep resumes.

A fingerprint of the study file (its parsed content: conditions, objective, limits, space)
and of what it runs (the resolved car, baseline setup and track parameters) is stored with
the optuna study as user attrs, so the journal file and an RDB both carry it. A rerun resumes
the latest version whose fingerprint matches; a changed study or car stops with one line
naming the changed keys; ``--fresh`` starts a new version beside the old ones, which stay
untouched. Version 1 is the study name in the output folder; version k is
``<name>.v<k>`` in ``<output>/v<k>/`` (its own journal, or the same ``--storage``).
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna

from model import ParameterSet

from ..errors import UserError
from .storage import _redact, is_url, journal_path, open_storage
from .study_file import Study

IDENTITY_ATTR = "identity"
IDENTITY_SHA_ATTR = "identity_sha256"
MAX_NAMED = 4  # changed keys named in the error line (then "and N more")


@dataclass(frozen=True)
class Version:
    """One version of a study: its optuna name, output folder and number (1, 2, ...)."""

    number: int
    name: str
    output: Path
    exists: bool


def fingerprint(study: Study, base: ParameterSet) -> dict[str, Any]:
    """The study's searched content and the resolved car, setup and track, flattened to
    dotted keys (JSON values: it is stored as a user attr and compared after a round trip)."""
    s: dict[str, Any] = {"conditions.distance_ft": study.distance_ft,
                         "conditions.grip_factor": study.grip_factor}
    for key, value in (study.air or {}).items():
        s[f"conditions.air.{key}"] = value
    s.update({"objective.metric": study.objective_metric, "objective.target_s": study.target_s,
              "objective.second": study.second_objective})
    s.update({f"limits.{k}": v for k, v in study.limits.items()})
    for key, r in study.space.items():
        fields = {"choices": list(r.choices)} if r.kind == "choice" else \
            {"low": r.low, "high": r.high, "step": r.step}
        if r.timers:
            fields["timers"] = list(r.timers)
        s.update({f"space.{key}.{f}": v for f, v in fields.items()})
    rb = study.robust
    if rb is not None:  # the draws and what they are drawn from
        from ..identify.posterior import path_for

        s.update({"robust.samples": rb.samples, "robust.chance": rb.chance,
                  "robust.objective": rb.objective, "robust.seed": rb.seed})
        s.update({f"conditions.spread.{k}_sd": v for k, v in sorted(rb.spread.items())})
        s.update({f"conditions.spread.{k}_pm": v for k, v in sorted(rb.ranges.items())})
        try:
            s["robust.posterior_sha256"] = hashlib.sha256(
                path_for(rb.posterior).read_bytes()).hexdigest()
        except OSError:
            s["robust.posterior_sha256"] = None
    params = _flatten(base.to_docs(), "")
    return json.loads(json.dumps({"study": s, "params": params}, sort_keys=True))


def sha256(ident: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()


def _flatten(doc: Any, prefix: str) -> dict[str, Any]:
    if isinstance(doc, dict):
        out: dict[str, Any] = {}
        for k, v in doc.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(doc, list) and doc and all(isinstance(v, dict) for v in doc):
        out = {}
        for i, v in enumerate(doc, start=1):
            out.update(_flatten(v, f"{prefix}[{i}]"))
        return out
    return {prefix: doc}


def changes(old: dict[str, Any] | None, new: dict[str, Any]) -> list[str]:
    """``key old -> new`` for each changed key: the study file's first, then the resolved
    parameters' (those not already told by a study key with the same values)."""
    if not old:
        return ["it has no fingerprint (started by an older tuner)"]
    out, told = [], set()
    for part in ("study", "params"):
        a, b = old.get(part, {}), new.get(part, {})
        for key in sorted(set(a) | set(b)):
            va, vb = a.get(key), b.get(key)
            if va == vb:
                continue
            pair = (json.dumps(va), json.dumps(vb))
            if part == "params" and pair in told:
                continue
            told.add(pair)
            out.append(f"{key} {_show(va)} -> {_show(vb)}")
    return out


def _show(v: Any) -> str:
    if v is None:
        return "unset"
    if isinstance(v, float):
        return f"{v:g}"
    text = json.dumps(v) if not isinstance(v, str) else v
    return text if len(text) <= 40 else text[:37] + "..."


def version_of(name: str, output: Path, number: int, exists: bool = False) -> Version:
    if number == 1:
        return Version(1, name, Path(output), exists)
    return Version(number, f"{name}.v{number}", Path(output) / f"v{number}", exists)


def _stored(name: str, output: Path, storage: str | None
            ) -> list[tuple[Version, dict | None, int]]:
    """The stored versions of a study: (version, fingerprint or None, number of trials)."""
    found = []
    if storage:  # one shared storage (URL or journal path): versions by study name
        shared = [(None, open_storage(storage, output))] if (
            is_url(storage) or Path(storage).exists()) else []
    else:  # the default journal: one per version folder
        folders = [(1, Path(output))] + sorted(
            (int(m.group(1)), p) for p in Path(output).glob("v*")
            if (m := re.fullmatch(r"v(\d+)", p.name)) and int(m.group(1)) >= 2)
        shared = [(k, open_storage(None, f)) for k, f in folders if journal_path(f).exists()]
    pattern = re.compile(re.escape(name) + r"(?:\.v(\d+))?")
    for k, store in shared:
        for s in store.get_all_studies():
            m = pattern.fullmatch(s.study_name)
            number = int(m.group(1)) if m and m.group(1) else 1
            if not m or (k is not None and number != k) or number == 0:
                continue
            n_trials = len(store.get_all_trials(s._study_id, deepcopy=False))
            found.append((version_of(name, output, number, True),
                          s.user_attrs.get(IDENTITY_ATTR), n_trials))
    return sorted(found, key=lambda f: f[0].number)


def resolve(study: Study, output: Path, storage: str | None, ident: dict[str, Any],
            fresh: bool = False) -> Version:
    """The version a sweep runs: the latest stored one whose fingerprint matches (an empty
    one without a fingerprint is adopted), a new one with ``fresh``, else ``UserError``."""
    stored = _stored(study.name, output, storage)
    if not stored:
        return version_of(study.name, output, 1)
    if fresh:
        return version_of(study.name, output, stored[-1][0].number + 1)
    for version, old, n_trials in reversed(stored):
        if old == ident or (old is None and n_trials == 0):
            return version
    version, old, _ = stored[-1]
    diff = changes(old, ident)
    more = f", and {len(diff) - MAX_NAMED} more" if len(diff) > MAX_NAMED else ""
    where = (f"the study {version.name!r} in {_redact(storage)}" if storage
             else f"the study in {version.output}")
    raise UserError(f"{study.path}: {where} changed since it was started "
                    f"({', '.join(diff[:MAX_NAMED])}{more}); rerun with --fresh for a new "
                    f"study beside it")


def stamp(st: optuna.Study, ident: dict[str, Any]) -> None:
    """Store the fingerprint on a new study; refuse a stored one that differs."""
    old = st.user_attrs.get(IDENTITY_ATTR)
    if old is None:
        st.set_user_attr(IDENTITY_ATTR, ident)
        st.set_user_attr(IDENTITY_SHA_ATTR, sha256(ident))
    elif old != ident:
        diff = changes(old, ident)
        raise UserError(f"study {st.study_name!r}: stored with another study file or car "
                        f"({', '.join(diff[:MAX_NAMED])}); rerun with --fresh")
