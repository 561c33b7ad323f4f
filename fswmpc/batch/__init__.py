"""The batched simulator: N drawn plants times one controller, advanced together in numpy.

The per-draw simulator (:func:`fswmpc.loop.simulate`) is the reference; this engine runs the
same cell physics (:mod:`fswmpc.batch.cell`), the same laws (:mod:`fswmpc.batch.laws`) and
the same record, metrics and verdict (:mod:`fswmpc.batch.run`) for a sweep's draws at once,
which is where sweeps, selection and tuning spend their time. The agreement tests
(``tests/test_batch_*.py``) hold the two engines together.
"""

from fswmpc.batch.cell import BatchCell, BatchMeasurement
from fswmpc.batch.run import BatchRun, simulate_batch

ENGINES = ("batched", "single")

__all__ = ["ENGINES", "BatchCell", "BatchMeasurement", "BatchRun", "simulate_batch"]
