"""Learning from repeated welds: a feedforward by position along the seam, learned between welds.

* :mod:`fswmpc.learning.record` -- what a weld leaves for learning (errors, commands, positions),
  from a simulation's trace or a weld log, and the error measure the stopping rule reads.
* :mod:`fswmpc.learning.lifted` -- the shared model as one matrix over a whole weld (delays included).
* :mod:`fswmpc.learning.ilc` -- the update (norm-optimal, a QP solved with OSQP) and the stopping rule.
* :mod:`fswmpc.learning.repeat` -- the same part welded N times in simulation, with weld-to-weld
  variation, learning between welds.
* :mod:`fswmpc.learning.floor` -- the error a part that sits off its place leaves under any table
  read by position (a lower bound for every controller).
* :mod:`fswmpc.learning.plots` -- the convergence figure.

The table itself is the recipe's ``[feedforward]`` (:mod:`fswmpc.recipe.feedforward`); every
controller applies it (:class:`fswmpc.controllers.base.Plan`).
"""
