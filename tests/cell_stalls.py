"""Holds a virtual cell's own stalls explain, for the live tests' "a clean weld holds nothing".

A loaded host may not run the virtual cell's process for longer than a sensor's staleness limit;
its sensors then really fall silent, as a real device's never do, and the hold is the right
response. The cell records each such stall (``CellProcess.stalls``: cell time, length). A hold in
no stall (from its start to one period after it ended, when the drivers have drained what it then
sent) is the weld software's own, and fails the test.
"""

from __future__ import annotations

#: Every stall the cell records counts: it records a gap of its 4 ms pacing step longer by 10 ms
#: (``streams.STALL_S``), and 14 ms without a sample, with the pseudo-terminal's and the reader's
#: own latency on top, already ages the force past its 20 ms stale_after_s (seen: a 15.7 ms stall
#: and a stale force in it).
SHORTEST_STALL_S = 0.0
#: Response times are asserted against the rule's bound plus this allowance for scheduling delay: a
#: busy host (other work on both cores) wakes the loop up to this late for a period, which then
#: acts at the next instant of its grid (C03). A fault that is missed, or caught a period later
#: than the allowance, still fails.
SCHEDULING_ALLOWANCE_S = 0.05


def unexplained_holds(rows: list[dict], clock_t0: float, stalls, period_s: float) -> list[dict]:
    """The held periods of ``rows`` (loop time ``t_s`` from ``clock_t0``, monotonic) that lie in no
    stall of ``stalls`` ((monotonic start, length) pairs)."""

    def in_stall(r: dict) -> bool:
        t = float(r["t_s"]) + clock_t0
        return any(
            a <= t <= a + gap + period_s + SCHEDULING_ALLOWANCE_S for a, gap in stalls if gap >= SHORTEST_STALL_S
        )

    return [r for r in rows if r["action"] == "hold" and not in_stall(r)]


def monotonic_stalls(cell) -> list[tuple[float, float]]:
    """A stopped ``CellProcess``'s stalls on the monotonic clock."""
    return [(cell.t0 + tau, gap) for tau, gap in cell.stalls]
