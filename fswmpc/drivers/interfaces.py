"""Transport-independent interfaces of the four cell devices, their readings and errors.

The control loop talks to the robot link, the spindle drive, the temperature
receiver and the force sensor only through these classes, so the same code
runs against the real cell and the virtual cell (``fswmpc cell``). Every
reading carries a host timestamp on the monotonic clock (``time.monotonic()``,
seconds); the drivers never retry silently: a lost link, a timeout, a
malformed frame or a fault reported by a device surfaces as one of the typed
errors below, or as a flag on the reading when the data are still usable
(an open thermocouple, a frozen channel, a force spike).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Self

from fswmpc.phases import RobotPhase

# ----------------------------------------------------------------------------- errors


class DriverError(Exception):
    """Base of every error raised by a cell driver."""


class DeviceTimeout(DriverError, TimeoutError):
    """The device did not answer within its configured timeout (the link may still be up)."""


class LinkLost(DriverError, ConnectionError):
    """No valid frame from the device for longer than the link timeout, or the port failed.

    A silent link is reported while it stays silent and counted in the driver's
    ``stats.link_losses``; a port that failed (OS error) needs ``close()`` and ``open()``.
    """


class MalformedFrame(DriverError, ValueError):
    """Bytes that are not a valid frame of the protocol (bad sync, length, fields or CRC)."""


class DeviceFault(DriverError):
    """The device answered, but reported that it cannot do what was asked."""


class ModbusExceptionReply(DeviceFault):
    """The spindle drive answered a Modbus request with an exception response."""

    def __init__(self, function_code: int, exception_code: int, what: str = ""):
        self.function_code = function_code
        self.exception_code = exception_code
        name = MODBUS_EXCEPTION_NAMES.get(exception_code, "unknown exception")
        super().__init__(
            f"{what + ': ' if what else ''}Modbus exception {exception_code} ({name}) to function {function_code:#04x}"
        )


#: Modbus exception codes (Modbus application protocol v1.1b3, section 7).
MODBUS_EXCEPTION_NAMES = {
    1: "illegal function",
    2: "illegal data address",
    3: "illegal data value",
    4: "server device failure",
    5: "acknowledge",
    6: "server device busy",
    8: "memory parity error",
    10: "gateway path unavailable",
    11: "gateway target device failed to respond",
}


class CommandRefused(DeviceFault):
    """The robot refused a command (NAK), e.g. outside its own limits or in the wrong phase."""

    def __init__(self, seq: int, code: str):
        self.seq = seq
        self.code = code
        super().__init__(f"robot refused command {seq}: {code}")


# ----------------------------------------------------------------------------- readings

#: Weld phases the robot-side program reports (docs/protocols/robot.md), as the wire's text.
WELD_PHASES = tuple(p.value for p in RobotPhase)


@dataclass(frozen=True)
class RobotAck:
    """The robot's acknowledgement of one command, or its heartbeat (``seq`` None).

    ``rpm_applied`` / ``z_applied_mm`` are what the robot applies *now* (its last
    update tick), ``applied_seq`` the sequence number of the command it applied
    there: the robot applies commands at its own ~10 Hz tick, not on receipt.
    """

    t_s: float  # host monotonic time of reception [s]
    seq: int | None  # echoed command sequence number (None for a heartbeat)
    applied_seq: int
    rpm_applied: float
    z_applied_mm: float
    phase: RobotPhase
    position_mm: float  # along the weld
    host_link_ok: bool  # the robot hears the host's frames/heartbeat
    latency_s: float = math.nan  # command sent -> acknowledgement received


#: Kinds of :class:`AckOutcome`.
ACK_OUTCOME_KINDS = ("ok", "refused", "lost", "late")


@dataclass(frozen=True)
class AckOutcome:
    """The fate of one robot command (``CMD``, ``RET`` or ``SPN``), known at host time ``t_s``.

    ``kind``: ``ok`` (acknowledged within the link's ``ack_timeout_s``, judged by
    when the ACK could have arrived, not when a busy host read it; ``latency_s`` is
    sent -> read, an upper bound), ``refused`` (NAK; ``code`` is its code),
    ``lost`` (no acknowledgement by ``sent + ack_timeout_s``, which is ``t_s``)
    and ``late`` (informational: an ACK, or a NAK with its ``code``, that came
    for a command already reported lost). Heartbeats have no outcome.
    """

    seq: int
    kind: str
    t_s: float  # host monotonic time the fate was known [s]
    latency_s: float = math.nan  # sent -> reply received (ok, refused, late)
    code: str = ""  # NAK code (refused, or a late NAK)


@dataclass(frozen=True)
class SpindleReading:
    """One poll of the spindle servo drive."""

    t_s: float  # host monotonic time the reply arrived [s]
    torque_Nm: float
    speed_rpm: float
    status_word: int
    ready: bool
    running: bool
    tripped: bool
    trip_code: int


@dataclass(frozen=True)
class ChannelState:
    """Health of one thermocouple channel (or the axial force channel).

    ``state``: ``ok``, ``open`` (the transmitter flags an open thermocouple),
    ``frozen`` (bit-identical samples for longer than allowed), ``stale`` (no
    fresh sample), ``no_data``.
    """

    state: str
    since_s: float = math.nan  # monotonic time the state began (frozen: first identical sample)

    @property
    def ok(self) -> bool:
        return self.state == "ok"


@dataclass(frozen=True)
class TemperatureReading:
    """Thermocouple revolution averages over the revolution ending at ``t_s`` (the newest sample
    that had arrived when read; degC, NaN where a channel has no valid sample)."""

    t_s: float
    probe_degC: float
    shoulder_degC: float
    probe: ChannelState
    shoulder: ChannelState
    n_samples: int

    def channel(self, name: str) -> ChannelState:
        if name not in ("probe", "shoulder"):
            raise ValueError(f"thermocouple channel must be 'probe' or 'shoulder', got {name!r}")
        return self.probe if name == "probe" else self.shoulder


@dataclass(frozen=True)
class ForceReading:
    """Dynamometer revolution averages over the revolution ending at ``t_s`` (the newest sample
    that had arrived when read), after calibration and tare [N]."""

    t_s: float
    F_N: float  # axial force (the controlled one)
    xyz_N: tuple[float, float, float]  # all three axes of the dynamometer
    n_samples: int
    n_spikes: int  # samples rejected as spikes in this window
    saturated: bool  # an ADC channel hit full scale or the amplifier flagged overload
    axial: ChannelState

    @property
    def ok(self) -> bool:
        return self.axial.ok and not self.saturated


@dataclass
class LinkStats:
    """Counters of one serial stream; every loss is counted, none is hidden."""

    frames: int = 0  # valid frames decoded
    bad_frames: int = 0  # CRC or field errors (dropped)
    garbage_bytes: int = 0  # bytes skipped while resynchronising
    counter_gaps: int = 0  # gaps in the frame counter
    missed_frames: int = 0  # frames lost according to the counter
    late_frames: int = 0  # frames that arrived later than allowed
    max_lateness_s: float = 0.0
    link_losses: int = 0  # times the link went silent for longer than its timeout


# ----------------------------------------------------------------------------- interfaces


class Device(abc.ABC):
    """Open/close life cycle shared by all drivers (use as a context manager)."""

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RobotLink(Device):
    """The command link to the robot controller (spindle speed w* and vertical position z*).

    :meth:`retract` and :meth:`spindle` are the safe stop: the robot program
    leaves host control, and :meth:`send` is refused from then on.
    """

    @abc.abstractmethod
    def send(self, rpm: float, z_mm: float) -> int:
        """Send one command; returns its sequence number (no retry on loss)."""

    @abc.abstractmethod
    def wait_ack(self, seq: int, timeout_s: float | None = None) -> RobotAck:
        """The acknowledgement of command ``seq`` (DeviceTimeout, LinkLost, CommandRefused)."""

    def command(self, rpm: float, z_mm: float) -> RobotAck:
        """Send and wait for the acknowledgement."""
        return self.wait_ack(self.send(rpm, z_mm))

    @abc.abstractmethod
    def retract(self, z_mm: float, rate_mm_s: float) -> int:
        """Leave host control: retract z* to ``z_mm`` at ``rate_mm_s``; returns the seq (no wait)."""

    @abc.abstractmethod
    def spindle(self, rpm: float, rate_rpm_s: float) -> int:
        """Leave host control: ramp the spindle to ``rpm`` (0 stops it); returns the seq (no wait)."""

    @abc.abstractmethod
    def state(self) -> RobotAck:
        """The robot's latest acknowledgement or heartbeat (LinkLost when silent)."""


class SpindleDrive(Device):
    """The spindle servo drive (torque, speed feedback, status/trip)."""

    @abc.abstractmethod
    def read(self) -> SpindleReading:
        """Poll the drive once (DeviceTimeout, LinkLost, ModbusExceptionReply)."""


class TemperatureReceiver(Device):
    """The wireless receiver of the tool thermocouples (shoulder, probe)."""

    @abc.abstractmethod
    def read(self, rpm: float, t_s: float | None = None) -> TemperatureReading:
        """Revolution averages at host time ``t_s`` (default now) for spindle speed ``rpm``."""

    @property
    @abc.abstractmethod
    def stats(self) -> LinkStats: ...


class ForceSensor(Device):
    """The dynamometer's streaming ADC (3 axes)."""

    @abc.abstractmethod
    def read(self, rpm: float, t_s: float | None = None) -> ForceReading:
        """Revolution averages at host time ``t_s`` (default now) for spindle speed ``rpm``."""

    @abc.abstractmethod
    def tare(self, duration_s: float | None = None) -> tuple[float, float, float]:
        """Zero the three axes on the mean of ``duration_s`` of samples (tool out of contact)."""

    @property
    @abc.abstractmethod
    def stats(self) -> LinkStats: ...
