"""The live closed-loop weld: loop, supervisor, exit sequence, watchdog, log, report.

* :mod:`~fswmpc.runtime.run` -- :class:`WeldRun` / :func:`run_weld`: prepare, arm, then every
  period measure, supervise, step, send, log; every way out through the one exit sequence.
  :mod:`~fswmpc.runtime.control` -- the control loop a period steps (limits, budgets, hand-over,
  the shadow); :mod:`~fswmpc.runtime.recorder` and :mod:`~fswmpc.runtime.result` -- a run's rows
  and how it ended; :mod:`~fswmpc.runtime.observe` -- the supervisor in the simulator's mode.
* what the loop needs from a cell (:class:`~fswmpc.cellio.CellIO`), the clocks and the operator's
  stop request are :mod:`fswmpc.cellio`, below drivers and runtime; the simulated cell behind the
  same interface is :class:`~fswmpc.models.io.SimulatedIO`.
* :mod:`~fswmpc.runtime.supervisor`, :mod:`~fswmpc.runtime.safety` -- the latched supervisor and
  its rule table (docs/safety.md).
* :mod:`~fswmpc.runtime.exit`, :mod:`~fswmpc.runtime.watchdog` -- the safe stop and the loop watchdog.
* :mod:`~fswmpc.runtime.procedure` -- the weld procedure of ``fswmpc weld`` (drivers, virtual
  cell, signals, manifest, live view).
* :mod:`~fswmpc.runtime.log`, :mod:`~fswmpc.runtime.manifest`, :mod:`~fswmpc.runtime.report`,
  :mod:`~fswmpc.runtime.replay` -- the weld log, its run manifest, ``fswmpc report`` and replays.
* :mod:`~fswmpc.runtime.live` -- the operator's live terminal view.

The cell I/O and the clock are injected, so the same loop welds on the real cell (drivers +
wall clock), against the virtual cell, or in virtual time on the simulated cell in tests.
"""
