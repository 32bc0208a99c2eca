"""The `kirchhoff` Python package end to end (run by `.ci/python.sh`)."""

import math
import pickle
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import kirchhoff

ROOT = Path(__file__).resolve().parents[3]
TWO_MASSES = ROOT / "systems" / "examples" / "two_masses.toml"
EV_MODEL = ROOT / "systems" / "ev_heat_pump" / "model.toml"
MINI_DP = ROOT / "tests" / "experiments" / "mini_dp.toml"
CODE = re.compile(r"^[a-z_]+::E\d{3}$")

DECAY = """
[kirchhoff]
version = 1
[system]
name = "decay"
parameters.k = { default = 0.5, unit = "1/s" }
parameters.k2 = { default = 'k * 2', unit = "1/s" }
variables.x = { start = 1.0, fixed = true, unit = "K" }
equations = ['der(x) = -k * x']
"""

# Line 8 refers to an undeclared variable `y`.
BROKEN = """[kirchhoff]
version = 1
[system]
name = "broken"
parameters.k = { default = 0.5, unit = "1/s" }
variables.x = { start = 1.0, fixed = true }
equations = [
  'der(x) = -k * y',
]
"""


@pytest.fixture(scope="module")
def two_masses():
    return kirchhoff.compile(TWO_MASSES)


@pytest.fixture(scope="module")
def decay():
    return kirchhoff.compile(DECAY)


def two_masses_closed_form(t, g=10.0):
    """Temperatures (K) of the hot (1 kJ/K, 100 degC) and cold (2 kJ/K, 20 degC) bodies."""
    c1, c2 = 1000.0, 2000.0
    t1, t2 = 373.15, 293.15
    mean = (c1 * t1 + c2 * t2) / (c1 + c2)
    dt = (t1 - t2) * np.exp(-g * (1 / c1 + 1 / c2) * np.asarray(t))
    return mean + c2 / (c1 + c2) * dt, mean - c1 / (c1 + c2) * dt


# Compiling.


def test_compile_from_path_str_and_text(two_masses, decay):
    assert two_masses.name == "two_masses"
    assert kirchhoff.compile(str(TWO_MASSES)).name == "two_masses"
    assert decay.name == "decay"
    assert "hot.T" in two_masses.outputs
    assert two_masses.unit("hot.T") == "K"
    assert "two_masses" in repr(two_masses)


def test_compile_text_resolves_uses_against_base():
    text = TWO_MASSES.read_text()
    m = kirchhoff.compile(text, base=TWO_MASSES.parent)
    assert m.name == "two_masses"


def test_missing_file_is_a_kirchhoff_error(tmp_path):
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        kirchhoff.compile(tmp_path / "nope.toml")
    assert e.value.code is None or CODE.match(e.value.code)
    assert "nope.toml" in str(e.value)


# Parameters.


def test_params_get_set_and_dependents(decay):
    p = decay.params()
    assert p.get("k") == 0.5
    assert p["k2"] == 1.0
    p.set("k", 2.0)
    assert p["k"] == 2.0
    assert p["k2"] == 4.0, "dependent parameters follow"
    p["k"] = 3.0
    assert p.get("k2") == 6.0
    assert "k" in p and "nope" not in p
    assert len(p) == len(p.names) == 2
    assert p.to_dict() == {"k": 3.0, "k2": 6.0}
    q = p.copy()
    q["k"] = 1.0
    assert p["k"] == 3.0, "copies are independent"
    assert decay.params()["k"] == 0.5, "params() is a fresh default set"


def test_unknown_parameter_raises_with_code(decay):
    p = decay.params()
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        p.get("kk")
    assert e.value.code == "param::E001"
    assert e.value.codes == ("param::E001",)
    assert "did you mean `k`?" in str(e.value) and "`did" not in str(e.value)
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        p["nope"] = 1.0
    assert e.value.code == "param::E001"
    assert isinstance(e.value, Exception)


def test_set_table_changes_a_schedule():
    m = kirchhoff.compile(EV_MODEL)
    p = m.params()
    x = p.table_x("batt_heat")
    assert len(x) == 8
    p.set_table("batt_heat", x, np.full(len(x), 1000.0))
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        p.set_table("batt_heat", x[:3], [0.0, 0.0, 0.0])
    assert e.value.code == "param::E003"
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        p.set_table("no_such_table", [0.0], [0.0])
    assert e.value.code == "param::E002"


# Simulation.


