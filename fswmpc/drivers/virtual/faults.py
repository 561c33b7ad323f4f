"""Fault injection for the virtual weld cell: what can go wrong, when, and for how long.

A :class:`Fault` is active from ``start_s`` (seconds since the virtual cell
started) for ``duration_s`` and, if ``count`` is given, for at most that many
frames (or Modbus requests, or force samples). Tests inject faults through
:meth:`fswmpc.drivers.virtual.VirtualCell.inject`; the command line takes the
same faults as a SPEC string (:func:`parse_faults`)::

    SPEC  = FAULT *( ";" FAULT )
    FAULT = KIND ":" TARGET [ "@" START_S ] [ "+" DURATION_S ] *( "," KEY "=" VALUE )
    KEY   = "n" (count) | "value" | "code" | "delay" | "noise"

for example ``drop:force@2+0.5;tc_open:probe@3+1;modbus_exception:spindle@1,n=3,code=6``
or ``stall:robot@2+1;slip:spindle@3,value=250``, or a thermocouple that lies plausibly
(stuck with its noise on, ``freeze:probe@4,value=540,noise=1``) or a drifting dynamometer
(``drift:force@3,value=-400``).
"""

from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass, field

#: kind -> targets it applies to, and what it does.
FAULT_KINDS: dict[str, tuple[tuple[str, ...], str]] = {
    "drop": (("robot", "thermocouples", "force"), "frames from the device are lost"),
    "corrupt": (("robot", "thermocouples", "force"), "one byte of each frame is flipped"),
    "delay": (
        ("robot", "thermocouples", "force"),
        "frames are held back by `delay` s (default 0.2)",
    ),
    "cut": (
        ("robot", "spindle", "thermocouples", "force"),
        "the link is cut (nothing in or out); restored at the end",
    ),
    "deaf": (("robot",), "the robot hears nothing from the host (its own frames still go out)"),
    "stall": (
        ("robot",),
        "the robot acknowledges commands but applies none (applied values freeze); RET/SPN still work",
    ),
    "slip": (("spindle",), "the drive's speed reads `value` rpm (default 300) below the applied speed"),
    "modbus_exception": (
        ("spindle",),
        "the drive answers with Modbus exception `code` (default 4)",
    ),
    "modbus_timeout": (("spindle",), "the drive does not answer"),
    "trip": (("spindle",), "the drive trips with trip code `code` (default 4)"),
    "tc_open": (
        ("probe", "shoulder"),
        "the thermocouple channel is open (flagged by the transmitter)",
    ),
    "freeze": (
        ("probe", "shoulder", "force", "torque"),
        "the channel sticks at `value` (default: its current value), with `noise` (a std per sample, default 0)",
    ),
    "drift": (
        ("probe", "shoulder", "force"),
        "the reading drifts away from the truth at `value` per second (degC/s or N/s, default -100)",
    ),
    "spike": (
        ("force",),
        "`value` N (default 20000) added to the axial force for `duration` (default 4 ms)",
    ),
}
#: Modbus exception codes a server may answer with (application protocol v1.1b3).
MODBUS_EXCEPTION_CODES = (1, 2, 3, 4, 5, 6, 7, 8, 10, 11)
_KEYS = {"n": "count", "value": "value", "code": "code", "delay": "delay_s", "noise": "noise"}


@dataclass(frozen=True)
class Fault:
    """One fault; times in seconds of virtual-cell time (0 = start of the cell)."""

    kind: str
    target: str
    start_s: float = 0.0
    duration_s: float = math.inf
    count: int | None = None
    value: float | None = None
    code: int = 4
    delay_s: float = 0.2
    noise: float = 0.0

    def __post_init__(self) -> None:
        if self.kind == "spike" and self.duration_s == math.inf and self.count is None:
            object.__setattr__(self, "duration_s", 0.004)  # a spike is short unless told otherwise
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; choose one of: {', '.join(FAULT_KINDS)}")
        targets = FAULT_KINDS[self.kind][0]
        if self.target not in targets:
            raise ValueError(f"fault {self.kind!r} applies to {', '.join(targets)}, not {self.target!r}")
        if not (self.start_s >= 0 and self.duration_s > 0):
            raise ValueError(f"fault {self.kind}:{self.target}: start must be >= 0 and duration > 0")
        if self.count is not None and self.count < 1:
            raise ValueError(f"fault {self.kind}:{self.target}: n must be >= 1")
        if not 0 <= self.noise <= 1e4:
            raise ValueError(f"fault {self.kind}:{self.target}: noise must be a std in 0..10000")
        if self.delay_s <= 0:
            raise ValueError(f"fault {self.kind}:{self.target}: delay must be > 0")
        if not 1 <= self.code <= 255:
            raise ValueError(f"fault {self.kind}:{self.target}: code must be 1..255")
        if self.kind == "modbus_exception" and self.code not in MODBUS_EXCEPTION_CODES:
            raise ValueError(
                f"fault modbus_exception: code {self.code} is not a Modbus exception code; "
                f"allowed: {', '.join(map(str, MODBUS_EXCEPTION_CODES))}"
            )

    @property
    def stop_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass
