"""Named, equal-length numpy columns: a simulation's channels as the metrics read them, so
that a run's numbers need no pandas (0.3 s of a 0.5 s ``tuner simulate`` is pandas' import).
``Simulation.data`` builds the DataFrame from them on first use."""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import numpy as np


class Columns:
    """Channel name to a 1-D array, read as a DataFrame's columns are: ``cols[name]``,
    ``name in cols``, iteration over the names, ``len(cols)`` the number of samples (so not a
    ``Mapping``, whose length counts keys); ``rows(keep)`` selects samples."""

    def __init__(self, data: Mapping[str, np.ndarray]):
        self._d = {k: np.asarray(v) for k, v in data.items()}

    @classmethod
    def of(cls, table) -> Columns:
        """From a DataFrame (its numeric columns, as float) or any mapping of arrays."""
        if isinstance(table, Columns):
            return table
        if hasattr(table, "dtypes"):  # a pandas DataFrame
            return cls({c: table[c].to_numpy(dtype=float) for c in table.columns
                        if table[c].dtype.kind in "biuf"})
        return cls(table)

    def __getitem__(self, name: str) -> np.ndarray:
        return self._d[name]

    def __contains__(self, name: object) -> bool:
        return name in self._d

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:  # the number of samples, as len() of a DataFrame
        return len(next(iter(self._d.values()))) if self._d else 0

    def rows(self, keep: np.ndarray) -> Columns:
        """The samples where ``keep`` (a boolean mask or an index array)."""
        return Columns({k: v[keep] for k, v in self._d.items()})

    def frame(self):
        """As a pandas DataFrame (columns in order)."""
        import pandas as pd

        return pd.DataFrame(self._d)
