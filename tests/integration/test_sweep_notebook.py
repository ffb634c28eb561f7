"""notebooks/sweep_report.ipynb executes end to end (nbclient, kernel python3, small budget)."""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]


def test_sweep_report_notebook_runs(tmp_path, monkeypatch):
    monkeypatch.setenv("TUNER_NOTEBOOK_TRIALS", "16")
    monkeypatch.setenv("TUNER_NOTEBOOK_OUTPUT", str(tmp_path / "out"))
    before = sorted((ROOT / "notebooks").iterdir())
    nb = nbformat.read(ROOT / "notebooks" / "sweep_report.ipynb", as_version=4)
    NotebookClient(nb, timeout=240, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    text = "\n".join(o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
                     for o in outputs)
    assert "16 trials (16 new)" in text, text
    assert "best setup file:" in text and "recommended" in text
    # the importance chart, the history and the time-against-wear plot
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 3, text
    assert (tmp_path / "out" / "best_setup.toml").exists()
    assert sorted((ROOT / "notebooks").iterdir()) == before  # nothing beside the notebook