class ActiveFault:
    """A fault in force: how many frames it may still act on, what a freeze captured."""

    fault: Fault
    remaining: int | None
    captured: float | None = None  # freeze: the value captured when it first applied
    used: int = 0


@dataclass
class FaultSet:
    """The faults of one virtual cell; thread-safe, queried by every emulated device."""

    _items: list[ActiveFault] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, fault: Fault) -> Fault:
        with self._lock:
            self._items.append(ActiveFault(fault, fault.count))
        return fault

    def clear(self, fault: Fault | None = None) -> None:
        """Remove ``fault`` (all faults if None): e.g. restore a cut link now."""
        with self._lock:
            self._items = [a for a in self._items if fault is not None and a.fault is not fault]

    def __bool__(self) -> bool:
        return bool(self._items)

    def find(self, kind: str, target: str, t_s: float, consume: bool = True) -> ActiveFault | None:
        """The active fault of ``kind`` on ``target`` at ``t_s``; uses up one of its count."""
        if not self._items:
            return None
        with self._lock:
            for a in self._items:
                f = a.fault
                if f.kind == kind and f.target == target and f.start_s <= t_s < f.stop_s and a.remaining != 0:
                    if consume:
                        a.used += 1
                        if a.remaining is not None:
                            a.remaining -= 1
                    return a
        return None

    def used(self, fault: Fault) -> int:
        """How many frames/requests/samples ``fault`` has acted on so far."""
        with self._lock:
            return sum(a.used for a in self._items if a.fault is fault)


def _number(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"fault {spec!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"fault {spec!r}: {what} must be finite")
    return value


_FAULT_RE = re.compile(r"([a-z_]+):([a-z]+)(?:@([^+,]+))?(?:\+([^,]+))?((?:,[a-z]+=[^,]+)*)")


def parse_fault(spec: str) -> Fault:
    """One ``KIND:TARGET[@START][+DURATION][,key=value...]`` (see module docstring)."""
    text = spec.strip()
    m = _FAULT_RE.fullmatch(text)
    if m is None:
        raise ValueError(
            f"fault {text!r}: expected "
            "KIND:TARGET[@START_S][+DURATION_S][,n=N][,value=V][,code=C][,delay=S][,noise=STD], "
            f"e.g. drop:force@2+0.5"
        )
    kind, target, start, duration, extra = m.groups()
    kwargs: dict[str, float | int] = {}
    if start is not None:
        kwargs["start_s"] = _number(start, "start", text)
    if duration is not None:
        kwargs["duration_s"] = _number(duration, "duration", text)
    for item in filter(None, extra.split(",")):
        key, value = item.split("=", 1)
        if key not in _KEYS:
            raise ValueError(f"fault {text!r}: unknown key {key!r}; allowed: {', '.join(_KEYS)}")
        number = _number(value, key, text)
        if key in ("n", "code"):
            if number != int(number):
                raise ValueError(f"fault {text!r}: {key} must be an integer")
            number = int(number)
        kwargs[_KEYS[key]] = number
    try:
        return Fault(kind, target, **kwargs)
    except ValueError as exc:
        raise ValueError(str(exc)) from None


def parse_faults(spec: str | None) -> list[Fault]:
    """All faults of a SPEC string (empty or None: none)."""
    if not spec:
        return []
    return [parse_fault(part) for part in spec.split(";") if part.strip()]


def describe_faults() -> str:
    """One line per fault kind, for ``--help``."""
    return "\n".join(f"  {k}: {', '.join(t)} -- {what}" for k, (t, what) in FAULT_KINDS.items())