def test_two_masses_against_closed_form(two_masses):
    r = two_masses.simulate(600.0, interval=60.0, rtol=1e-8)
    assert len(r) == len(r.t) == 11
    assert isinstance(r.t, np.ndarray) and r.t.dtype == np.float64
    np.testing.assert_allclose(r.t, np.arange(0.0, 601.0, 60.0))
    hot, cold = two_masses_closed_form(r.t)
    np.testing.assert_allclose(r["hot.T"], hot, rtol=0, atol=1e-3)
    np.testing.assert_allclose(r["cold.T"], cold, rtol=0, atol=1e-3)
    assert r.units["hot.T"] == "K"
    assert "hot.T" in r.names and "hot.T" in r
    assert r.stats["steps"] > 0
    with pytest.raises(ValueError):
        r["hot.T"][0] = 0.0  # results are read-only


def test_parameters_change_results_without_recompiling(two_masses):
    p = two_masses.params()
    p["wall.G"] = 20.0
    r = two_masses.simulate(600.0, interval=600.0, rtol=1e-8, params=p)
    hot, _ = two_masses_closed_form(600.0, g=20.0)
    assert abs(r["hot.T"][-1] - hot) < 1e-3


def test_vars_start_and_every_step(decay):
    r = decay.simulate(1.0, start=0.5, vars=["x"], rtol=1e-8)
    assert r.names == ["x"]
    assert r.t[0] == 0.5 and r.t[-1] == 1.0
    assert len(r) > 3, "interval=None records every step"
    assert abs(r["x"][-1] - math.exp(-0.5 * 0.5)) < 1e-6
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        decay.simulate(1.0, vars=["nope"])
    assert e.value.code == "cli::E012"
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        r["xx"]
    assert e.value.code == "cli::E012"
    assert "did you mean `x`?" in str(e.value) and "`did" not in str(e.value)
    with pytest.raises(ValueError):
        decay.simulate(1.0, method="euler")


def test_restart_from_final_state_equals_continuous_run(two_masses):
    tol = dict(rtol=1e-9, atol_scale=1e-11)
    full = two_masses.simulate(600.0, interval=300.0, **tol)
    first = two_masses.simulate(300.0, interval=300.0, **tol)
    state = first.final_state
    assert state.t == 300.0 and not state.initial
    second = two_masses.simulate(600.0, interval=300.0, start_state=state, **tol)
    assert second.t[0] == 300.0 and second.t[-1] == 600.0
    for name in ("hot.T", "cold.T"):
        assert abs(second[name][-1] - full[name][-1]) < 1e-6
    # States survive pickling (for worker processes) and can be built by hand.
    again = pickle.loads(pickle.dumps(state))
    assert again.t == state.t and np.array_equal(again.y, state.y)
    manual = kirchhoff.State(state.t, state.y, state.d)
    third = two_masses.simulate(600.0, interval=300.0, start_state=manual, **tol)
    assert np.array_equal(third["hot.T"], second["hot.T"])


def test_esdirk_and_the_initial_state(decay):
    r = decay.simulate(1.0, interval=0.5, method="esdirk34", rtol=1e-8, atol_scale=1e-10)
    assert abs(r["x"][-1] - math.exp(-0.5)) < 1e-6
    s = decay.initial_state()
    assert s.initial and list(s.y) == [1.0]


def test_to_pandas_and_to_dict(two_masses):
    pd = pytest.importorskip("pandas")
    r = two_masses.simulate(60.0, interval=30.0)
    df = r.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == r.names
    assert df.index.name == "time"
    np.testing.assert_array_equal(df["hot.T"].to_numpy(), r["hot.T"])
    d = r.to_dict()
    assert set(d) == {"time", *r.names}


def test_simulation_releases_the_gil():
    m = kirchhoff.compile(EV_MODEL)
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=tick)
    t.start()
    try:
        t0 = time.perf_counter()
        r = m.simulate(600.0, interval=600.0, rtol=1e-4, method="esdirk34")
        t1 = time.perf_counter()
    finally:
        stop.set()
        t.join()
    assert r.t[-1] == 600.0
    during = [x for x in ticks if t0 < x < t1]
    # With the GIL held the other thread could not run at all meanwhile.
    assert len(during) >= min(5, int((t1 - t0) / 0.01)), (len(during), t1 - t0)


# Saved models.


