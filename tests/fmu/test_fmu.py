"""FMUs exported by `kirchhoff export-fmu`, checked by FMPy (run by `.ci/python.sh`).

Every FMU must pass `fmpy.validation.validate_fmu`; FMPy's simulations (Model
Exchange with FMPy's CVode, and Co-Simulation) must agree with `kirchhoff
simulate` on every variable at every sample, within 1e-4 of the variable's
magnitude; parameters set through FMPy must take effect without re-export.
"""

import os
import subprocess
from pathlib import Path

from ctypes import c_double

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi2 import FMU2Model, FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
# Every example system; `*.test.toml` files beside them are regression cases, not systems.
EXAMPLES = sorted(
    p for p in (ROOT / "systems" / "examples").glob("*.toml") if not p.name.endswith(".test.toml")
)
EV_MODEL = ROOT / "systems" / "ev_heat_pump" / "model.toml"
PROFILE = os.environ.get("KIRCHHOFF_PROFILE", "debug")
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
BIN = Path(os.environ.get("KIRCHHOFF_BIN", TARGET / PROFILE / "kirchhoff"))

# How long each example runs, and how often it is sampled.
HORIZON = {
    "algebraic_loop": (1.0, 0.1),
    "chain": (10.0, 0.5),
    "features": (600.0, 10.0),
    "grid": (5.0, 0.25),
    "rc_circuit": (0.05, 0.001),
    "thermostat": (20000.0, 100.0),
    "two_masses": (5.0, 0.05),
    "ev_heat_pump": (300.0, 5.0),
}
REL = 1e-4


def run(*args):
    r = subprocess.run([str(BIN), *map(str, args)], capture_output=True, text=True)
    if r.returncode != 0:
        raise AssertionError(f"kirchhoff {' '.join(map(str, args))} failed:\n{r.stderr}")
    return r


def model_name(path):
    return "ev_heat_pump" if path == EV_MODEL else path.stem


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """One FMU (ME and CS) per example system and one of the EV model."""
    if not BIN.exists():
        pytest.fail(f"{BIN} is not built (cargo build -p kirchhoff -p kirchhoff-fmu)")
    out = tmp_path_factory.mktemp("fmus")
    made = {}
    for path in [*EXAMPLES, EV_MODEL]:
        fmu = out / f"{model_name(path)}.fmu"
        run("export-fmu", path, "-o", fmu, "--rtol", "1e-9", "-q")
        made[model_name(path)] = (path, fmu)
    return made


def reference(path, stop, dt, tmp_path, sets=()):
    """`kirchhoff simulate` sampled every dt: {name: array}."""
    csv = tmp_path / f"{path.stem}.csv"
    args = ["simulate", path, "--stop", stop, "--interval", dt, "--rtol", "1e-9", "--atol", "1e-9", "-o", csv, "-q"]
    for s in sets:
        args += ["--set", s]
    run(*args)
    with open(csv) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    names = [h.split(" [")[0] for h in header]
    return {n: data[:, i] for i, n in enumerate(names)}


def real_names(fmu):
    md = fmpy.read_model_description(str(fmu))
    return [v.name for v in md.modelVariables if v.type == "Real" and v.causality in ("local", "output")
            and not v.name.startswith("der(")]


def assert_close(got, want, names, what):
    worst = (0.0, None)
    for n in names:
        a, b = np.asarray(got[n], dtype=float), np.asarray(want[n], dtype=float)
        assert a.shape == b.shape, f"{what}: {n}: {a.shape} samples vs {b.shape}"
        scale = max(np.max(np.abs(b)), 1e-12)
        err = np.max(np.abs(a - b)) / scale
        if err > worst[0]:
            worst = (err, n)
    assert worst[0] <= REL, f"{what}: `{worst[1]}` differs by {worst[0]:.3g} of its magnitude"


@pytest.mark.parametrize("name", [model_name(p) for p in [*EXAMPLES, EV_MODEL]])
def test_validate_fmu_reports_no_problem(fmus, name):
    _, fmu = fmus[name]
    assert validate_fmu(str(fmu)) == []


