"""The fair test of learning and the registered series, for docs/learning.md (run by studies/learning.py).

* The fair test (:func:`fswmpc.learning.fair.fair_test`): each controller learns fig29 over 5 welds
  with the part in place, then welds at shifts of 0, +-0.25 .. +-1 mm, 3 noise seeds each; every
  dip against 1.5 degC + 3.65 degC/mm x |s| (and 2.0 degC in place).
* The jittered series with registration: 20 seeds of 6 welds, each part +-1 mm off, each weld told
  where its part sits to within +-0.3 mm; the dip of weld 6 per seed.

    python studies/learning_fair.py [--jobs 2]   # these two sections alone, printed
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fswmpc.learning.fair import (  # noqa: E402
    FLOOR_SLOPE_DEGC_PER_MM,
    IN_PLACE_DEGC,
    MARGIN_DEGC,
    SEEDS,
    SHIFTS_MM,
    fair_test,
)
from fswmpc.learning.repeat import repeat_welds  # noqa: E402
from fswmpc.recipe import load_recipe  # noqa: E402
from fswmpc.scenarios import SCENARIOS  # noqa: E402

CONTROLLERS = ("integral", "smith", "mpc")
#: How well a registered weld knows where its part sits [mm], either way.
REGISTRATION_MM = 0.3


def _fair(c: str):
    return fair_test(load_recipe(), SCENARIOS["fig29"], c)


def fair_section(jobs: int = 1) -> list[str]:
    """The fair test's table: per shift the floor, the allowance and each controller's largest dip."""
    with ProcessPoolExecutor(jobs) as pool:
        results = list(pool.map(_fair, CONTROLLERS))
    out = [
        "| shift [mm] | floor [degC] | allowed [degC] | "
        + " | ".join(f"{r.controller}: largest of {SEEDS} [degC]" for r in results)
        + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in results) + " |",
    ]
    for j, s in enumerate(SHIFTS_MM):
        row = results[0].shifts[j]
        cells = []
        for r in results:
            x = r.shifts[j]
            cells.append(f"{x.dip_degC:.2f}" if x.passed else f"**{x.dip_degC:.2f}**")
        out.append(f"| {s:+g} | {row.floor_degC:.2f} | {row.allowed_degC:.2f} | " + " | ".join(cells) + " |")
    out.append("")
    for r in results:
        learned = ", ".join(f"{d:.1f}" for d in r.learned_dips_degC)
        w = r.worst
        verdict = "passes" if r.passed else "**fails**"
        out.append(
            f"* {r.controller} {verdict}: the learned welds dipped {learned} degC; least room at "
            f"{w.shift_mm:+g} mm ({w.dip_degC:.2f} against {w.allowed_degC:.2f} degC)."
        )
        print(f"  fair {r.controller}: " + " ".join(f"{x.shift_mm:+g}:{x.dip_degC:.2f}" for x in r.shifts), flush=True)
    return out


def _series(task: tuple[str, int, float | None]) -> tuple[float, float, float]:
    """(dip of weld 6, the part's shift, its registration error) of one seed's series."""
    c, s, reg = task
    res = repeat_welds(load_recipe(), SCENARIOS["fig29"], c, 6, seed=1000 * s, keep_traces=False, registration_mm=reg)
    v = res.iterations[5].variation
    return res.iterations[5].metrics.max_abs_err_T, v.jitter_mm, v.jitter_mm - (v.registered_mm or 0.0)


def registered_section(seeds: int, jobs: int = 1) -> list[str]:
    """Weld 6 of ``seeds`` jittered series, without and with registration, per controller."""
    out = [
        "| controller | part position | dip of weld 6: median / max [degC] | seeds with weld 6 <= 3 degC "
        "| largest part offset the table does not know, weld 6 [mm] |",
        "| --- | --- | --- | --- | --- |",
    ]
    with ProcessPoolExecutor(jobs) as pool:
        for c in CONTROLLERS:
            for reg in (None, REGISTRATION_MM):
                rows = list(pool.map(_series, [(c, s, reg) for s in range(1, seeds + 1)]))
                d = np.array([r[0] for r in rows])
                unknown = np.abs([r[2] for r in rows])
                what = "unknown (+-1 mm)" if reg is None else f"told to +-{reg:g} mm"
                out.append(
                    f"| {c} | {what} | {np.median(d):.2f} / {d.max():.2f} | {np.count_nonzero(d <= 3.0)} of {seeds} "
                    f"| {unknown.max():.2f} |"
                )
                print(f"  series {c} {what}: median {np.median(d):.2f} max {d.max():.2f}", flush=True)
    return out


CRITERION = (
    f"dip <= {MARGIN_DEGC:g} degC + {FLOOR_SLOPE_DEGC_PER_MM:g} degC/mm x |s| at every shift s "
    f"(so <= {MARGIN_DEGC:g} degC in place, within the {IN_PLACE_DEGC:g} degC asked there)"
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    print("\n".join(fair_section(args.jobs)))
    print("\n".join(registered_section(args.seeds, args.jobs)))


if __name__ == "__main__":
    main()
