"""Figures in the paper's style: measured vs desired, the two commands, Bode plots and the Fig. 32 map.

One module per kind of figure, on shared style and layout helpers:

* :mod:`~fswmpc.plots.style` -- the controllers' colours and legend names, unit typesetting;
* :mod:`~fswmpc.plots.layout` -- panel helpers: y-range fitting, the legend band above the
  curves, labelled command limits;
* :mod:`~fswmpc.plots.runs` -- one or several simulated runs of a scenario (T, F, w*, z*);
* :mod:`~fswmpc.plots.ripple` -- Fig. 20's raw samples with the ripple at spindle frequency;
* :mod:`~fswmpc.plots.bode` -- Figs. 12, 14, 15, 17, 18 and 31: Bode plots with the paper's
  margins and bandwidths beside the model's;
* :mod:`~fswmpc.plots.crossover_map` -- Fig. 32, the integral force loop's stability limit over delay and
  natural frequency;
* :mod:`~fswmpc.plots.identification` -- measured vs identified model.

Figures are drawn off-screen (the Agg backend is selected here, before any figure module loads).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

from fswmpc.plots.bode import plot_closed_loop_bode, plot_force_bode, plot_loop_bode, plot_process_bode  # noqa: E402
from fswmpc.plots.crossover_map import plot_crossover_map  # noqa: E402
from fswmpc.plots.identification import plot_identification  # noqa: E402
from fswmpc.plots.ripple import plot_ripple  # noqa: E402
from fswmpc.plots.runs import plot_runs  # noqa: E402
from fswmpc.plots.style import CONTROLLER_NAMES  # noqa: E402

__all__ = [
    "CONTROLLER_NAMES",
    "plot_closed_loop_bode",
    "plot_crossover_map",
    "plot_force_bode",
    "plot_identification",
    "plot_loop_bode",
    "plot_process_bode",
    "plot_ripple",
    "plot_runs",
]
