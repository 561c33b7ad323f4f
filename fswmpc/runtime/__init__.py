"""The live closed-loop weld: control loop, safety supervisor and a log that loses nothing.

The runtime drives a controller through :class:`fswmpc.loop.ControlLoop`, the
same object the simulator uses, over an injected cell I/O (the real or the
virtual cell through the drivers, or the simulated cell directly) and an
injected clock (wall clock for a weld, virtual clock for tests).
"""
