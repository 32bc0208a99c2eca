"""Generates the default equivalent-circuit tables of components/battery.toml.

Source: the PyBaMM "ECM example" parameter set (BSD-3), as summarised in
shared/MODELLING.md: DCIR 1 mOhm at 25 degC and 50 % SOC for a 100 Ah cell,
quadratic in SOC (1.2 mOhm at 0 % and 100 %), Arrhenius in temperature with
Ea = 20 kJ/mol; R0 = 40 % and R1 = 60 % of DCIR; C1 = tau/R1 with tau = 30 s.
Scaled to a 40 Ah cell: resistances times 2.5 (C1 then shrinks by 0.4, tau
stays 30 s). OCV(SOC) is that set's curve; it has no temperature dependence,
so every temperature row of the OCV table is the same.

Run `python3 tests/components/battery_tables.py` and paste the output into
components/battery.toml (it prints TOML table declarations).
"""

import math

EA = 20000.0  # J/mol
R_GAS = 8.314462618  # J/(mol K)
T_REF = 298.15  # K
SCALE = 100.0 / 40.0  # 100 Ah reference cell -> 40 Ah cell
TAU = 30.0  # s

SOC = [round(0.1 * i, 1) for i in range(11)]
T_C = [-30.0, -20.0, -10.0, 0.0, 10.0, 25.0, 40.0, 60.0]
T_K = [t + 273.15 for t in T_C]
OCV_SOC = [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0]
OCV_V = [3.200, 3.494, 3.625, 3.697, 3.854, 4.046, 4.187]


def dcir(soc, t):
    return SCALE * 1.0e-3 * (1.0 + 0.8 * (soc - 0.5) ** 2) * math.exp(EA / R_GAS * (1.0 / t - 1.0 / T_REF))


def fmt(v):
    return f"{v:.6g}"


def table2(name, x, y, f, unit, doc):
    rows = ",\n  ".join("[" + ", ".join(fmt(f(a, b)) for b in y) + "]" for a in x)
    print(f"# {doc}")
    print(f"[components.BatteryPack.tables.{name}]")
    return rows


def main():
    tk = ", ".join(fmt(t) for t in T_K)
    soc = ", ".join(fmt(s) for s in SOC)
    for name, frac, unit, doc in [
        ("R0", 0.4, "Ohm", "Series resistance of one cell, R0(T, SOC)."),
        ("R1", 0.6, "Ohm", "RC-branch resistance of one cell, R1(T, SOC)."),
    ]:
        rows = ",\n  ".join("[" + ", ".join(fmt(frac * dcir(s, t)) for s in SOC) + "]" for t in T_K)
        print(f"tables.{name} = {{ x = [{tk}], y = [{soc}], arg_units = [\"K\", \"1\"], unit = \"{unit}\", values = [\n  {rows}] }}")
    rows = ",\n  ".join("[" + ", ".join(fmt(TAU / (0.6 * dcir(s, t))) for s in SOC) + "]" for t in T_K)
    print(f"tables.C1 = {{ x = [{tk}], y = [{soc}], arg_units = [\"K\", \"1\"], unit = \"F\", values = [\n  {rows}] }}")
    osoc = ", ".join(fmt(s) for s in OCV_SOC)
    rows = ",\n  ".join("[" + ", ".join(fmt(v) for _ in T_K) + "]" for v in OCV_V)
    print(f"tables.OCV = {{ x = [{osoc}], y = [{tk}], arg_units = [\"1\", \"K\"], unit = \"V\", values = [\n  {rows}] }}")
    # Sanity check against MODELLING.md (100 Ah cell, R0 at 50 % SOC).
    for tc, ref in [(-20, 1.679), (-10, 1.170), (0, 0.837), (20, 0.459), (40, 0.272)]:
        r0 = 0.4 * dcir(0.5, tc + 273.15) / SCALE * 1e3
        assert abs(r0 - ref) < 0.002, (tc, r0, ref)


main()