@pytest.mark.parametrize("kind", ["ModelExchange", "CoSimulation"])
@pytest.mark.parametrize("name", [model_name(p) for p in [*EXAMPLES, EV_MODEL]])
def test_fmpy_agrees_with_kirchhoff_simulate(fmus, name, kind, tmp_path):
    path, fmu = fmus[name]
    stop, dt = HORIZON[name]
    want = reference(path, stop, dt, tmp_path)
    names = [n for n in real_names(fmu) if n in want]
    assert names, "no variable to compare"
    res = fmpy.simulate_fmu(
        str(fmu),
        fmi_type=kind,
        stop_time=stop,
        output_interval=dt,
        relative_tolerance=1e-9,
        output=names,
        record_events=False,
    )
    # Compare at the reference's sample times; where FMPy recorded an
    # instant twice (an event), take the last row: Kirchhoff's outputs at an
    # event instant show the post-event values.
    t = np.asarray(res["time"])
    rows, keep = [], []
    for j, s in enumerate(want["time"]):
        hit = np.nonzero(np.abs(t - s) <= 1e-9 * max(1.0, abs(s)))[0]
        if len(hit):
            rows.append(hit[-1])
            keep.append(j)
    assert len(keep) >= len(want["time"]) - 1, "FMPy missed sample times"
    got = {n: np.asarray(res[n])[rows] for n in names}
    want = {n: want[n][keep] for n in names}
    assert_close(got, want, names, f"{name} {kind}")


def test_thermostat_switching_times_agree(fmus, tmp_path):
    """The heater's switching instants under FMPy's CVode and under Kirchhoff's BDF."""
    path, fmu = fmus["thermostat"]
    names = real_names(fmu)
    heater = [n for n in names if n.startswith("heater.") and n.endswith("on")] or \
             [n for n in names if n.startswith("heater.") and "Q" in n]
    assert heater, names
    var = heater[0]
    res = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=20000.0, output_interval=100.0,
                            relative_tolerance=1e-9, output=[var], record_events=True)
    t, v = res["time"], res[var]
    fmpy_switch = t[1:][np.diff(v) != 0]
    csv = tmp_path / "steps.csv"
    run("simulate", path, "--stop", 20000, "--rtol", "1e-9", "--vars", var, "-o", csv, "-q")
    data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    ours = data[1:, 0][np.diff(data[:, 1]) != 0]
    assert len(ours) >= 3, "the thermostat must switch several times"
    assert len(fmpy_switch) == len(ours), (fmpy_switch, ours)
    np.testing.assert_allclose(fmpy_switch, ours, rtol=0, atol=1e-6 * 20000.0)


def test_parameters_set_through_fmpy_take_effect(fmus, tmp_path):
    path, fmu = fmus["thermostat"]
    stop, dt = HORIZON["thermostat"]
    want = reference(path, stop, dt, tmp_path, sets=["T_out=263.15"])
    default = reference(path, stop, dt, tmp_path)
    names = [n for n in real_names(fmu) if n in want]
    for kind in ["ModelExchange", "CoSimulation"]:
        res = fmpy.simulate_fmu(str(fmu), fmi_type=kind, stop_time=stop, output_interval=dt,
                                relative_tolerance=1e-9, output=names, start_values={"T_out": 263.15})
        got = {n: res[n][: len(want["time"])] for n in names}
        assert_close(got, {n: want[n] for n in names}, names, f"thermostat {kind} with T_out set")
        assert not np.allclose(got["room.T"], default["room.T"][: len(got["room.T"])]), "the parameter had no effect"


def instantiate(fmu, tmp_path, cls, kind):
    md = fmpy.read_model_description(str(fmu))
    unzipped = fmpy.extract(str(fmu), unzipdir=str(tmp_path / kind))
    code = md.coSimulation.modelIdentifier if kind == "cs" else md.modelExchange.modelIdentifier
    inst = cls(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=code, instanceName="t")
    inst.instantiate()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md, inst, vr


