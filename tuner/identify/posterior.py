"""The uncertainty that travels with a fitted car: ``<car>.posterior.parquet`` beside it.

One row per fitted car parameter (the shared, car-scoped ones: a run's timers and
counterweights belong to that run's setup), in the fit's own transform z (``problem.py``):
a ``log`` parameter is value = fitted x exp(z - z_fitted) (a factor on each entry it sets, so a
friction node or a finger-lever group), a ``lin`` one value = fitted + scale x (z - z_fitted).
Columns:

- ``name``, ``group``, ``kind`` (log or lin), ``unit``, ``value`` (fitted, SI or a factor),
  ``stderr`` (same unit), ``z``, ``sd_z``, ``scale`` (lin: SI per unit of z; log: NaN)
- ``targets``: the entries of the car it sets, ``layout.name[index]`` joined by ``;``
- one column per parameter, named as the parameter: the covariance of z (the fit's sandwich
  posterior, priors included), so ``df[df.name].to_numpy()`` is the matrix

It reads with ``pandas.read_parquet`` alone. ``Posterior.cars`` draws cars from it (the
Gaussian in z, the Laplace approximation of the fit) around the car it is given.
"""

from __future__ import annotations

import copy
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import model
from tuner.errors import UserError

from .problem import TIMER_SCALE_S

SUFFIX = ".posterior.parquet"


def path_for(car_path: str | os.PathLike) -> Path:
    """The posterior file of a car file: ``fitted.toml`` -> ``fitted.posterior.parquet``."""
    p = Path(car_path)
    return p.with_name(p.stem + SUFFIX)


def frame(res) -> pd.DataFrame:
    """The posterior of a converged fit's car parameters as the file's table."""
    free = res.problem.free
    keep = [k for k, f in enumerate(free) if f.scope == "car" and f.run is None]
    if not keep or res.z is None or res.sd_z is None or not np.all(np.isfinite(res.sd_z[keep])):
        raise UserError("the fit has no car parameters with a covariance: no posterior")
    cov_z = (np.asarray(res.corr)[np.ix_(keep, keep)]
             * np.outer(res.sd_z[keep], res.sd_z[keep]))
    names = [free[k].name for k in keep]
    df = pd.DataFrame({
        "name": names, "group": [free[k].group for k in keep],
        "kind": [free[k].kind for k in keep], "unit": [res.units[k] for k in keep],
        "value": [float(res.values[k]) for k in keep],
        "stderr": [float(res.stderr[k]) for k in keep],
        "z": [float(res.z[k]) for k in keep], "sd_z": [float(res.sd_z[k]) for k in keep],
        "scale": [TIMER_SCALE_S if free[k].kind == "lin" else np.nan for k in keep],
        "targets": [";".join(f"{n}[{i}]" for n, i in free[k].targets) for k in keep]})
    for j, n in enumerate(names):
        df[n] = cov_z[:, j]
    return df


def write(res, car_path: str | os.PathLike) -> Path:
    """Write the posterior beside the car file, atomically; returns its path."""
    out = path_for(car_path)
    df = frame(res)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    os.close(fd)
    try:
        df.to_parquet(tmp, index=False)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # as any other file written (mkstemp makes it 0600)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


@dataclass
class Posterior:
    """A car's posterior read back: names, transform, targets and the covariance of z."""

    path: Path
    names: list[str]
    kinds: list[str]
    scale: np.ndarray
    targets: list[list[tuple[str, int]]]
    cov_z: np.ndarray

    @classmethod
    def load(cls, path: str | os.PathLike) -> Posterior:
        """Read and check a posterior file; ``UserError`` naming the file and what is wrong."""
        path = Path(path)
        try:
            df = pd.read_parquet(path)
        except FileNotFoundError:
            raise UserError(f"{path}: no such posterior file (write it with `tuner fit "
                            f"--out CAR.toml`)") from None
        except Exception as exc:  # noqa: BLE001 - pyarrow raises many kinds
            raise UserError(f"{path}: not a posterior file: {exc}") from None
        need = ("name", "kind", "scale", "targets")
        missing = [c for c in need if c not in df.columns]
        names = list(df["name"]) if "name" in df.columns else []
        missing += [n for n in names if n not in df.columns]
        if missing:
            raise UserError(f"{path}: column {missing[0]!r} missing")
        cov = df[names].to_numpy(float)
        if not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, rtol=1e-8, atol=1e-14):
            raise UserError(f"{path}: the covariance is not a finite symmetric matrix")
        if np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() < -1e-10 * max(1.0, np.abs(cov).max()):
            raise UserError(f"{path}: the covariance is not positive semi-definite")
        bad = [k for k in df["kind"] if k not in ("log", "lin")]
        if bad:
            raise UserError(f"{path}: kind {bad[0]!r} is not log or lin")
        targets = []
        for text in df["targets"]:
            row = []
            for t in str(text).split(";"):
                name, _, idx = t.rpartition("[")
                if not name or not idx.endswith("]") or not idx[:-1].isdigit():
                    raise UserError(f"{path}: target {t!r} is not layout.name[index]")
                row.append((name, int(idx[:-1])))
            targets.append(row)
        return cls(path, names, list(df["kind"]), df["scale"].to_numpy(float), targets, cov)

    def draws_z(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` draws of z - z_fitted (n x parameters)."""
        C = 0.5 * (self.cov_z + self.cov_z.T)
        jitter = 1e-12 * max(float(np.max(np.diag(C))), 1e-300)
        for _ in range(8):  # Cholesky: the same factor on every machine (eigh's signs are not)
            try:
                L = np.linalg.cholesky(C + jitter * np.eye(len(C)))
                break
            except np.linalg.LinAlgError:
                jitter *= 100.0
        else:
            raise UserError(f"{self.path}: the covariance is not positive semi-definite")
        return rng.standard_normal((n, len(self.names))) @ L.T

    def apply(self, ps: model.ParameterSet, dz: np.ndarray, track: dict | None = None,
              layout: tuple | None = None) -> model.ParameterSet:
        """``ps`` with its car moved by ``dz`` (one draw of ``draws_z``) from the fitted values
        (``ps`` holds the fitted car), on ``track`` if given. ``layout``: ``ps``'s
        ``model.build_layout``, when the caller moves one ``ps`` many times."""
        from .result import assign

        lay, p = layout if layout is not None else model.build_layout(ps)
        off = lay.offsets()
        docs = copy.deepcopy({"car": ps.car, "setup": ps.setup})
        for k, row in enumerate(self.targets):
            for name, i in row:
                if name not in off or not 0 <= i < off[name].stop - off[name].start:
                    raise UserError(f"{self.path}: {self.names[k]}: the car has no "
                                    f"{name}[{i}]")
                v = p[off[name].start + i]
                v = v * np.exp(dz[k]) if self.kinds[k] == "log" else v + self.scale[k] * dz[k]
                assign(docs, name, i, float(v))
        return model.ParameterSet.from_docs(docs["car"], docs["setup"],
                                            ps.track if track is None else track, ps.sources)
