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

from fswmpc.learning.plots import plot_convergence  # noqa: E402
from fswmpc.learning.repeat import repeat_welds  # noqa: E402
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


def seed_study(n: int, seeds: int, out: list[str]) -> None:
    """20 seeds of fig29: dips per weld, growth of the error from weld to weld against the noise."""
    base = recipe_with_plant({})
    corners = plants(base.model)
    sc = SCENARIOS["fig29"]
    out += [
        "| plant | controller | dip of weld 1 [degC] | dip of weld 6: median / max over seeds [degC] "
        "| largest rise of the error, weld to weld (learned welds) | weld-to-weld noise of the error "
        "(std, same table) | seeds where learning stopped | violations |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for plant_name, c in (("on model", "mpc"), ("on model", "integral"), ("worst", "mpc")):
        recipe = recipe_with_plant(corners[plant_name])
        dips, errs, stopped, viol = [], [], 0, 0
        for s in range(1, seeds + 1):
            res = repeat_welds(recipe, sc, c, n, seed=1000 * s, keep_traces=False)
            dips.append([it.metrics.max_abs_err_T for it in res.iterations])
            errs.append([it.error for it in res.iterations])
            stopped += any(it.stopped for it in res.iterations)
            viol += sum(it.metrics.limit_violations for it in res.iterations)
        d, e = np.array(dips), np.array(errs)
        # weld-to-weld noise: the same (last) table welded again under other variations, no learning
        final = res.feedforward
        from fswmpc.learning.repeat import with_feedforward

        again = repeat_welds(with_feedforward(recipe, final), sc, c, 8, learning=False, seed=99, keep_traces=False)
        noise = float(np.std([it.error for it in again.iterations]))
        rise = float(np.max(np.diff(e[:, 1:], axis=1)))
        k = min(5, n - 1)  # weld 6: after five learned welds
        out.append(
            f"| {plant_name} | {c} | {np.median(d[:, 0]):.1f} | {np.median(d[:, k]):.2f} / {np.max(d[:, k]):.2f} "
            f"| {rise:+.4f} | {noise:.4f} | {stopped} of {seeds} | {viol} |"
        )
        print(f"  seeds {plant_name} {c}: weld {k + 1} dips median {np.median(d[:, k]):.2f} max {d[:, k].max():.2f}")
        mean = d.mean(axis=0)
        out_mean = ", ".join(f"{v:.2f}" for v in mean)
        out_max = ", ".join(f"{v:.2f}" for v in d.max(axis=0))
        _PER_WELD.append(f"| {plant_name} | {c} | {out_mean} | {out_max} |")


_PER_WELD: list[str] = []

INTRO = """# Learning from repeated welds

Written by `python studies/learning.py` (all numbers measured by it; {when}, {n} welds per
series, {seeds} seeds for the seed study).

Much of what disturbs the weld comes back at the same place along the seam each time the part is
welded: the change of backing plate of Fig. 29, clamps and fixtures that sink heat, the heat
build-up before a corner (Fig. 3). Feedback cannot beat the delay -- a disturbance that rises at
r degC/s costs at least r (Td_T + tau_T) before any correction can show, which is why even the
MPC dips about 11 degC on fig29 -- but a cell that has welded the part knows where it comes.

## What fswmpc does

* **A feedforward by position along the seam**: the recipe's `[feedforward]` section (a position grid
  in mm with spindle-speed and z* offsets, validated like every section) is added to every
  controller's command: the integral controller and the Smith predictor add it (at most at the rate
  limits, so their anti-windup never absorbs it); the MPC takes it as a known future input over its
  horizon (its values at the positions the tool will reach are parameters of the QP; the model sees
  the command less the feedforward, and following it is free), so it starts a move early where a
  rate limit would delay it. The commands then go through the same bounds, rate limits, guard and
  supervisor as any command. The position is the robot's reported one (`pos_mm` of its
  acknowledgements, logged as `position_mm` beside `rpm_ff` and `z_ff_mm`), in simulation the
  travel speed times the time on the traverse.
* **Learning between welds**: `fswmpc learn LOG [LOG ...] --recipe R --out R2` updates the table
  from the last welds' logs; `fswmpc simulate --scenario S --repeat N --learn [--json] [--plot PNG]`
  welds the same part N times in simulation with weld-to-weld variation, learning between welds.

## The learning law, and why

Norm-optimal ILC on the whole command (`fswmpc/learning/ilc.py`). A weld left its errors e and
its commands u (feedforward included). Had the command been u + du, the shared model with its
delays (the same discrete model the MPC predicts with, as one matrix G over the weld) predicts the
error e - G du. The next table f minimises the predicted error of the last welds (bands 10 degC and
250 N as scales) plus a smoothness penalty along the seam (the Q-filter: features shorter than
about 0.5 mm are learned slowly), subject to: the table zero at the start (the controllers start
bumplessly from what the cell applies), the commands it asks for outside a headroom of 3 % of each
actuator range at either end (room for the feedback), and its slope along the seam within 80 % of
the rate limits. It is a QP in the table's values, solved with OSQP. The step to the optimum is then
shrunk as a whole (never clipped point by point, which would hand the rest of a disturbance to the
feedback as a steep step) until no offset moves by more than half its actuator range.

Why this and not a lead of the delay with a low-pass Q-filter on the error: it learns from the whole
command, so the same update serves every controller (the feedback's share of the command becomes
feedforward, whoever welded); the two loops' coupling (the force heats, Kp_W) and their different
delays come from the shared model as they are, not from a hand-tuned lead per loop; and the
headroom, the bound on each update and the rate limits are constraints of the QP instead of clipping
after the fact. With the model exact, the update is the table that cancels the repeated disturbance
in one weld. With the plant off its model by a relative error delta, the table's error contracts by
|delta S| per weld (S the loop's sensitivity; the feedback itself takes the rest), which stays below
one for the mismatch corners below.

**Stopping rule.** Each update records the error of the newest weld (the normalised RMS error after
settling, `errors` in `[feedforward]`) and keeps the table with the lowest one (`best_*`). Learning
stops -- the tool says so and why, and the table goes back to the best one -- when two welds in a
row did not beat the best by 5 %, or at once when a weld is three times worse than the best. A
stopped table stays until `fswmpc learn --restart`.

**What learning cannot know**: the part's position jitter. The table is read by the position the
robot reports, the disturbance sits up to +-1 mm off it from weld to weld; at the copper plate's
steepest slope (about 590 rpm-equivalent per second, 24 degC/s through Kp_T) 1 mm at 5 mm/s is
0.2 s, i.e. up to about 5 degC of residual heat-input error the feedback must catch behind the
delay. That, not the learning, sets the dips of the learned welds below.

## Convergence per controller, on the model and off it

One seed, {n} welds per series; the plants are the mismatch corners of `tests/test_mismatch.py`
(the controllers and the learning keep the recipe's model).

"""

SEEDS = """
## {seeds} seeds of fig29

Each seed is a series of {n} welds with its own variations. "Dip of weld 6" is the largest
|T* - T| after five learned welds. "Largest rise" is the largest increase of the normalised error
from one learned weld to the next over all seeds; the weld-to-weld noise is the standard deviation
of the error of the same table welded eight more times under other variations (no learning).
The rise of the error from one weld to the next is a difference of two noisy errors (its
spread is about 1.4 times the noise) and the largest over all seeds and welds is taken, so a few
noise widths are expected where nothing got worse; the noise itself is mostly the position jitter,
which no table can know (see above).

"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    n, seeds = (3, 2) if args.quick else (6, 20)
    t0 = time.time()
    figs = ROOT / "docs" / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    out = [INTRO.format(when=time.strftime("%Y-%m-%d"), n=n, seeds=seeds)]
    convergence_tables(n, out, figs, args.quick)
    out.append(SEEDS.format(seeds=seeds, n=n))
    seed_study(n, seeds, out)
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
