"""The prose of docs/learning.md around the numbers ``studies/learning.py`` measures: its
introduction (what fswmpc does, which logs are learned from, the law, the floor), and the heads of
the fair test, the registered series and the seed study, each a ``str.format`` template.
"""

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
  from the last welds' logs (the newest must have been welded with R, its table included; which
  logs are refused, and why, below);
  `fswmpc simulate --scenario S --repeat N --learn [--json] [--plot PNG]`
  welds the same part N times in simulation with weld-to-weld variation, learning between welds.

## Which logs are learned from

A table learned from a weld that is not the part's teaches the next weld the wrong disturbance,
so `fswmpc learn` refuses, before it learns anything, every log that does not qualify, with one
line naming the log, why, and what to give instead (exit status 2):

* **The weld completed**: the log's end row says `completed` (and its run manifest, if it has
  ended, too). An aborted or interrupted weld is refused whole, not cut at the fault: its
  errors up to the abort already carry what stopped it (a frozen force reads as a force error,
  a tripped drive as a temperature error), and the seam after it was never welded, so a table
  learned from it is a table for the fault. A log with no end row (a crash, `kill -9`) is
  refused as unfinished. Within a completed weld, the periods the supervisor held (a reading
  unusable for a moment) add no error; degraded periods (an over-temperature) are learned from
  as they are.
