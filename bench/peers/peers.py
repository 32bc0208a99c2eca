#!/usr/bin/env python3
"""Work-precision table of peer solvers on ROBER and CHEMAKZO (Bari test set).

scipy solve_ivp BDF and Radau (ODE forms: ROBER with y3' = k2 y2^2,
CHEMAKZO with the algebraic y6 = ks y1 y4 substituted) and CasADi IDAS
(both as DAEs). Same tolerances and mescd convention as the Rust side
(`cargo bench -p kirchhoff-sim --bench peers`):
  rtol = tol; atol = tol (CHEMAKZO), (1e-2, 1e-4, 1e-2) x tol (ROBER);
  IDAS takes one scalar abstol, so it gets the smallest component's.
  mescd = -log10 max_i |y_i - ref_i| / (1 + |ref_i|).
Timing: wall time of the solve only (problem/integrator construction
excluded), best of up to 3 repetitions.
"""
import math
import sys
import time

import numpy as np

ROB_REF = np.array([0.2083340149701255e-7, 0.8333360770334713e-13, 0.9999999791665050])
AKZO_REF = np.array([0.1150794920661702, 0.1203831471567715e-2, 0.1611562887407974,
                     0.3656156421249283e-3, 0.1708010885264404e-1, 0.4873531310307455e-2])
K1, K2, K3, K4, KBIG, KLA, KS, PO2, HEN = 18.7, 0.58, 0.09, 0.42, 34.4, 3.3, 115.83, 0.9, 737.0


def mescd(y, ref):
    err = np.max(np.abs(np.asarray(y) - ref) / (1.0 + np.abs(ref)))
    return -math.log10(err) if err > 0 else float("inf")


def timed(fn, reps=3):
    best, out = float("inf"), None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        best = min(best, dt)
        if dt > 0.5:
            break
    return out, best * 1e3


def rob_rhs(t, y):
    return [-0.04 * y[0] + 1e4 * y[1] * y[2],
            0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2,
            3e7 * y[1] ** 2]


def rob_jac(t, y):
    return [[-0.04, 1e4 * y[2], 1e4 * y[1]],
            [0.04, -1e4 * y[2] - 6e7 * y[1], -1e4 * y[1]],
            [0.0, 6e7 * y[1], 0.0]]


def akzo_rates(y1, y2, y3, y4, y5, y6, sqrt):
    r1 = K1 * y1 ** 4 * sqrt(y2)
    r2 = K2 * y3 * y4
    r3 = K2 / KBIG * y1 * y5
    r4 = K3 * y1 * y4 ** 2
    r5 = K4 * y6 ** 2 * sqrt(y2)
    fin = KLA * (PO2 / HEN - y2)
    return [-2 * r1 + r2 - r3 - r4, -0.5 * r1 - r4 - 0.5 * r5 + fin, r1 - r2 + r3, -r2 + r3 - 2 * r4, r2 - r3 + r5]


def akzo_rhs(t, y):
    y6 = KS * y[0] * y[3]
    return akzo_rates(*y, y6, lambda v: math.sqrt(max(v, 0.0)))


def scipy_rows(tols):
    try:
        from scipy.integrate import solve_ivp
    except ImportError:
        print("# scipy not available", file=sys.stderr)
        return
    for method in ["BDF", "Radau"]:
        for tol in tols:
            atol = [1e-2 * tol, 1e-4 * tol, 1e-2 * tol]
            sol, ms = timed(lambda: solve_ivp(rob_rhs, (0, 1e11), [1.0, 0.0, 0.0], method=method, rtol=tol,
                                              atol=atol, jac=rob_jac, t_eval=[1e11]))
            row(f"scipy-{method}", "robertson", tol, mescd(sol.y[:, -1], ROB_REF) if sol.success else None, ms,
                sol.nfev)
        for tol in tols:
            y0 = [0.444, 0.00123, 0.0, 0.007, 0.0]
            sol, ms = timed(lambda: solve_ivp(akzo_rhs, (0, 180), y0, method=method, rtol=tol, atol=tol,
                                              t_eval=[180.0]))
            if sol.success:
                y = list(sol.y[:, -1]) + [KS * sol.y[0, -1] * sol.y[3, -1]]
                row(f"scipy-{method}", "chemakzo", tol, mescd(y, AKZO_REF), ms, sol.nfev)
            else:
                row(f"scipy-{method}", "chemakzo", tol, None, ms, sol.nfev)


