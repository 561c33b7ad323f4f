"""The figures' shared style: each controller's colour and legend name, and units typeset for print.

A controller keeps its colour in every figure (a comparison and a single run look alike); names
are the ones a reader of the paper knows.
"""

from __future__ import annotations

import matplotlib.pyplot as plt

COLORS = {"integral": "#1f77b4", "smith": "#2ca02c", "mpc": "#d62728", "mpc_robust": "#9467bd", "none": "#7f7f7f"}
#: Legend names of the controllers, as a reader of the paper knows them.
CONTROLLER_NAMES = {
    "integral": "integral (paper)",
    "smith": "Smith predictor",
    "mpc": "delay-aware MPC",
    "mpc_robust": "multi-stage MPC",
}
LOOP_NAMES = {"temperature": "temperature loop only", "force": "force loop only", "both": "both loops"}
NO_CONTROL = "no control"
SHOULDER_COLOR = "#ff7f0e"


def pretty(text: str) -> str:
    """Typeset the plain-text units of titles and notes (degC, +-) for a figure."""
    return text.replace("degC", "°C").replace("+-", "±").replace(" -> ", " → ")


def series_color(name: str, i: int) -> str:
    """The colour of controller ``name``, else the ``i``-th colour of matplotlib's cycle."""
    return COLORS.get(name, plt.rcParams["axes.prop_cycle"].by_key()["color"][i % 10])
