"""notebooks/fit_report.ipynb executes end to end (nbclient, kernel python3)."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(not (ROOT / "datasets" / "runs" / "ref01_santa_pod_baseline.csv").is_file(),
                    reason="reference runs not generated")
def test_fit_report_notebook_runs(tmp_path, monkeypatch):
    """Without TUNER_NOTEBOOK_OUTPUT the report files go to a fresh temporary folder (here
    under TMPDIR = tmp_path), never into notebooks/."""
    monkeypatch.delenv("TUNER_NOTEBOOK_OUTPUT", raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    before = sorted((ROOT / "notebooks").iterdir())
    nb = nbformat.read(ROOT / "notebooks" / "fit_report.ipynb", as_version=4)
    NotebookClient(nb, timeout=240, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT / "notebooks")}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    text = "\n".join(o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
                     + str(o.get("data", {}).get("text/markdown", "")) for o in outputs)
    assert "converged" in text and "NOT converged" not in text, text
    assert "| car.aero.drag_coefficient |" in text
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 2
    assert len(list(tmp_path.glob("fit-report-*/parameters.csv"))) == 1
    assert sorted((ROOT / "notebooks").iterdir()) == before
    # the misfit per channel as a table, the confounded parameters in words
    assert "rms_over_sigma" in text and "engine_speed_rad_s" in text
    # every channel at the noise floor (the recipe that missed the cannon's 50 Hz samples
    # and fitted without finger levers showed accel and cannon 2-3x their noise)
    assert "cannon_pressure_Pa" in text and "misfit: the model misses" not in text, text
    assert ("(correlation " in text or "set mostly by the prior" in text
            or "The data separate every fitted parameter" in text), text[-3000:]