def casadi_rows(tols):
    try:
        import casadi as ca
    except ImportError:
        print("# casadi not available", file=sys.stderr)
        return
    x = ca.SX.sym("x", 2)
    z = ca.SX.sym("z", 1)
    rob = {"x": x, "z": z,
           "ode": ca.vertcat(-0.04 * x[0] + 1e4 * x[1] * z[0], 0.04 * x[0] - 1e4 * x[1] * z[0] - 3e7 * x[1] ** 2),
           "alg": x[0] + x[1] + z[0] - 1}
    xa = ca.SX.sym("x", 5)
    za = ca.SX.sym("z", 1)
    rates = akzo_rates(*[xa[i] for i in range(5)], za[0], ca.sqrt)
    akzo = {"x": xa, "z": za, "ode": ca.vertcat(*rates), "alg": KS * xa[0] * xa[3] - za[0]}
    for tol in tols:
        # The start values are consistent, so IDACalcIC (which fails here) is
        # skipped; IDAS's own first-step guess from tout = 1e11 fails, so
        # step0 is given (as diffsol estimates its own).
        opts = {"reltol": tol, "abstol": 1e-4 * tol, "max_num_steps": 1000000, "calc_ic": False, "step0": 1e-6}
        f = ca.integrator("rob", "idas", rob, 0.0, [1e11], opts)
        try:
            r, ms = timed(lambda: f(x0=[1.0, 0.0], z0=[0.0]))
        except RuntimeError as e:
            row("casadi-IDAS", "robertson", tol, None, float("nan"), None)
            continue
        y = [float(r["xf"][0]), float(r["xf"][1]), float(r["zf"][0])]
        row("casadi-IDAS", "robertson", tol, mescd(y, ROB_REF), ms, None)
    for tol in tols:
        opts = {"reltol": tol, "abstol": tol, "max_num_steps": 1000000, "calc_ic": False, "step0": 1e-6}
        f = ca.integrator("akzo", "idas", akzo, 0.0, [180.0], opts)
        try:
            r, ms = timed(lambda: f(x0=[0.444, 0.00123, 0.0, 0.007, 0.0], z0=[KS * 0.444 * 0.007]))
        except RuntimeError as e:
            row("casadi-IDAS", "chemakzo", tol, None, float("nan"), None)
            continue
        y = [float(r["xf"][i]) for i in range(5)] + [float(r["zf"][0])]
        row("casadi-IDAS", "chemakzo", tol, mescd(y, AKZO_REF), ms, None)


def row(tool, problem, tol, sc, ms, nfev):
    sc_s = f"{sc:7.2f}" if sc is not None else "   fail"
    ev = f"{nfev:>7}" if nfev is not None else "      -"
    print(f"{tool:<22} {problem:<10} {tol:7.0e} {sc_s} {ms:10.3f} {ev}", flush=True)


if __name__ == "__main__":
    tols = [10.0 ** -k for k in range(4, 11)]
    print(f"{'tool':<22} {'problem':<10} {'tol':>7} {'mescd':>7} {'time_ms':>10} {'nfev':>7}")
    casadi_rows(tols)
    # scipy takes seconds per ROBER solve at tight tolerances: stop at 1e-8.
    if "--no-scipy" not in sys.argv:
        scipy_rows([10.0 ** -k for k in range(4, 9)])
