"""Learning from repeated welds: convergence per controller, on and off the model, over 20 seeds.

Writes docs/learning.md and its figures (docs/figures/learning_*.png). Every number in the
document is measured here, by the library's own repeated-weld driver
(:func:`fswmpc.learning.repeat.repeat_welds`): the same part welded N times, another noise seed,
the disturbances shifted by up to +-1 mm and the plate up to +-1 degC warmer or cooler each time,
learning between welds with the default :class:`~fswmpc.learning.ilc.LearningParams`.

    python studies/learning.py            # about 10 minutes on one core
    python studies/learning.py --quick    # fewer seeds and welds, to try it out
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "studies"))

import learning_fair  # noqa: E402
from learning_report import FLOOR, INTRO, REGISTERED, SEEDS  # noqa: E402

from fswmpc.learning.floor import misalignment_floor_degC  # noqa: E402
from fswmpc.learning.plots import plot_convergence  # noqa: E402
from fswmpc.learning.repeat import repeat_welds, with_feedforward  # noqa: E402
from fswmpc.recipe import default_recipe_path, recipe_from_dict  # noqa: E402
from fswmpc.scenarios import SCENARIOS  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402

CONTROLLERS = ("integral", "smith", "mpc")
SCENARIO_NAMES = ("fig29", "corner")


def plants(model) -> dict[str, dict]:
    """The mismatch corners of tests/test_mismatch.py ([plant] keys), as factors on the model."""

    def scaled(**factors: float) -> dict:
        return {name: f * getattr(model, name) for name, f in factors.items()}

    return {
        "on model": {},
        "gains+30": scaled(Kp_T=1.3, K_F=1.3),
        "delays+25": scaled(Td_T=1.25, Td_F=1.25),
        "worst": scaled(Kp_T=1.3, K_F=1.3, Td_T=1.25, Td_F=1.25, fn_hz=0.7),
    }


def recipe_with_plant(plant: dict):
    data = load_toml(default_recipe_path())
    if plant:
        data["plant"] = plant
    return recipe_from_dict(data, "paper.toml" + (" with [plant] " + str(plant) if plant else ""))


def effort(it) -> tuple[float, float]:
    """Mean |dw*/dt| [rpm/s] and |dz*/dt| [mm/s] over the weld."""
    tr = it.trace
    Ts = float(np.median(np.diff(tr["t_s"])))
    return float(np.mean(np.abs(np.diff(tr["rpm_cmd"])))) / Ts, float(np.mean(np.abs(np.diff(tr["z_cmd_mm"])))) / Ts


def stop_of(res) -> str:
    it = next((it for it in res.iterations if it.stopped), None)
    return "-" if it is None else str(it.index + 1)


def convergence_tables(n: int, out: list[str], figs: Path, quick: bool) -> None:
    base = recipe_with_plant({})
    corners = plants(base.model)
    if quick:
        corners = {k: v for k, v in corners.items() if k in ("on model", "worst")}
    for sc_name in SCENARIO_NAMES:
        sc = SCENARIOS[sc_name]
        out += [f"### {sc.title}", ""]
        out += [
            "Largest |T* - T| [degC] of weld 1 (no table) to weld "
            f"{n}, normalised error of the last weld, the weld after which learning stopped, limit "
            "violations over all welds, and the mean command rates (actuator effort) of the first and the "
            "last weld.",
            "",
            "| plant | controller | dips per weld [degC] | error 1 -> last | stopped after | violations "
            "| effort rpm/s, weld 1 -> last | effort mm/s, weld 1 -> last |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        nominal = []
        for plant_name, plant in corners.items():
            recipe = recipe_with_plant(plant)
            for c in CONTROLLERS:
                res = repeat_welds(recipe, sc, c, n, seed=1)
                its = res.iterations
                dips = " ".join(f"{it.metrics.max_abs_err_T:.1f}" for it in its)
                viol = sum(it.metrics.limit_violations for it in its)
                (w0, z0), (w1, z1) = effort(its[0]), effort(its[-1])
                out.append(
                    f"| {plant_name} | {c} | {dips} | {its[0].error:.3f} -> {its[-1].error:.3f} | {stop_of(res)} "
                    f"| {viol} | {w0:.0f} -> {w1:.0f} | {z0:.3f} -> {z1:.3f} |"
                )
                if plant_name == "on model":
                    nominal.append(res)
                print(f"  {sc_name} {plant_name} {c}: {dips}", flush=True)
        png = figs / f"learning_{sc_name}.png"
        plot_convergence(nominal, str(png), title=f"{sc.title}: {n} welds, learning between welds")
        out += ["", f"![convergence, {sc_name}](figures/{png.name})", ""]


def _ci95(x: np.ndarray) -> str:
    """Mean +- the half-width of its 95 % interval (t, n - 1)."""
    from scipy import stats

    half = stats.t.ppf(0.975, len(x) - 1) * float(np.std(x, ddof=1)) / np.sqrt(len(x))
    return f"{np.mean(x):+.4f} +- {half:.4f}"


def per_seed(errors: np.ndarray) -> np.ndarray:
    """Each seed's mean rise of the error per weld, (last - first) / changes: consecutive rises share
    a weld, so the seeds, not the rises, are the independent samples."""
    return (errors[:, -1] - errors[:, 0]) / (errors.shape[1] - 1)


def seed_study(n: int, seeds: int, reach: float, out: list[str]) -> None:
    """``seeds`` series of fig29: dips per weld against the floor, growth of the error from weld to
    weld against the same count of weld-to-weld changes with one table and no learning."""
    base = recipe_with_plant({})
    corners = plants(base.model)
    sc = SCENARIOS["fig29"]
    k = min(5, n - 1)  # weld 6: after five learned welds
    verdicts: list[str] = []
    out += [
        f"| plant | controller | dip of weld 1 [degC] | dip of weld {k + 1}: median / max [degC] "
        f"| seeds with weld {k + 1} <= 3 degC | seeds with the part > {reach:.2f} mm off on weld {k + 1} "
        "| largest rise, learned welds | largest rise, one table without learning "
        "| mean rise per weld, learned welds (95 %) | mean rise, one table (95 %) "
        "| seeds where learning stopped | violations |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for plant_name, c in (("on model", "mpc"), ("on model", "integral"), ("worst", "mpc")):
        recipe = recipe_with_plant(corners[plant_name])
        dips, errs, fixed, shifts, stopped, viol = [], [], [], [], 0, 0
        for s in range(1, seeds + 1):
            res = repeat_welds(recipe, sc, c, n, seed=1000 * s, keep_traces=False)
            dips.append([it.metrics.max_abs_err_T for it in res.iterations])
            errs.append([it.error for it in res.iterations])
            shifts.append(res.iterations[k].variation.jitter_mm)
            stopped += any(it.stopped for it in res.iterations)
            viol += sum(it.metrics.limit_violations for it in res.iterations)
            # the null: the same count of welds with this seed's last table, under new variations, no learning
            again = repeat_welds(
                with_feedforward(recipe, res.feedforward),
                sc,
                c,
                n - 1,
                learning=False,
                seed=1000 * s + 500,
                keep_traces=False,
            )
            fixed.append([it.error for it in again.iterations])
            viol += sum(it.metrics.limit_violations for it in again.iterations)
        d, e, f0 = np.array(dips), np.array(errs), np.array(fixed)
        learned_rises = np.diff(e[:, 1:], axis=1).ravel()
        fixed_rises = np.diff(f0, axis=1).ravel()
        off = np.abs(np.array(shifts))
        out.append(
            f"| {plant_name} | {c} | {np.median(d[:, 0]):.1f} | {np.median(d[:, k]):.2f} / {np.max(d[:, k]):.2f} "
            f"| {np.count_nonzero(d[:, k] <= 3.0)} of {seeds} | {np.count_nonzero(off > reach)} of {seeds} "
            f"| {learned_rises.max():+.4f} | {fixed_rises.max():+.4f} "
            f"| {_ci95(per_seed(e[:, 1:]))} | {_ci95(per_seed(f0))} | {stopped} of {seeds} | {viol} |"
        )
        print(
            f"  seeds {plant_name} {c}: weld {k + 1} dips median {np.median(d[:, k]):.2f} max {d[:, k].max():.2f}; "
            f"rises learned {learned_rises.max():+.4f} fixed {fixed_rises.max():+.4f}",
            flush=True,
        )
        mean = d.mean(axis=0)
        out_mean = ", ".join(f"{v:.2f}" for v in mean)
        out_max = ", ".join(f"{v:.2f}" for v in d.max(axis=0))
        _PER_WELD.append(f"| {plant_name} | {c} | {out_mean} | {out_max} |")
        if plant_name == "on model":
            _DIP_VS_FLOOR.append((c, d[:, k], np.array(shifts)))
        within = learned_rises.max() <= fixed_rises.max()
        verdicts.append(
            f"* {c}, {plant_name}: the largest rise between learned welds ({learned_rises.max():+.4f}) is "
            + ("at most" if within else "**above**")
            + f" the largest between welds of one table without learning ({fixed_rises.max():+.4f}); "
            + f"learning stopped itself in {stopped} of {seeds} seeds."
        )

    out += ["", *verdicts]


_DIP_VS_FLOOR: list[tuple[str, np.ndarray, np.ndarray]] = []


def plot_dip_vs_floor(png: Path, recipe, scenario) -> None:
    """Dip of the last weld of each seed against its part's shift, with the floor of a table learned in place."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fswmpc.plots.style import series_color

    fig, ax = plt.subplots(figsize=(5.6, 4.0), constrained_layout=True)
    x = np.linspace(-1.0, 1.0, 81)
    floor = [misalignment_floor_degC(scenario, recipe, v) for v in x]
    ax.plot(x, floor, "k-", lw=1.0, label="floor, table learned in place")
    ax.axhline(3.0, color="0.4", ls="--", lw=0.8, label="3 degC")
    top = 3.5
    for i, ((c, dip, shift), marker) in enumerate(zip(_DIP_VS_FLOOR, ("o", "s"), strict=False)):
        ax.scatter(shift, dip, marker=marker, color=series_color(c, i), label=f"{c}, weld 6 of each seed", alpha=0.8)
        top = max(top, float(dip.max()))
    ax.set(
        xlim=(-1.05, 1.05),
        ylim=(0, 1.15 * top),
        xlabel="the part's shift on that weld [mm]",
        ylabel="largest |T* - T| [degC]",
        title="fig29 after five learned welds",
    )
    ax.legend(loc="upper center", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.savefig(png, dpi=150)
    plt.close(fig)


_PER_WELD: list[str] = []


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--jobs", type=int, default=1, help="processes for the fair test and the registered series")
    args = ap.parse_args()
    n, seeds = (3, 2) if args.quick else (6, 20)
    t0 = time.time()
    figs = ROOT / "docs" / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    recipe, sc = recipe_with_plant({}), SCENARIOS["fig29"]
    floor_one = misalignment_floor_degC(sc, recipe, 1.0)
    reach = 3.0 / floor_one  # the floor is linear in the shift on the plate's first ramp
    out = [
        INTRO.format(
            when=time.strftime("%Y-%m-%d"),
            n=n,
            seeds=seeds,
            floor_half=misalignment_floor_degC(sc, recipe, 0.5),
            floor_one=floor_one,
            slope=floor_one / (recipe.plant.Kp_T * 1.0 / (sc.travel_mm_min / 60.0)),
            reach=reach,
            share=1.0 - reach,
        )
    ]
    convergence_tables(n, out, figs, args.quick)
    out.append(FLOOR.format(criterion=learning_fair.CRITERION))
    out += learning_fair.fair_section(args.jobs)
    out.append(REGISTERED.format(seeds=seeds, reg=learning_fair.REGISTRATION_MM))
    out += learning_fair.registered_section(seeds, args.jobs)
    out.append(
        SEEDS.format(
            seeds=seeds,
            n=n,
            n_learned=n - 1,
            n1=n - 1,
            share=1.0 - reach,
            all20=reach**seeds,
            ntr=seeds * (n - 2),
            reach=reach,
        )
    )
    seed_study(n, seeds, reach, out)
    png = figs / "learning_dip_vs_floor.png"
    plot_dip_vs_floor(png, recipe, sc)
    out += ["", f"![dip against the floor](figures/{png.name})"]
    out += [
        "",
        "Mean and largest dip [degC] per weld over the seeds:",
        "",
        f"| plant | controller | mean dip, weld 1 .. {n} | largest dip, weld 1 .. {n} |",
        "| --- | --- | --- | --- |",
        *_PER_WELD,
        "",
        f"Study time: {time.time() - t0:.0f} s.",
        "",
    ]
    path = ROOT / "docs" / "learning.md"
    path.write_text("\n".join(out))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
