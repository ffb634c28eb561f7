"""Study files are read strictly: one line naming the file and key, exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from tuner.cli import main
from tuner.errors import UserError
from tuner.search.study_file import load_study

ROOT = Path(__file__).resolve().parents[3]
MINIMAL = """
[study]
name = "t"
[space]
primary_added_mass_g = { low = 8.0, high = 16.0, step = 0.5 }
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "study.toml"
    p.write_text(text)
    return p


def test_bundled_studies_load():
    for path in sorted((ROOT / "studies").glob("*.toml")):
        if path.name.endswith(".batch.toml"):  # batch jobs, tested in test_batch.py
            continue
        st = load_study(path)
        assert st.space and st.trials >= 1


def test_minimal_study_takes_defaults(tmp_path):
    st = load_study(write(tmp_path, MINIMAL))
    assert st.car == "lex_joon_top_fuel" and st.track == "santa_pod"
    assert st.sampler == "tpe" and st.trials == 100 and st.workers == 1
    assert st.default_output == tmp_path / "out" / "t"
    r = st.space["primary_added_mass_g"]
    assert (r.kind, r.low, r.high, r.step) == ("float", 8.0, 16.0, 0.5)


@pytest.mark.parametrize("extra, key, words", [
    ("[limits]\npeak_tyre_slip = 0.1\n", "limits.peak_tyre_slip", "unknown key"),
    ("[space.rear_gear_ratio]\nlow = 2.6\nhigh = 3.0\nstep = 0.05\nsize = 1\n",
     "space.rear_gear_ratio.size", "unknown key"),
    ("[sampler]\nkind = 'cmaes'\n", "sampler.kind", "not one of"),
    ("[sampler]\nseed = 'one'\n", "sampler.seed", "expected int"),
    ("[budget]\ntrials = 0\n", "budget.trials", "outside"),
    ("[conditions]\ndistance_ft = 900.0\n", "conditions.distance_ft", "1000 or 1320"),
    ("[conditions]\ngrip_factor = 'sticky'\n", "conditions.grip_factor", "expected float"),
    ("[conditions.air]\ntemperature_K = 295.0\n", "conditions.air.pressure_Pa", "missing"),
    ("[objective]\nmetric = 'et_1320ft_s'\n[conditions]\ndistance_ft = 1000.0\n",
     "objective.metric", "beyond"),
    ("[space.timer_first_ms]\nlow = 300\nhigh = 200\n", "space.timer_first_ms.high", "below"),
    ("[space.timer_gap_ms]\nlow = 200\nhigh = 500\nstep = 70\n", "space.timer_gap_ms.step",
     "multiple"),
    ("[space.timer_gap_ms]\nlow = 200\nhigh = 500\ntimers = [1, 2]\n",
     "space.timer_gap_ms.timers", "outside"),
    ("[space.jet_diameter_mm]\nchoices = [0.3, 0.25]\n", "space.jet_diameter_mm.choices",
     "increasing"),
    ("[space.discs]\nlow = 5.5\nhigh = 6\n", "space.discs.low", "expected int"),
    ("[whatever]\nx = 1\n", "whatever", "unknown key"),
])
def test_bad_keys_name_file_and_key(tmp_path, extra, key, words):
    _refused_in_one_line(tmp_path, extra, key, words)


def _refused_in_one_line(tmp_path, extra: str, key: str, words: str) -> None:
    path = write(tmp_path, MINIMAL + extra)
    with pytest.raises(UserError) as err:
        load_study(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and key in msg and words in msg, msg
    assert err.value.exit_code == 2


def test_space_outside_the_model_ranges_is_refused(tmp_path, capsys):
    path = write(tmp_path, MINIMAL + "[space.starting_finger]\nlow = 8\nhigh = 30\n")
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "high end" in err and "starting_finger" in err, err


@pytest.mark.parametrize("text", [
    MINIMAL + "[limits]\npeak_tyre_slip = 0.1\n",   # unknown key
    "[study\nname = 't'\n",                         # corrupted TOML
    MINIMAL.replace('"t"', "3"),                    # wrong type
])
def test_cli_gives_one_line_and_exit_2(tmp_path, capsys, text):
    path = write(tmp_path, text)
    assert main(["sweep", str(path), "--output", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err, err
    assert not (tmp_path / "out").exists()


def test_missing_study_file(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "nope.toml")]) == 2
    assert "no such study file" in capsys.readouterr().err


FITTED = ROOT / "datasets" / "fitted" / "ref01_fitted.toml"
ROBUST = f'[robust]\nposterior = "{FITTED}"\n'


def test_a_robust_section_reads_its_car_and_spread(tmp_path):
    st = load_study(write(tmp_path, MINIMAL + ROBUST + "samples = 16\nobjective = 'q90'\n"
                          "[conditions.spread]\ntemperature_F_sd = 9.0\ngrip_factor_sd = 0.02\n"))
    rb = st.robust
    assert st.car == str(FITTED) and rb.posterior == str(FITTED)  # the posterior's car
    assert (rb.samples, rb.chance, rb.quantile, rb.seed) == (16, 0.9, 0.9, 0)
    assert rb.spread == pytest.approx({"temperature_K": 5.0, "grip_factor": 0.02})
    st = load_study(write(tmp_path, MINIMAL + ROBUST + "[conditions.spread]\n"
                          "grip_factor_pm = 0.03\npressure_inHg_sd = 0.1\n"))
    assert st.robust.ranges == pytest.approx({"grip_factor": 0.03})
    assert st.robust.spread == pytest.approx({"pressure_Pa": 338.6389})


@pytest.mark.parametrize("extra, key, words", [
    (ROBUST + "chance = 1.2\n", "robust.chance", "outside"),
    (ROBUST + "objective = 'median'\n", "robust.objective", "quantile"),
    (ROBUST + "samples = 2\n", "robust.samples", "outside"),
    (ROBUST + "draws = 3\n", "robust.draws", "unknown key"),
    ('[robust]\nposterior = "nowhere.toml"\n', "robust.posterior", "no such fitted car"),
    ("[conditions.spread]\ngrip_factor_sd = 0.02\n", "conditions.spread", "[robust]"),
    (ROBUST + "[conditions.spread]\ntemperature_F_sd = 5.0\ntemperature_K_sd = 3.0\n",
     "conditions.spread.temperature_K_sd", "given twice"),
    (ROBUST + "[conditions.spread]\ngrip_factor_sd = 0.01\ngrip_factor_pm = 0.02\n",
     "conditions.spread.grip_factor_pm", "given twice"),
    (ROBUST + "[conditions.spread]\ngrip_factor_sd = -0.1\n",
     "conditions.spread.grip_factor_sd", "outside"),
    (ROBUST + "[car]\ncar = 'lex_joon_top_fuel'\n", "car.car", "not the car of"),
    (ROBUST + "[objective]\ntarget_s = 3.9\n", "objective.target_s", "not a distance"),
])
def test_bad_robust_keys_name_file_and_key(tmp_path, extra, key, words):
    _refused_in_one_line(tmp_path, extra, key, words)
