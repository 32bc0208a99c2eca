"""Times the EV model's FMU against `kirchhoff simulate` over the same 1800 s WLTC.

- Co-Simulation: 1800 calls of `fmi2DoStep` of 1 s each (FMPy's low-level API, so
  the loop adds one ctypes call per step), against the integration's own wall time
  inside `kirchhoff simulate --interval 1` (its `-v` statistics), both at rtol 1e-6.
  The ratio is the cost of one 1 s step relative to the same second inside one run.
- Model Exchange: FMPy's `simulate_fmu` with its CVode, for reference (the integrator
  and its Python callbacks are FMPy's, not Kirchhoff's).

    python bench/fmu/ev_dostep.py [--bin target/release/kirchhoff] [--repeat N]

Needs `cargo build --release -p kirchhoff -p kirchhoff-fmu` and `pip install fmpy`.
"""

import argparse
import re
import subprocess
import tempfile
import time
from pathlib import Path

import fmpy
from fmpy.fmi2 import FMU2Slave

ROOT = Path(__file__).resolve().parents[2]
EV = ROOT / "systems" / "ev_heat_pump" / "model.toml"
STOP = 1800.0


def simulate_wall(binary: Path) -> float:
    """Integration wall time of one `kirchhoff simulate` run, in seconds (from `-v`)."""
    r = subprocess.run(
        [str(binary), "-v", "simulate", str(EV), "--stop", str(STOP), "--interval", "1", "-o", "/dev/null"],
        capture_output=True, text=True, check=True,
    )
    m = re.search(r"wall time\s+([0-9.]+) ms", r.stderr)
    if not m:
        raise SystemExit(f"no wall time in:\n{r.stderr}")
    return float(m.group(1)) / 1e3


def cs_loop(fmu: Path, unzipped: str, step: float) -> float:
    md = fmpy.read_model_description(str(fmu))
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    s.instantiate()
    s.setupExperiment(tolerance=1e-6, startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    n = int(round(STOP / step))
    t0 = time.perf_counter()
    for k in range(n):
        s.doStep(currentCommunicationPoint=k * step, communicationStepSize=step)
    wall = time.perf_counter() - t0
    s.terminate()
    s.freeInstance()
    return wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "kirchhoff")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fmu = Path(tmp) / "ev.fmu"
        subprocess.run([str(args.bin), "export-fmu", str(EV), "-o", str(fmu), "--rtol", "1e-6", "-q"], check=True)
        unzipped = fmpy.extract(str(fmu), unzipdir=str(Path(tmp) / "x"))
        base = min(simulate_wall(args.bin) for _ in range(args.repeat))
        print(f"kirchhoff simulate, 1800 s, integration wall time: {base:.3f} s ({base / STOP * 1e3:.3f} ms per second)")
        for step in (1.0, 10.0):
            cs = min(cs_loop(fmu, unzipped, step) for _ in range(args.repeat))
            per = cs / (STOP / step)
            print(f"fmi2DoStep of {step:g} s: {cs:.3f} s for 1800 s, {per * 1e3:.3f} ms per step; "
                  f"ratio to the same {step:g} s inside one run: {cs / base:.2f}x")
        t0 = time.perf_counter()
        fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=STOP, output_interval=1.0,
                          relative_tolerance=1e-6, output=["range_km"])
        me = time.perf_counter() - t0
        print(f"Model Exchange under FMPy's CVode: {me:.3f} s ({me / base:.1f}x the integration in Rust)")


if __name__ == "__main__":
    main()
