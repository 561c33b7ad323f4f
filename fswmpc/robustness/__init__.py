"""Choosing the controller for a recipe: robustness sweeps, tuning and selection.

* :mod:`~fswmpc.robustness.linear` -- linear closed-loop stability of each controller on a plant off its model;
* :mod:`~fswmpc.robustness.sweep` -- the Monte-Carlo sweep over plants drawn from ``[uncertainty]``
  (local cores or a Dask cluster, reproducible from the seed);
* :mod:`~fswmpc.robustness.summary` -- per-controller figures, the score, the worst draws as recipes;
* :mod:`~fswmpc.robustness.tuning` -- largest gains within exact-delay margins; the MPC's search;
* :mod:`~fswmpc.robustness.selection` -- tune, sweep, rank, and write the chosen controller into a recipe.
"""
