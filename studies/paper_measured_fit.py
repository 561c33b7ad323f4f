"""Fit the force model to the paper's measured numbers: the recipe ``paper_measured.toml``.

Run:  python studies/paper_measured_fit.py
The paper's experiments disagree with Table 1's force model: the force loop's closed-loop time
constant was ~0.9 s (Fig. 22) and its gain margin 7 dB (p. 13), where Table 1 with Kc_F = 0.001
gives 2.15 s (simulated) and 9.65 dB. Two numbers fit two parameters: K_F (the effective
stiffness) and zeta, with fn (0.7 Hz, the observed 0.6-0.8 Hz oscillation), tau_z and the delay
kept. The time constant is measured as in the reproduction: the simulated cell's fig22 run,
time to 63 % of each 500 N step; the gain margin is the exact-delay margin of Kc_F/s x eq. (8).
Prints the fitted values for the recipe (which carries them as calibrated).
"""

from __future__ import annotations

from fswmpc.analysis import analyze_loop, integral_loops, solve_for
from fswmpc.loop import simulate
from fswmpc.recipe import load_recipe, recipe_from_dict
from fswmpc.scenarios import SCENARIOS

TARGET_TAU_S = 0.9  # Fig. 22: closed-loop time constant ~0.9 s
TARGET_GM_DB = 7.0  # p. 13: force loop gain margin 7 dB


def with_force(base, K_F: float, zeta: float):
    raw = {**base.raw, "model": {**base.raw["model"], "K_F": K_F, "zeta": zeta}}
    return recipe_from_dict(raw)


def zeta_for_gm(base, K_F: float) -> float:
    g = base.controller("integral")

    def gm(z: float) -> float:
        return analyze_loop(integral_loops(base.model.replace(K_F=K_F, zeta=z), g)["force"]).gain_margin_db

    z = solve_for(gm, TARGET_GM_DB, 0.05, 1.5)
    if z is None:
        raise RuntimeError(f"no zeta in 0.05-1.5 gives {TARGET_GM_DB} dB at K_F {K_F}")
    return z


def tau_for(base, K_F: float) -> float:
    r = with_force(base, K_F, zeta_for_gm(base, K_F))
    return simulate(r, SCENARIOS["fig22"], "integral").metrics.time_constant_F_s


def main() -> None:
    """Scan K_F with zeta holding the 7 dB margin: the time constant falls to a floor above 0.9 s
    (the delay's), so the fit is the smallest K_F on that floor (the least change from Table 1)."""
    base = load_recipe()
    scan = [(float(k), tau_for(base, float(k))) for k in range(600, 1601, 50)]
    for k, tau in scan:
        print(f"K_F {k:6.0f} N/mm  zeta {zeta_for_gm(base, k):.3f}  fig22 time constant {tau:.3f} s")
    floor = min(t for _, t in scan)
    K_F = min(k for k, t in scan if t <= floor + 1e-9)
    zeta = zeta_for_gm(base, K_F)
    r = with_force(base, K_F, zeta)
    m = simulate(r, SCENARIOS["fig22"], "integral").metrics
    gm = analyze_loop(integral_loops(r.model, r.controller("integral"))["force"]).gain_margin_db
    print(f"fit: K_F = {K_F:.0f} N/mm ({1e3 / K_F:.2f} mm/kN at the tool), zeta = {zeta:.3f}")
    print(
        f"check: fig22 time constant {m.time_constant_F_s:.3f} s (paper ~{TARGET_TAU_S:g}), force gain margin "
        f"{gm:.2f} dB (paper {TARGET_GM_DB:g})"
    )


if __name__ == "__main__":
    main()
