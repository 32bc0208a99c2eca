#!/usr/bin/env python3
"""Calibration of the heat-pump EV model (systems/ev_heat_pump) to the paper's baselines.

Fits only the quantities the paper does not give, each within physical bounds, to the
baseline targets of Jeffs et al., Energies 2020, 13(22), 5980: Table 5 (243 Wh/km at
23 degC without HVAC), Table 8's no-heating and full-heating rows at -7 degC (energy, range,
mean cabin), and Table 6 (PTC-only ranges) with a low weight, since PAPER_NOTES.md shows that
table is internally inconsistent with eq. 9. Everything else is left out of the fit and
reported as validation (the -15 and 0 degC baselines here; the DP rows, Tables 9-11 and
Fig. 18 by the study experiments).

The model runs in `cargo run --release --example ev_kpis`, a process that answers one JSON
line of KPIs per JSON line of parameters. The fit is scipy's bounded trust-region least
squares (method "trf") on residuals scaled by each target's tolerance; the covariance of
the fitted parameters comes from the Jacobian at the optimum, J^T J, scaled by the residual
variance, and gives the standard errors, the correlation matrix and an identifiability
warning for every pair correlated beyond 0.95 and for near-zero singular values.

Usage (from the project root; tools/calibrate/run.sh makes the virtual environment):
    python tools/calibrate/ev_calibrate.py [--write]
--write replaces the generated section of systems/ev_heat_pump/CALIBRATION.md atomically.
"""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from scipy.optimize import least_squares

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
REPORT = os.path.join(ROOT, "systems", "ev_heat_pump", "CALIBRATION.md")
BEGIN = "<!-- generated:begin (tools/calibrate/run.sh --write) -->"
END = "<!-- generated:end -->"

# Free parameters: name, lower bound, upper bound, why these bounds.
FREE = [
    ("k_road", 0.85, 1.25, "road load and drivetrain scale on the MODELLING rough check (Crr 0.012, CdA 0.78 m^2)"),
    ("Ea_batt", 2.0e4, 4.0e4, "activation energy of the cell resistances: 20 kJ/mol (PyBaMM ECM example) to 40 kJ/mol (R0 12.9 times its 25 degC value at -15 degC; PyBaMM's Chen2020 graphite kinetics use 35 kJ/mol); above it the pack cannot deliver the WLTC's power at -15 degC"),
    ("C_batt", 2.6e5, 4.2e5, "pack heat capacity: 324 cells of about 1 kg at 0.8-1.1 kJ/(kg K), plus up to 20 % module metal"),
    ("m_air", 0.03, 0.12, "fresh-air flow of a winter blower, 0.03-0.12 kg/s"),
    ("k_panel", 0.8, 2.5, "scale on the panel conductance of the FASTSim 3 Bolt-like shell: an SUV has more glazing and surface (assumption)"),
    ("pcm_charge", 0.0, 1.0, "initial charge of the PCM store (share of its 4 kWh)"),
    ("m_htc", 0.10, 0.40, "HTC pump flow: 6-24 L/min, the range of electric auxiliary coolant pumps"),
]

# Targets: case, KPI, paper value, tolerance (the residual is (model - paper) / tolerance).
TARGETS = [
    ("t5_23", "energy", 243.0, 2.0, "Table 5"),
    ("none_m7", "energy", 405.8, 4.0, "Table 8, no heating"),
    ("none_m7", "range", 111.1, 1.5, "Table 8, no heating"),
    ("none_m7", "cabin", 11.2, 0.5, "Table 8, no heating"),
    ("full_m7", "energy", 373.8, 4.0, "Table 8, full heating"),
    ("full_m7", "range", 127.1, 1.5, "Table 8, full heating"),
    ("full_m7", "cabin", 9.0, 0.5, "Table 8, full heating"),
    ("t6_m15", "range", 119.0, 10.0, "Table 6 (low weight)"),
    ("t6_m5", "range", 126.0, 10.0, "Table 6 (low weight)"),
    ("t6_5", "range", 133.0, 10.0, "Table 6 (low weight)"),
    ("t6_15", "range", 170.0, 10.0, "Table 6 (low weight)"),
    ("t6_23", "range", 201.0, 10.0, "Table 6 (low weight)"),
]
FIT_CASES = sorted({t[0] for t in TARGETS})


