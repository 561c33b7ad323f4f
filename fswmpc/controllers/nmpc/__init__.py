"""Nonlinear MPC: the delay-aware MPC whose prediction knows that the material softens (CasADi + DAQP).

Why: the linear MPCs run away when the tool gets hot. A force step overshoots, the deeper plunge
heats the tool past the soften onset, the force falls as z* rises, and a loop whose model says
"deeper is more force" keeps plunging to the z* limit. No linear prediction model can have that
sign change; this one carries it.

Prediction model (:mod:`fswmpc.controllers.nmpc.problem`): the recipe's linear model with the
whole-cell delays as delay-line states and drifting input disturbances (the linear MPC's, the
same move blocks, reference moves, weights, scales, bounds, rate limits and soft ceilings),
followed by the [material]'s softening of the force, ``fswmpc.models.simulated_cell.softening_factor`` (one
description, imported: the simulator's):

    F = s(T_probe) (F_lin0 + F_lin) - F0

Real-time iteration: each control period one Gauss-Newton SQP step (``sqp_iterations``, 1 by
default) from the last solution shifted one period on. CasADi writes the problem once: the linear
prediction's affine maps, extracted as matrices, and a function of the softening and its
derivatives over the horizon; a step evaluates them (numpy products, one CasADi call) and solves
one QP on a fixed pattern with the section's ``solver`` (DAQP by default, warm-started from the last
active set; or OSQP, from the shifted solution: :class:`fswmpc.controllers.qp_solver.PatternQP`).
The move blocks, reference moves, previews, programs and fallback are the linear MPC's own code
(:mod:`fswmpc.controllers.mpc.moves`, :mod:`fswmpc.controllers.mpc.predictive`).

The temperature ceiling (``T_ceiling_degC``, on the process's probe temperature) acts through z*
too when the temperature loop is open (``ceiling_T_by_z``): heat from a deeper plunge is what
softens the material. When a force set-point cannot be reached below it, the optimiser holds the
best force it can keep there; the step says so: status ``limited``, the term
``held_below_ceiling`` = 1 with the force it holds (``F_held_N``), and the solver status.

Observer: the linear MPC's stationary Kalman filter on the linear model, fed the *unsoftened*
force, the measured force divided by the softening factor at the measured probe temperature (the
filter's own estimate while the thermocouple is out): the linear filter around the trajectory,
exact where the model's softening is the cell's.

Safe answer as the MPC's: if the solver does not return "solved", or the step overruns
``time_budget_ms`` (live only), the paper's integral law, kept aligned with the applied commands
every step, gives the command and the step reports "fallback". Commands always pass the limiter.
Below the soften onset the problem is the linear MPC's (with ``[controller.nmpc]``'s settings),
so the linear closed-loop analysis of the MPC applies (``fswmpc.robustness.linear``).

The recipe's ``[feedforward]`` is added to the optimiser's command at the rate limits (as the
integral law does); the model is driven by the commands less it.
"""

from __future__ import annotations

from fswmpc.controllers.nmpc.controller import NMPCController, softening_of
from fswmpc.controllers.nmpc.problem import NMPCProblem, Softening, build_problem

__all__ = ["NMPCController", "NMPCProblem", "Softening", "build_problem", "softening_of"]
