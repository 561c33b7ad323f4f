"""System identification of equations (7)-(8) from step-test logs, and the step planner.

The paper fitted Table 1 from step-response welds (spindle-speed steps with z*
held, z* steps with speed held); every other cell needs the same, from the
logs its own programs write. The package, in the order the data flows:

* :mod:`~fswmpc.identification.steptest`: plan a step-test program (``fswmpc plan-steps``);
* :mod:`~fswmpc.identification.logs`: read a cell's log (one CSV at any rate, empty
  cells where a stream has no sample, or one file per stream; docs/logs.md);
* :mod:`~fswmpc.identification.conditioning`: revolution averages and decimation
  to the fit's rows, from the spindle speed in the log;
* :mod:`~fswmpc.identification.timing`: what lies between the logged command and
  the process (``--timing recipe|estimate|none``);
* :mod:`~fswmpc.identification.response`: the model at the rows, exact delays;
* :mod:`~fswmpc.identification.segments`: the windows around each step;
* :mod:`~fswmpc.identification.checks`: everything that makes a log unusable, named;
* :mod:`~fswmpc.identification.fit`: seeded least squares of all ten parameters;
* :mod:`~fswmpc.identification.intervals`: 95 % intervals that hold their coverage;
* :mod:`~fswmpc.identification.result`: the result, its JSON, the fitted recipe
  with its [model] and [uncertainty].
"""

from fswmpc.identification.conditioning import ConditionedLog, as_conditioned, condition, load_log
from fswmpc.identification.fit import identify
from fswmpc.identification.logs import CellLog, read_cell_log
from fswmpc.identification.params import PARAM_NAMES, PARAM_UNITS, IdentificationError
from fswmpc.identification.response import simulate_response
from fswmpc.identification.result import Identification, ParameterEstimate, fitted_recipe_table
from fswmpc.identification.timing import TIMING_MODES, CellTiming, cell_timing

__all__ = [
    "PARAM_NAMES",
    "PARAM_UNITS",
    "TIMING_MODES",
    "CellLog",
    "CellTiming",
    "ConditionedLog",
    "Identification",
    "IdentificationError",
    "ParameterEstimate",
    "as_conditioned",
    "cell_timing",
    "condition",
    "fitted_recipe_table",
    "identify",
    "load_log",
    "read_cell_log",
    "simulate_response",
]