def test_cs_state_get_set_and_serialise_restart_exactly(fmus, tmp_path):
    _, fmu = fmus["thermostat"]
    md, s, vr = instantiate(fmu, tmp_path, FMU2Slave, "cs")
    t = 0.0
    for _ in range(10):
        s.doStep(currentCommunicationPoint=t, communicationStepSize=500.0)
        t += 500.0
    state = s.getFMUstate()
    blob = s.serializeFMUstate(state)
    ahead = []
    for k in range(10):
        s.doStep(currentCommunicationPoint=t + 500.0 * k, communicationStepSize=500.0)
        ahead.append(s.getReal([vr["room.T"]])[0])
    s.setFMUstate(state)
    again = []
    for k in range(10):
        s.doStep(currentCommunicationPoint=t + 500.0 * k, communicationStepSize=500.0)
        again.append(s.getReal([vr["room.T"]])[0])
    restored = s.deSerializeFMUstate(blob)
    s.setFMUstate(restored)
    third = []
    for k in range(10):
        s.doStep(currentCommunicationPoint=t + 500.0 * k, communicationStepSize=500.0)
        third.append(s.getReal([vr["room.T"]])[0])
    assert ahead == again == third
    s.freeFMUstate(state)
    s.freeFMUstate(restored)
    s.terminate()
    s.freeInstance()


def test_me_directional_derivative_matches_finite_differences(fmus, tmp_path):
    """fmi2GetDirectionalDerivative (symbolic, algebraics eliminated) against differences of fmi2GetDerivatives."""
    _, fmu = fmus["ev_heat_pump"]
    md, m, vr = instantiate(fmu, tmp_path, FMU2Model, "me")
    nx = md.numberOfContinuousStates
    m.newDiscreteStates()
    m.enterContinuousTimeMode()
    buf = (c_double * nx)()
    m.getContinuousStates(buf, nx)
    # Away from the start, where every temperature equals the ambient one and
    # the heat paths' max(0, ΔT) kinks all sit at the evaluation point.
    rng = np.random.default_rng(3)
    x = np.array(buf[:])
    x = x * (1 + 0.01 * rng.normal(size=nx)) + 0.01 * rng.normal(size=nx)
    unknown = [d.variable.valueReference for d in md.derivatives]
    known = [d.variable.derivative.valueReference for d in md.derivatives]
    # A direction scaled to each state's magnitude (energies in J, temperatures in K).
    seed = rng.normal(size=nx) * np.maximum(np.abs(x), 1.0)
    m.setContinuousStates((c_double * nx)(*x), nx)
    dd = np.array(m.getDirectionalDerivative(unknown, known, list(seed)))

    def f(xv):
        m.setContinuousStates((c_double * nx)(*xv), nx)
        out = (c_double * nx)()
        m.getDerivatives(out, nx)
        return np.array(out[:])

    # Large enough that the algebraic unknowns' Newton tolerance does not show.
    h = 1e-5
    fd = (f(x + h * seed) - f(x - h * seed)) / (2 * h)
    scale = np.max(np.abs(fd))
    assert scale > 0
    assert np.max(np.abs(dd - fd)) <= 1e-4 * scale, np.max(np.abs(dd - fd)) / scale
    m.terminate()
    m.freeInstance()


def test_wrong_guid_is_refused_with_a_coded_message(fmus, tmp_path, capfd):
    _, fmu = fmus["thermostat"]
    md = fmpy.read_model_description(str(fmu))
    unzipped = fmpy.extract(str(fmu), unzipdir=str(tmp_path / "guid"))
    s = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzipped,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="g")
    with pytest.raises(Exception, match="Failed to instantiate"):
        s.instantiate(loggingOn=True)
    assert "fmu::E102" in capfd.readouterr().out


def test_unknown_value_reference_is_an_error_not_a_crash(fmus, tmp_path, capfd):
    _, fmu = fmus["thermostat"]
    md, s, vr = instantiate(fmu, tmp_path, FMU2Slave, "cs")
    with pytest.raises(Exception):
        s.getReal([10_000])
    with pytest.raises(Exception):
        s.setReal([vr["room.T"]], [300.0])
    out = capfd.readouterr().out
    assert "fmu::E103" in out
    s.doStep(currentCommunicationPoint=0.0, communicationStepSize=10.0)
    s.terminate()
    s.freeInstance()
