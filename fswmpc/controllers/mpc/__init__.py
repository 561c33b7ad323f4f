"""Delay-aware model-predictive control of temperature and force (CasADi + DAQP or OSQP).

Prediction model: the recipe's coupled model at the control period
(:func:`fswmpc.models.discrete.discretize`, Table 1's whole-cell delays as
delay-line states: 17 states at 0.05 s), augmented with drifting input
disturbances and estimated by a stationary Kalman filter
(:mod:`fswmpc.controllers.observer`). Because the delays are states, the
optimiser knows that a command only shows up 0.3-0.4 s later, and because
the set-point schedules are known ahead (``Plan.T_ref``/``F_ref``), it moves
early enough for the measurement to meet the future set-point on time.

The problem solved every period. Outputs are predicted ``horizon_s`` ahead
(Ny = 40 samples); the commands are free over the samples a command can
still show in (Ny minus the longer delay), as per-period moves du = S v,
constant within blocks of growing length (``move_blocks``), with S = rate
limit x Ts so that the hard rate limits are the unit box |v| <= 1:

    min  sum_j wT ((T_j - T*_j)/T_sc)^2 + wF ((F_j - F*_j)/F_sc)^2
         + sum_j w_rpm ((dw_j - dw_ref_j)/(rpm_rate Ts))^2 + w_z ((dz_j - dz_ref_j)/(z_rate Ts))^2
         + w_slack (s_T^2 + s_F^2)
    s.t. |v_j| <= 1                                      (hard rate limits)
         u_min <= u_prev + sum_i<=j du_i <= u_max         (hard bounds, at block ends)
         T_j <= T_ceil + T_sc s_T,  F_j <= F_ceil + F_sc s_F,  s >= 0   (soft ceilings)

The reference moves du_ref are what a static inverse of the model would do
to follow the previewed set-points (spread over ``ref_smoothing_s``), plus
-Ts x the estimated disturbance slopes, plus the moves of the recipe's
``[feedforward]`` over the horizon. Following the preview and ramps is
therefore almost free (no lag on fig21, no lasting error after a ramp), and
the move weights damp only feedback corrections: that is what keeps the loop
stable for plants +-30 % in gain, +-25 % in delay, +-30 % in natural
frequency (``benchmarks/mismatch_sweep.py``). The previewed set-points are
clamped to the ceilings, so the optimiser never aims where the slack must
pay; ceiling rows nothing can change any more (inside the delay) are left
out. An open loop's command is a parameter of the problem (its program,
bounded and rate limited); its output has neither weight nor ceiling.

Feedforward (``Plan.feedforward``, offsets by position along the seam) is a
known future input: its values at the positions the tool will reach over
the horizon are parameters. The commands the QP chooses are the whole
commands sent; the model is driven by them less the feedforward (it
compensates a disturbance the model does not have, and the observer keeps
estimating only what the feedforward leaves), and following the
feedforward's moves is free. So the optimiser starts a feedforward move
early where the rate limits or bounds would otherwise delay it.

CasADi writes the problem once, symbolically, and yields the constant
Hessian and constraint matrix and the affine maps from the parameters
(estimate, last command, preview, programs, bounds) to the vectors q, l, u.
The QP solver (``solver``: DAQP by default, or OSQP; :mod:`fswmpc.controllers.qp_solver`)
is set up once per weld; each step only evaluates those maps (numpy), updates
q, l, u and solves warm-started (DAQP from the last active set: 1-2 iterations
per step here; OSQP from the last solution: ~20). The move parameterisation
and reference moves are shared with the nonlinear MPC
(:mod:`fswmpc.controllers.mpc.moves`), as are the previews, programs and fallback
around the optimiser (:mod:`fswmpc.controllers.mpc.predictive`). Condensed
(moves only) and sparse (moves, commands and states) forms are both
available and solve the same problem; the condensed one is the default: OSQP
needs ~20 iterations of a few microseconds on it and thousands of ten times
dearer ones on the sparse one, which is for OSQP only (``benchmarks/mpc_step_time.py``).

Safe answer: if the solver does not return "solved" (iteration or time limit,
numerical trouble) or the step overruns ``time_budget_ms`` (live only: a simulation
has no wall-time limit, ``Controller.wall_time_limits``), the step falls
back to the paper's integral law, which is kept aligned with the applied
commands every step so the switch is bumpless; the step is reported with
status "fallback" and the solver's status. Commands always pass the
recipe's limiter, so bounds and rate limits hold exactly whatever the solver
returned.

The softening check (:mod:`fswmpc.controllers.mpc.handover`): no linear prediction model
represents the material's softening past the recipe's soften onset, where a deeper plunge lowers
the force and the loop runs away (on the plant Kp_T 0.06, K_F 700, fn_hz 0.5, fig22, both the MPC
and the multi-stage MPC did). With the force loop closed, every step checks for its sign: the probe
past the onset and the force fallen by more than a force window within 1 s while z* did not
retreat. Then the weld is handed over to the paper's law for its remainder: z* backs off at the
rate limit to its shallowest command of the last 2 s, waits there 2 s, and the law runs from it,
its integrators tracking the applied commands; every step from then on is a "fallback" whose
solver status says "handed over to the paper's law" and why.

Multi-stage (robust) MPC, ``robust = "multistage"`` (``[controller.mpc_robust]``,
or ``[controller.mpc] robust``): the scenario-tree idea of do-mpc's robust MPC,
written as one QP. Scenarios (:mod:`fswmpc.controllers.mpc.scenarios`): the
corners of the recipe's ``[uncertainty]`` over ``robust_keys`` (2^n plants) and
the nominal ``[model]``, all in one state layout sized for the longest delays,
each with its own Kalman filter. Every scenario predicts its outputs from its own
estimate; the move blocks that start within ``robust_horizon_s`` (at least the
first, the one that is sent) are shared by all, the later ones are each
scenario's own (it may still react to what it will see: the tree's branches).
The cost is the expected one, sum_s w_s J_s, with w_s = ``robust_nominal_weight``
(30 in ``[controller.mpc_robust]``) for the nominal and 1 for each corner,
normalised: the corners' tracking terms would otherwise pull the shared move to a
compromise that tracks no plant well (on the nominal plant up to 4.5x the nominal
MPC's IAE at equal weights). The worst case max_s J_s of quadratic costs is a
second-order-cone problem, not a QP, and neither solver takes it. Bounds and rate
limits hold for every scenario's moves; every scenario's soft rows are penalised at
the full ``weight_slack`` (``weight_slack_F`` for the force rows) whatever its weight,
so a ceiling is as firm on each scenario plant as on the nominal. Slacks (``robust_slack``): by default one per
scenario, output and band edge over the horizon, as the nominal MPC's ceiling
slack (the largest violation pays); or one per soft row (every violation pays: on
the stiff, hot corners this pushed harder into the softening and ran away on 11 of
170 corner (plant, scenario) pairs against 2, both with ``robust_horizon_s`` = 0,
``docs/robust_mpc.md``). No s >= 0 rows: a slack never goes
negative at the optimum, and those rows made every active soft row degenerate for
OSQP. The soft rows sit on every ``robust_band_stride``-th sample of the horizon
(3 in ``[controller.mpc_robust]``, and its last): the outputs are smooth on that
scale, and OSQP's iterations go with the row count. The expected cost alone is not
cautious: the mean of the scenarios' static inverses asks for a larger move
than the nominal (1/K_F is convex), and on the stiff, hot corner a force step
then overshoots, the heat reaches the softening and the loop runs away. So
every scenario's closed outputs also keep a soft band: over the horizon, between
the output measured now and the set-points ahead (within ``ref_smoothing_s``,
so a ramp started before a step stays inside), widened by
``robust_band_T_degC``/``robust_band_F_N``; no scenario may overshoot. Its upper
edge is capped at the ceiling and shares the ceiling's row and slack. In
``[controller.mpc_robust]`` the filters follow a heat level more and a heat drift less,
the force error is weighted 40x and z* moves 10x (the force slack 10x the section's
``weight_slack``): with the
nominal MPC's settings the unconstrained law is unstable on the plants with Kp_T and
the temperature delay both high (the drift it follows for free is feedback too), and
z* serves the temperature once the spindle saturates.

Adaptive scenario weights (``robust_weights = "adaptive"``, off by default): the
expected cost's weights follow how well each scenario's filter predicts the
measurements, a multiple-model estimate of which plant the cell is. Each filter's
innovations give a Gaussian log-likelihood (scaled by ``robust_adapt_temper``: the
innovations also carry what no scenario models), faded over
``robust_adapt_memory_s``; the posterior (the fixed weights as the prior) is mixed
with the fixed weights at ``robust_adapt_prior``, so no scenario leaves the cost.
P and q are linear in the weights, so the QP is written once with the weights as a
symbol and, for adaptive weights, split into a common part and one part per scenario
(``QPData.weight_parts``); a step recombines q, and P (one KKT refactorisation)
only when a weight has moved by more than ``WEIGHT_STEP`` since it last did. The
linear analysis (``fswmpc.robustness.linear``) is that of the fixed weights.
The QP grows linearly with
the scenario count: ``benchmarks/mpc_step_time.py --scenarios 1,4,8,16`` measures it,
``benchmarks/dompc_compare.py`` solves the same problem with do-mpc (IPOPT) and
``studies/robust_mpc_corners.py`` checks it against the paper's controller on
every corner plant.
"""

from fswmpc.controllers.mpc.controller import MPCController, RobustMPCController, build_observer_gain
from fswmpc.controllers.mpc.moves import ParamLayout, move_block_lengths, reach_table
from fswmpc.controllers.mpc.qp import QPData, build_qp
from fswmpc.controllers.mpc.scenarios import ScenarioSet, scenario_set
from fswmpc.controllers.qp_solver import SOLVED

__all__ = [
    "SOLVED",
    "MPCController",
    "ParamLayout",
    "QPData",
    "RobustMPCController",
    "ScenarioSet",
    "build_observer_gain",
    "build_qp",
    "move_block_lengths",
    "reach_table",
    "scenario_set",
]