def test_save_and_load_give_identical_results(two_masses, tmp_path):
    ref = two_masses.simulate(600.0, rtol=1e-8)
    for binary in (False, True):
        path = tmp_path / f"m.{int(binary)}"
        two_masses.save(path, binary=binary)
        loaded = kirchhoff.load(path)
        r = loaded.simulate(600.0, rtol=1e-8)
        assert np.array_equal(r.t, ref.t)
        assert np.array_equal(r["hot.T"], ref["hot.T"])
        assert loaded.unit("hot.T") == "K"
    clone = pickle.loads(pickle.dumps(two_masses))
    assert np.array_equal(clone.simulate(600.0, rtol=1e-8)["cold.T"], ref["cold.T"])


def test_foreign_file_is_a_coded_error(tmp_path):
    path = tmp_path / "foreign.bin"
    path.write_bytes(b"\x00\x01 definitely not a model")
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        kirchhoff.load(path)
    assert e.value.code == "compiled::E001"


# Experiments.


def test_run_experiment_writes_results(tmp_path):
    out = tmp_path / "mini_dp"
    summary = kirchhoff.run_experiment(MINI_DP, out, threads=2)
    assert summary["name"] == "mini_dp"
    assert summary["dp_solutions"] > 0
    assert (out / "manifest.json").is_file()
    assert (out / "kpis.csv").is_file()
    runs = summary["runs"]
    assert {r["case"] for r in runs} >= {"none", "full", "dp"}
    for r in runs:
        assert 0.0 < r["kpis"]["range_km"] < 1000.0


def test_broken_experiment_is_a_kirchhoff_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[kirchhoff]\nversion = 1\n[experiment]\nname = 3\n")
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        kirchhoff.run_experiment(bad, tmp_path / "out")
    assert CODE.match(e.value.code or ""), str(e.value)


# Diagnostics.


def test_broken_model_raises_with_code_and_location():
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        kirchhoff.compile(BROKEN)
    err = e.value
    assert CODE.match(err.code), err.code
    assert err.code in err.codes
    assert err.file is not None and err.file.endswith("<string>")
    assert err.line == 8
    assert err.column is not None and err.column > 1
    assert err.code in str(err), "str() is the rendered report"
    assert "y" in str(err)


def test_error_attributes_exist_on_every_instance():
    e = kirchhoff.KirchhoffError("plain")
    assert e.code is None and e.file is None and e.line is None and e.codes == ()


def test_package_ships_type_information():
    from importlib import resources

    files = {p.name for p in resources.files("kirchhoff").iterdir()}
    assert "py.typed" in files
    assert any(f.endswith(".pyi") for f in files)


def test_the_ev_example_of_docs_python_md_prints_what_the_doc_says():
    """The first example of docs/python.md, run as written, prints the
    values of the doc's "which prints" block (so the doc follows the model)."""
    text = (ROOT / "docs" / "python.md").read_text()
    block = re.search(r"which prints.*?```\n(.*?)```", text, re.S).group(1)
    want = dict(re.findall(r"^(\w[\w ]*?)\s{2,}(-?[\d.]+)", block, re.M))
    assert set(want) == {"consumption", "range", "mean cabin", "battery end"}, block
    ev = kirchhoff.compile(str(EV_MODEL))
    p = ev.params()
    p["T_amb"] = 273.15 - 15.0
    x = p.table_x("batt_heat")
    p.set_table("batt_heat", x, np.where(x < 900.0, 3000.0, 0.0))
    run = ev.simulate(1800.0, interval=10.0, params=p, rtol=1e-4, atol_scale=1e-5,
                      method="esdirk34",
                      vars=["energy_Wh_per_km", "range_km", "mean_cabin_C", "batt.T", "cabinAir.T"])
    got = {
        "consumption": f"{run['energy_Wh_per_km'][-1]:.1f}",
        "range": f"{run['range_km'][-1]:.1f}",
        "mean cabin": f"{run['mean_cabin_C'][-1]:.1f}",
        "battery end": f"{run['batt.T'][-1] - 273.15:.1f}",
    }
    assert got == want


def test_max_steps_is_the_step_budget():
    """Too small a step budget raises sim::E003, whose text names the way out."""
    ev = kirchhoff.compile(str(EV_MODEL))
    with pytest.raises(kirchhoff.KirchhoffError) as e:
        ev.simulate(20.0, interval=20.0, max_steps=5)
    assert e.value.code == "sim::E003"
    assert "--max-steps" in str(e.value)
    assert len(ev.simulate(20.0, interval=20.0, max_steps=100_000)) == 2
