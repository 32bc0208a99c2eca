"""Times one Python `Model.simulate` of the EV model over the 1800 s WLTC against the
integration's own wall time measured in Rust (`Result.stats["wall_s"]`) in the same call,
so the difference is what the binding adds (argument handling, releasing the GIL, numpy
copies of the results).

    python bench/python/ev_wltc.py [--repeat N] [--interval DT]

Needs the package installed (see docs/python.md).
"""

import argparse
import statistics
import time
from pathlib import Path

import kirchhoff

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--interval", type=float, default=None, help="output interval (default: every step)")
    args = ap.parse_args()

    t = time.perf_counter()
    ev = kirchhoff.compile(ROOT / "systems" / "ev_heat_pump" / "model.toml")
    print(f"compile: {time.perf_counter() - t:.3f} s")
    p = ev.params()
    p["T_amb"] = 273.15 - 7.0
    py_s, rust_s = [], []
    for _ in range(args.repeat):
        t = time.perf_counter()
        r = ev.simulate(1800.0, interval=args.interval, params=p, rtol=1e-4, atol_scale=1e-5, method="esdirk34")
        py_s.append(time.perf_counter() - t)
        rust_s.append(r.stats["wall_s"])
    py_m, rust_m = statistics.median(py_s), statistics.median(rust_s)
    print(f"outputs: {len(r)} times x {len(r.names)} variables, {r.stats['steps']} steps")
    print(f"Python simulate (median of {args.repeat}): {py_m * 1e3:.1f} ms")
    print(f"Rust integration in the same calls:      {rust_m * 1e3:.1f} ms")
    print(f"ratio: {py_m / rust_m:.3f}")


if __name__ == "__main__":
    main()
