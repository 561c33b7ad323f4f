"""The operator's view: a one-screen live status of the weld in the terminal (rich).

The loop hands every logged period to :meth:`LiveView.update`, which only
stores it (one assignment, no lock, no I/O): rich's own refresh thread draws
the screen four times a second from the latest period, so the view never
slows the control loop. It shows the robot phase, the temperature and force
against their set-points, the commands (and the shadow's), the supervisor's
state and its last event, and the loop timing. ``fswmpc weld`` shows it on a
terminal unless ``--quiet`` or ``--json`` is given.
"""

from __future__ import annotations

import math
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

_STATE_STYLE = {"welding": "green", "holding": "yellow", "degraded": "yellow", "exiting": "red", "faulted": "red"}


def _num(v: Any, fmt: str) -> str:
    return format(v, fmt) if isinstance(v, int | float) and math.isfinite(v) else "-"


class LiveView:
    def __init__(self, title: str, duration_s: float, period_s: float, console: Console | None = None):
        self.title = title
        self.duration_s = duration_s
        self.period_s = period_s
        self.console = console or Console(stderr=True)
        self._row: dict | None = None
        self._last_event = ("", "")
        self._last_cause = ("", "")
        self._prev_t: float | None = None
        self._jitter_max_ms = 0.0
        self._live: Live | None = None

    # called by the loop: store, never draw
    def update(self, row: dict) -> None:
        t = row.get("t_s")
        if isinstance(t, float) and self._prev_t is not None:
            self._jitter_max_ms = max(self._jitter_max_ms, abs(t - self._prev_t - self.period_s) * 1e3)
        self._prev_t = t if isinstance(t, float) else self._prev_t
        if row.get("event"):
            self._last_event = (_num(t, ".2f"), str(row["event"]))
        if row.get("cause") and row.get("action") != "continue":  # why it is held, as attributed
            self._last_cause = (_num(t, ".2f"), str(row["cause"]))
        self._row = row

    def render(self) -> Group:
        r = self._row or {}
        head = Text(f"{self.title}   t = {_num(r.get('t_s'), '.1f')} / {self.duration_s:g} s", style="bold")
        table = Table(show_header=True, header_style="bold", box=None, pad_edge=False)
        for col in ("", "measured", "set-point", "command", "shadow"):
            table.add_column(col, justify="right")
        table.add_row(Text("T [degC]"), _num(r.get("T_degC"), ".1f"), _num(r.get("T_ref_degC"), ".1f"), "", "")
        table.add_row(Text("F [N]"), _num(r.get("F_N"), ".0f"), _num(r.get("F_ref_N"), ".0f"), "", "")
        table.add_row(
            Text("w* [rpm]"),
            _num(r.get("rpm_applied"), ".0f"),
            "",
            _num(r.get("rpm_cmd"), ".0f"),
            _num(r.get("rpm_shadow"), ".0f"),
        )
        table.add_row(
            Text("z* [mm]"),
            _num(r.get("z_applied_mm"), ".3f"),
            "",
            _num(r.get("z_cmd_mm"), ".3f"),
            _num(r.get("z_shadow_mm"), ".3f"),
        )
        state = str(r.get("state", "-"))
        status = Text.assemble(
            ("phase ", "dim"),
            str(r.get("phase", "-")),
            ("   controller ", "dim"),
            str(r.get("controller", "-")),
            ("   supervisor ", "dim"),
            (state, _STATE_STYLE.get(state, "")),
            ("   action ", "dim"),
            str(r.get("action", "-")),
        )
        timing = Text.assemble(
            ("loop: step ", "dim"),
            f"{_num(r.get('step_ms'), '.2f')} ms",
            ("   max period jitter ", "dim"),
            f"{self._jitter_max_ms:.1f} ms",
            ("   ack ", "dim"),
            f"{_num(r.get('ack_ms'), '.1f')} ms",
            ("   woke late ", "dim"),
            f"{_num(r.get('late_ms'), '.1f')} ms",
        )
        t_ev, ev = self._last_event
        event = Text.assemble(("last event ", "dim"), f"{t_ev} s  {ev}" if ev else "-")
        t_c, c = self._last_cause
        cause = Text.assemble(("last held because ", "dim"), f"{t_c} s  {c}" if c else "-")
        return Group(head, table, status, timing, event, cause)

    def __enter__(self) -> LiveView:
        self._live = Live(get_renderable=self.render, console=self.console, refresh_per_second=4, transient=False)
        self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.__exit__(None, None, None)
            self._live = None