* **Welded with the recipe learned**: the recipe kept in the log's run manifest (`fswmpc weld`
  keeps its whole text) must be R but for its `[feedforward]` (earlier welds of a series had
  earlier tables), and for the newest log R's `[feedforward]` too; the sections that differ are
  named. A log without a manifest (`fswmpc simulate --log`, with `--scenario`) must hold the
  set-points of that scenario with R, and the newest its table (its logged `rpm_ff`, `z_ff_mm`
  against R's `[feedforward]` at the logged positions).
* **Each log once**: the same file twice (by its resolved path: a link is the file it points
  to) or two files with the same content (a copy) would count one weld as several.
* **Something to learn**: at least 10 control periods, some of them after the scenario's
  settling window.

The files themselves are read as every log and manifest is (`fswmpc.logformat`): a regular file
of bounded size, valid CSV with the weld log's columns, a valid manifest; anything else is one
line naming the file and what is wrong.

## The learning law, and why

Norm-optimal ILC on the whole command (`fswmpc/learning/ilc.py`). A weld left its errors e and its
commands u (feedforward included). Had the command been u + du, the shared model with its delays
(the same discrete model the MPC predicts with, as one matrix G over the weld) predicts the error e
- G du. The next table f minimises the predicted error of the last welds (bands 10 degC and 250 N
as scales) plus a smoothness penalty along the seam (the Q-filter: features shorter than about 0.35
mm are learned slowly; at 0.5 mm it rounded the plate's corner at 119 mm enough to leave 1.4 degC
in place on the integral controller, above the fair test's 1.5 with noise), subject to: the table
zero at the start (the controllers start bumplessly from what the cell applies), the commands it
asks for outside a headroom of 3 % of each actuator range at either end (room for the feedback),
and its slope along the seam within 80 % of the rate limits. It is a QP in the table's values,
solved with OSQP. The step to the optimum is then shrunk as a whole (never clipped point by point,
which would hand the rest of a disturbance to the feedback as a steep step) until no offset moves
by more than half its actuator range.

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
robot reports; the part, and what sits on it (the backing plate, clamps, a corner), sits up to
+-1 mm off it from weld to weld. The surface ramps do not move with the part: the paper makes
fig29's -3 mm ramp by offsetting the programmed end point of the weld (section 5.3), so it belongs
to the robot's path and stays where the program puts it (a model that moved it with the part would
hand a learner 0.018 mm of z* per mm of shift, 20 s before the plate, to read the shift from). A table that cancels the
disturbance where it was learned leaves, on a weld whose part sits s mm further on, the residual
heat input h(t - s/v) - h(t). A controller learns of it only from the measured temperature, and
its answer reaches the measurement one whole-cell delay Td_T later, so the error that follows the
first Td_T of the residual is the plant's open-loop response to it: a lower bound of the dip for
any causal controller with that table (`fswmpc.learning.floor.misalignment_floor_degC`). For fig29 it is
{floor_half:.2f} degC at 0.5 mm and {floor_one:.2f} degC at 1 mm (the plate's first ramp,
{slope:.0f} rpm-equivalent per second, times Kp_T, times 0.2 s). So **3 degC cannot be reached on
a weld whose part sits more than {reach:.2f} mm off** (a uniform +-1 mm jitter does that on
{share:.0%} of welds), whatever the table and the controller. With the table learned in place, every
controller's measured dip sits above the floor (the fair test below); told where the part sits,
a weld reads the table by part position and the floor is that of what it is not told.

## Convergence per controller, on the model and off it

One seed, {n} welds per series; the plants are the mismatch corners of `tests/test_mismatch.py`
(the controllers and the learning keep the recipe's model).

"""

FLOOR = """
## The fair test: a table learned in place, welded with the part shifted

Each controller learns fig29 over 5 welds with the part in place (noise and the +-1 degC plate
variation on, no jitter), then welds with that table and the part shifted by s mm, 3 noise seeds
each (`fswmpc.learning.fair`, `studies/learning_fair.py`; one weld of it:
`fswmpc simulate --scenario fig29 --repeat 6 --learn --shift S --json`, whose `dip_degC` and
`floor_degC` are the last weld's). It passes if {criterion}. Bold: above the allowance.

**Why the MPC misses where the part sits far off.** A table learned s mm from where the part
sits leaves the heat input s times the table's slope along the seam: with the part 1 mm late, a
pulse of about +91 rpm-equivalent rising to +118 for 1.8 s, gone when the plate's ramps end. The
MPC's observer (a drifting disturbance: level and slope) takes the pulse as a drift, extrapolates
it over the horizon and meets its end with about 4.4 degC of over-correction. Tried and not kept:
reading a share of the observer's heat disturbance, where the table is steep, as an offset of the
table on the part (and reading the table that much further back): on the model it passes (3.86
degC at +1 mm, 1.25 in place), but on the worst mismatch corner the residual of a plant off its
model is read as an offset too and weld 6 of that series dips 11.1 degC instead of 6.1.

"""

REGISTERED = """
### Registration: the part's place told to the weld

`fswmpc weld --part-offset MM` (and `fswmpc simulate --part-offset MM`) tells the weld where the
part sits; the table is then read by part position, and a series learns in part positions. Weld 6
of {seeds} jittered series (the part +-1 mm off on every weld), without and with the place known
to within +-{reg:g} mm:

"""

SEEDS = """
## {seeds} seeds of fig29

Each seed is a series of {n} welds with its own variations. "Dip of weld {n}" is the largest
|T* - T| after {n_learned} learned welds. A table learned from jittered welds sits where their
disturbances were on average, not where this weld's is; wherever it sits, the weld's own shift is
uniform over +-1 mm, so at least {share:.0%} of welds have their part more than {reach:.2f} mm
from the table's place, where no controller gets below 3 degC (the floor above). {seeds} last welds all
at or below 3 degC therefore happen with a chance of at most {all20:.1%}. The column "part more
than {reach:.2f} mm off" counts the seeds whose last weld is that far from the average place.

Growth of the error: the error of a learned weld differs from the last one's by the weld-to-weld
variation even when nothing got worse. The fair comparison is the same count of weld-to-weld
changes where nothing can get worse: each seed's last table welded {n1} more times under new
variations, without learning. "Largest rise" is the largest increase of the normalised error from
one weld to the next over all seeds ({ntr} changes each, learned welds 2 to {n} against the
table's {n1} welds); "mean rise" is each seed's mean rise per weld (last less first, over the
changes), averaged over the seeds, with its 95 % interval (Student t over the seeds).

"""