class Model:
    """The KPI server process."""

    def __init__(self):
        subprocess.run(
            ["cargo", "build", "--release", "--locked", "--example", "ev_kpis"],
            cwd=ROOT,
            check=True,
        )
        exe = os.path.join(ROOT, "target", "release", "examples", "ev_kpis")
        self.p = subprocess.Popen(
            [exe], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self.calls = 0

    def kpis(self, params, cases=None):
        msg = {"params": params}
        if cases is not None:
            msg["cases"] = cases
        self.p.stdin.write(json.dumps(msg) + "\n")
        self.p.stdin.flush()
        line = self.p.stdout.readline()
        if not line:
            raise RuntimeError("ev_kpis stopped")
        self.calls += 1
        out = json.loads(line)
        for c, v in out.items():
            if "error" in v:
                raise RuntimeError(f"{c}: {v['error']}")
        return out


def to_params(x):
    return {name: float(v) for (name, *_), v in zip(FREE, x)}


def main():
    write = "--write" in sys.argv
    m = Model()
    lo = np.array([f[1] for f in FREE])
    hi = np.array([f[2] for f in FREE])
    scale = hi - lo
    # Start from the committed fit (model.toml), so that a re-run after a model change refines
    # it instead of wandering into another local minimum of this poorly identified problem; a
    # start from round values (1.10, 3.8e4, 3.6e5, 0.11, 2.2, 0.57, 0.25) ended at a weighted
    # sum of squares of 37.5 against 22.3 after the eq. 7 SOC change. Kept inside the box (a
    # start on a bound stalls the trust region there).
    x0 = np.array([1.066, 3.986e4, 3.044e5, 0.1184, 2.446, 0.4791, 0.342])
    x0 = np.minimum(np.maximum(x0, lo + 1e-3 * (hi - lo)), hi - 1e-3 * (hi - lo))
    x0 = np.clip(x0, lo, hi)

    def residuals(z):
        x = lo + z * scale
        k = m.kpis(to_params(x), FIT_CASES)
        r = np.array([(k[c][kpi] - ref) / tol for c, kpi, ref, tol, _ in TARGETS])
        print(f"eval {m.calls}: x = {np.array2string(x, precision=4)}, |r|^2 = {float(r @ r):.3f}", file=sys.stderr, flush=True)
        return r

    z0 = (x0 - lo) / scale
    fit = least_squares(
        residuals, z0, bounds=(0.0, 1.0), method="trf", diff_step=1e-2, x_scale=1.0, max_nfev=40
    )
    x = lo + fit.x * scale
    r = fit.fun
    dof = max(1, len(r) - len(x))
    s2 = float(r @ r) / dof
    # Jacobian in physical units: dr/dx = dr/dz / scale.
    J = fit.jac / scale
    sv = np.linalg.svd(fit.jac, compute_uv=False)
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((len(x), len(x)), np.nan)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    at_bound = [FREE[i][0] for i in range(len(x)) if fit.x[i] < 1e-3 or fit.x[i] > 1 - 1e-3]

    final = m.kpis(to_params(x))
    o = []
    o.append(f"Fit: scipy least_squares (trf), {fit.nfev} residual evaluations, {m.calls} KPI-server calls, "
             f"status {fit.status} ({fit.message}); weighted sum of squares {float(r @ r):.3f} "
             f"over {len(r)} targets and {len(x)} parameters.\n")
    o.append("| parameter | fitted | ± (1 σ) | bounds | start | why these bounds |")
    o.append("|---|---|---|---|---|---|")
    for i, (name, a, b, why) in enumerate(FREE):
        o.append(f"| `{name}` | {x[i]:.6g} | {se[i]:.2g} | {a:g} … {b:g} | {x0[i]:g} | {why} |")
    o.append("")
    o.append("| target | source | paper | model | residual / tolerance |")
    o.append("|---|---|---|---|---|")
    for (c, kpi, ref, tol, src), ri in zip(TARGETS, r):
        o.append(f"| {c}.{kpi} | {src} | {ref:g} | {final[c][kpi]:.1f} | {ri:+.2f} |")
    o.append("")
    o.append("Correlations of the fitted parameters (from the Jacobian at the optimum):\n")
    o.append("| | " + " | ".join(f"`{f[0]}`" for f in FREE) + " |")
    o.append("|---" * (len(FREE) + 1) + "|")
    for i, f in enumerate(FREE):
        o.append(f"| `{f[0]}` | " + " | ".join(f"{corr[i, j]:+.2f}" for j in range(len(FREE))) + " |")
    o.append("")
    o.append("Singular values of the scaled Jacobian: " + ", ".join(f"{v:.3g}" for v in sv) + ".\n")
    warnings = []
    for i in range(len(FREE)):
        for j in range(i + 1, len(FREE)):
            if abs(corr[i, j]) > 0.95:
                warnings.append(f"`{FREE[i][0]}` and `{FREE[j][0]}` (correlation {corr[i, j]:+.2f}): the targets cannot separate them")
    if sv[-1] < 1e-3 * sv[0]:
        warnings.append(f"the smallest singular value is {sv[-1] / sv[0]:.1e} of the largest: a direction in parameter space the targets do not see")
    for name in at_bound:
        warnings.append(f"`{name}` ends at a bound: the data push it further than its physical range allows")
    o.append("Identifiability: " + ("; ".join(warnings) + "." if warnings else "no pair correlated beyond 0.95 and no near-zero singular value.") + "\n")
    o.append("Out of the fit (validation), at the fitted values:\n")
    o.append("| case | Wh/km | range km | mean cabin °C | final battery °C | compressor kWh | PCM kWh | heat to battery kWh | cabin heat in the first 60 s kJ |")
    o.append("|---|---|---|---|---|---|---|---|---|")
    for c in ["none_m15", "full_m15", "none_m7", "full_m7", "none_0", "full_0"]:
        k = final[c]
        o.append(f"| {c} | {k['energy']:.1f} | {k['range']:.1f} | {k['cabin']:.1f} | {k['batt_C']:.1f} | "
                 f"{k['comp_kWh']:.2f} | {k['pcm_kWh']:.2f} | {k['q_batt_kWh']:.2f} | {k['q_cab_60s_kJ']:.0f} |")
    o.append("")
    o.append("Fitted values as TOML (copy into systems/ev_heat_pump/model.toml):\n")
    o.append("```toml")
    for i, (name, *_) in enumerate(FREE):
        o.append(f"{name} = {x[i]:.4g}")
    o.append("```")
    text = "\n".join(o) + "\n"
    if write:
        doc = open(REPORT, encoding="utf-8").read()
        b, e = doc.find(BEGIN), doc.find(END)
        if b < 0 or e < 0:
            sys.exit(f"{REPORT} has no generated section")
        new = doc[:b] + BEGIN + "\n\n" + text + "\n" + doc[e:]
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(REPORT))
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(new)
        os.replace(tmp, REPORT)
        print(f"wrote the generated section of {REPORT}", file=sys.stderr)
    else:
        print(text)


if __name__ == "__main__":
    main()
