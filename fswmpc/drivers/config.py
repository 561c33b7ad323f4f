"""Cell configuration (real or virtual): ports, serial settings, register map, calibration.

Read from a TOML file with the same validation as recipes
(:mod:`fswmpc.schema`): a bad value is reported with the file, the
``[section] key`` and what is allowed. ``load_cell_config()`` without a path
gives the documented default ``fswmpc/data/cell.toml``; the Modbus register
map there is a placeholder layout that MUST be checked against the manual of
the spindle drive actually installed (docs/hardware.md).

Cross-checks beyond the field bounds: ``[robot] ack_timeout_s`` below
``link_timeout_s``; every register of the map given in the file (nothing is
filled in from the placeholder), none sharing a word with another of its
table; the status word unscaled, its bits distinct and inside it; for each
stream, ``stale_after_s`` below ``link_timeout_s`` and a buffer of at least
twice ``frozen_after_s``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from fswmpc.schema import ConfigError, bounds_text, brief, build, key_name, load_toml, spec

DEFAULT_CELL_NAME = "cell.toml"
PARITIES = ("N", "E", "O")
#: Fastest serial line [baud] (USB-serial adapters reach 12 Mbaud).
MAX_BAUD = 12_000_000


@dataclass(frozen=True)
class SerialSettings:
    """Common serial-port fields (pyserial names)."""

    port: str = spec("/dev/ttyS0", doc="serial device (Linux /dev/tty*, Windows COMn)")
    baudrate: int = spec(115200, unit="baud", doc="line speed", gt=0, le=MAX_BAUD)
    bytesize: int = spec(8, unit="bits", doc="data bits", ge=5, le=8)
    parity: str = spec("N", doc="parity: none, even, odd", choices=PARITIES)
    stopbits: int = spec(1, unit="bits", doc="stop bits", ge=1, le=2)


@dataclass(frozen=True)
class RobotConfig(SerialSettings):
    """Serial command link to the robot controller (docs/protocols/robot.md)."""

    ack_timeout_s: float = spec(
        0.15,
        unit="s",
        doc="a command not acknowledged within this is lost; shorter than link_timeout_s",
        gt=0,
        le=2,
    )
    heartbeat_s: float = spec(0.2, unit="s", doc="host heartbeat period while no command is sent", gt=0, le=5)
    link_timeout_s: float = spec(1.0, unit="s", doc="no robot frame for this long = link lost", gt=0, le=10)


REGISTER_TABLES = ("input", "holding")
REGISTER_TYPES = ("int16", "uint16", "int32", "uint32")


@dataclass(frozen=True)
class RegisterSpec:
    """Where one quantity lives in the drive's Modbus map and how to scale it."""

    table: str = spec(
        "input",
        doc="input registers (function 4) or holding registers (function 3)",
        choices=REGISTER_TABLES,
    )
    address: int = spec(
        0, doc="register address (0-based, as on the wire); 32-bit types also use the next one", ge=0, le=65535
    )
    type: str = spec("int16", doc="data type; 32-bit types use two registers", choices=REGISTER_TYPES)
    word_order: str = spec("big", doc="32-bit types: which register holds the high word", choices=("big", "little"))
    scale: float = spec(1.0, doc="engineering units per count")

    @property
    def n_registers(self) -> int:
        return 2 if self.type.endswith("32") else 1


#: The default register map: a placeholder layout, NOT taken from any drive's manual.
DEFAULT_REGISTERS: dict[str, dict[str, Any]] = {
    "speed": {"table": "input", "address": 0, "type": "int16", "scale": 1.0},  # rpm per count
    "torque": {"table": "input", "address": 1, "type": "int16", "scale": 0.01},  # N m per count
    "status": {"table": "input", "address": 2, "type": "uint16", "scale": 1.0},  # bit field
    "trip_code": {"table": "input", "address": 3, "type": "uint16", "scale": 1.0},
}


@dataclass(frozen=True)
class StatusBits:
    """Bit numbers of the drive's status word."""

    ready: int = spec(0, doc="drive ready (each bit its own, inside the status register)", ge=0, le=31)
    running: int = spec(1, doc="spindle running", ge=0, le=31)
    tripped: int = spec(3, doc="drive tripped (fault)", ge=0, le=31)


@dataclass(frozen=True)
class SpindleConfig:
    """Spindle servo drive over Modbus TCP or RTU."""

    transport: str = spec("tcp", doc="Modbus TCP or RTU over a serial line", choices=("tcp", "rtu"))
    host: str = spec("127.0.0.1", doc="TCP: the drive's IP address")
    tcp_port: int = spec(502, doc="TCP: port", ge=0, le=65535)
    serial_port: str = spec("/dev/ttyUSB0", doc="RTU: serial device")
    baudrate: int = spec(19200, unit="baud", doc="RTU: line speed", gt=0, le=MAX_BAUD)
    parity: str = spec("E", doc="RTU: parity", choices=PARITIES)
    stopbits: int = spec(1, unit="bits", doc="RTU: stop bits", ge=1, le=2)
    device_id: int = spec(1, doc="Modbus unit / slave id", ge=0, le=247)
    timeout_s: float = spec(
        0.1,
        unit="s",
        doc="a request not answered within this times out (at most 5 s: a poll must not stall the loop longer)",
        gt=0,
        le=5,
    )
    poll_rate_hz: float = spec(5.0, unit="Hz", doc="how often the runtime polls the drive", gt=0, le=100)
    registers: dict[str, RegisterSpec] = dataclasses.field(default_factory=lambda: _default_registers())
    status_bits: StatusBits = dataclasses.field(default_factory=StatusBits)


def _default_registers() -> dict[str, RegisterSpec]:
    return {name: RegisterSpec(**table) for name, table in DEFAULT_REGISTERS.items()}


#: Fastest frame rate of a streaming sensor [Hz] (the dynamometer's ADC: 2500 Hz).
MAX_STREAM_HZ = 20000.0


@dataclass(frozen=True)
class StreamConfig(SerialSettings):
    """A streaming sensor on a serial line, and how its frames are supervised."""

    rate_hz: float = spec(333.0, unit="Hz", doc="nominal frame rate of the device", gt=0, le=MAX_STREAM_HZ)
    link_timeout_s: float = spec(0.1, unit="s", doc="no valid frame for this long = link lost", gt=0, le=10)
    stale_after_s: float = spec(
        0.05, unit="s", doc="newest sample older than this = stale reading (below link_timeout_s)", gt=0, le=10
    )
    frozen_after_s: float = spec(0.2, unit="s", doc="bit-identical samples for this long = frozen channel", gt=0, le=10)
    late_after_s: float = spec(
        0.05, unit="s", doc="a frame arriving later than this after its slot is late", gt=0, le=10
    )
    buffer_s: float = spec(
        2.0,
        unit="s",
        doc="samples kept for averaging and inspection (rate_hz * buffer_s samples are allocated)",
        gt=0,
        le=60,
    )


@dataclass(frozen=True)
class ThermocoupleConfig(StreamConfig):
    """Wireless receiver of the tool thermocouples (docs/protocols/sensors.md)."""


@dataclass(frozen=True)
class ForceConfig(StreamConfig):
    """Dynamometer amplifier + streaming ADC, 3 axes (docs/protocols/sensors.md)."""

    baudrate: int = spec(
        921600, unit="baud", doc="line speed (13-byte frames at 2500 Hz need >= 460800)", gt=0, le=MAX_BAUD
    )
    rate_hz: float = spec(2500.0, unit="Hz", doc="nominal frame rate of the ADC", gt=0, le=MAX_STREAM_HZ)
    link_timeout_s: float = spec(0.05, unit="s", doc="no valid frame for this long = link lost", gt=0, le=10)
    stale_after_s: float = spec(
        0.02, unit="s", doc="newest sample older than this = stale reading (below link_timeout_s)", gt=0, le=10
    )
    frozen_after_s: float = spec(0.1, unit="s", doc="bit-identical axial samples for this long = frozen", gt=0, le=10)
    late_after_s: float = spec(
        0.02, unit="s", doc="a frame arriving later than this after its slot is late", gt=0, le=10
    )

    full_scale_V: float = spec(10.0, unit="V", doc="ADC input range is +-full_scale_V", gt=0)
    N_per_V: tuple[float, float, float] = spec(
        (1000.0, 1000.0, 2000.0), unit="N/V", doc="sensitivity x, y, z (negative flips the sign)"
    )
    offset_V: tuple[float, float, float] = spec(
        (0.0, 0.0, 0.0), unit="V", doc="amplifier zero x, y, z (tare refines it)"
    )
    axial_axis: str = spec("z", doc="axis along the tool (the controlled force)", choices=("x", "y", "z"))
    tare_s: float = spec(0.5, unit="s", doc="averaging time of a tare", gt=0, le=60)
    spike_N: float = spec(
        2500.0,
        unit="N",
        doc="axial sample farther than this from the revolution median = spike",
        gt=0,
    )

    @property
    def axial_index(self) -> int:
        return "xyz".index(self.axial_axis)


@dataclass(frozen=True)
class CellConfig:
    """A whole cell: the four devices."""

    robot: RobotConfig
    spindle: SpindleConfig
    thermocouples: ThermocoupleConfig
    force: ForceConfig
    source: str = "<cell>"

    def with_endpoints(
        self,
        robot: str | None = None,
        spindle: tuple[str, int] | None = None,
        thermocouples: str | None = None,
        force: str | None = None,
        spindle_rtu: str | None = None,
    ) -> CellConfig:
        """The same cell with other ports (e.g. those ``fswmpc cell`` printed)."""
        r, s, t, f = self.robot, self.spindle, self.thermocouples, self.force
        if robot is not None:
            r = dataclasses.replace(r, port=robot)
        if spindle is not None:
            s = dataclasses.replace(s, transport="tcp", host=spindle[0], tcp_port=int(spindle[1]))
        if spindle_rtu is not None:
            s = dataclasses.replace(s, transport="rtu", serial_port=spindle_rtu)
        if thermocouples is not None:
            t = dataclasses.replace(t, port=thermocouples)
        if force is not None:
            f = dataclasses.replace(f, port=force)
        return dataclasses.replace(self, robot=r, spindle=s, thermocouples=t, force=f)


SECTIONS = ("robot", "spindle", "thermocouples", "force")


def _check_stream(cfg: StreamConfig, source: str, section: str) -> None:
    if cfg.stale_after_s >= cfg.link_timeout_s:
        raise ConfigError(
            source,
            f"[{section}] stale_after_s",
            f"must be below link_timeout_s ({cfg.link_timeout_s} s)",
        )
    if cfg.buffer_s < 2.0 * cfg.frozen_after_s:
        raise ConfigError(source, f"[{section}] buffer_s", "must hold at least twice frozen_after_s")


def cell_config_from_dict(data: dict[str, Any], source: str = "<cell>") -> CellConfig:
    """Validate a parsed cell table (see module docstring)."""
    for key in data:
        if key not in SECTIONS:
            raise ConfigError(source, f"[{key}]", f"unknown section; allowed: {', '.join(SECTIONS)}")
    robot = build(RobotConfig, data.get("robot", {}), source, "robot")
    if robot.ack_timeout_s >= robot.link_timeout_s:
        raise ConfigError(
            source,
            "[robot] ack_timeout_s",
            f"{robot.ack_timeout_s:g} s is not shorter than link_timeout_s ({robot.link_timeout_s:g} s): "
            f"a lost ACK must show before a lost link; allowed: ack_timeout_s < {robot.link_timeout_s:g} s",
        )
    spindle_table = data.get("spindle", {})
    if not isinstance(spindle_table, dict):
        raise ConfigError(source, "[spindle]", f"expected a table, got {brief(spindle_table)}")
    spindle_table = dict(spindle_table)
    regs_table = spindle_table.pop("registers", {})
    bits_table = spindle_table.pop("status_bits", {})
    spindle = build(SpindleConfig, spindle_table, source, "spindle")
    registers = _registers(regs_table, source)
    bits = build(StatusBits, bits_table, source, "spindle.status_bits")
    _check_status_bits(bits, registers["status"], source)
    spindle = dataclasses.replace(spindle, registers=registers, status_bits=bits)
    tc = build(ThermocoupleConfig, data.get("thermocouples", {}), source, "thermocouples")
    force = build(ForceConfig, data.get("force", {}), source, "force")
    _check_stream(tc, source, "thermocouples")
    _check_stream(force, source, "force")
    for i, axis in enumerate("xyz"):
        if force.N_per_V[i] == 0:
            raise ConfigError(source, "[force] N_per_V", f"the {axis} sensitivity must not be zero")
        if abs(force.offset_V[i]) >= force.full_scale_V:
            raise ConfigError(source, "[force] offset_V", f"the {axis} offset must lie within +-full_scale_V")
    return CellConfig(robot, spindle, tc, force, source)


#: Keys every register table must give: the drive's map is never guessed (see docs/hardware.md).
REQUIRED_REGISTER_KEYS: dict[str, tuple[str, ...]] = {
    "speed": ("address", "type", "scale"),
    "torque": ("address", "type", "scale"),
    "status": ("address", "type"),
    "trip_code": ("address", "type"),
}


def _registers(regs_table: Any, source: str) -> dict[str, RegisterSpec]:
    """The register map: every register of DEFAULT_REGISTERS given, none overlapping another."""
    if not isinstance(regs_table, dict):
        raise ConfigError(source, "[spindle.registers]", "expected tables such as [spindle.registers.torque]")
    for name in regs_table:
        if name not in DEFAULT_REGISTERS:
            raise ConfigError(
                source,
                f"[spindle.registers.{key_name(name)}]",
                f"unknown register; allowed: {', '.join(DEFAULT_REGISTERS)}",
            )
    registers: dict[str, RegisterSpec] = {}
    for name, table in regs_table.items():
        where = f"spindle.registers.{name}"
        if not isinstance(table, dict):
            raise ConfigError(source, f"[{where}]", f"expected a table, got {brief(table)}")
        reg = build(RegisterSpec, table, source, where)
        if reg.scale == 0:
            raise ConfigError(source, f"[{where}] scale", "must not be zero")
        for key in REQUIRED_REGISTER_KEYS[name]:
            if key not in table:
                f = next(f for f in dataclasses.fields(RegisterSpec) if f.name == key)
                raise ConfigError(
                    source,
                    f"[{where}] {key}",
                    f"missing required key ({f.metadata['doc']}; allowed: {bounds_text(f.metadata)}); "
                    "take it from the drive's manual",
                )
        if name == "status" and reg.scale != 1:
            raise ConfigError(source, f"[{where}] scale", f"{reg.scale:g}: a bit field is not scaled; allowed: 1")
        last = reg.address + reg.n_registers - 1
        if last > 65535:
            raise ConfigError(
                source,
                f"[{where}] address",
                f"{reg.address}: a {reg.type} takes two registers, {reg.address}..{last} is past 65535; "
                "allowed: <= 65534 for 32-bit types",
            )
        registers[name] = reg
    missing = [name for name in DEFAULT_REGISTERS if name not in registers]
    if missing:
        raise ConfigError(
            source,
            f"[spindle.registers.{missing[0]}]",
            f"missing required register table; give {', '.join(REQUIRED_REGISTER_KEYS[missing[0]])} "
            f"from the drive's manual (required registers: {', '.join(DEFAULT_REGISTERS)})",
        )
    names = list(DEFAULT_REGISTERS)
    for i, a in enumerate(names):
        ra = registers[a]
        for b in names[i + 1 :]:
            rb = registers[b]
            if _overlap(ra, rb):
                raise ConfigError(
                    source,
                    f"[spindle.registers.{b}] address",
                    f"{rb.address} ({rb.type}, {_span(rb)}) overlaps [spindle.registers.{a}] ({ra.type}, "
                    f"{_span(ra)}) in the {ra.table} registers; 32-bit types take two registers: "
                    "give each quantity its own registers",
                )
    return registers


def _overlap(a: RegisterSpec, b: RegisterSpec) -> bool:
    """Whether two registers share a word of the same table."""
    return a.table == b.table and a.address < b.address + b.n_registers and b.address < a.address + a.n_registers


def _span(reg: RegisterSpec) -> str:
    last = reg.address + reg.n_registers - 1
    return f"register {reg.address}" if last == reg.address else f"registers {reg.address}..{last}"


def _check_status_bits(bits: StatusBits, status: RegisterSpec, source: str) -> None:
    """Each status bit on its own bit, inside the status register's width."""
    width = 16 * status.n_registers
    seen: dict[int, str] = {}
    for f in dataclasses.fields(StatusBits):
        bit = getattr(bits, f.name)
        if bit >= width:
            raise ConfigError(
                source,
                f"[spindle.status_bits] {f.name}",
                f"bit {bit} is outside the {width}-bit status register ([spindle.registers.status] type = "
                f"{status.type!r}); allowed: 0..{width - 1}",
            )
        if bit in seen:
            raise ConfigError(
                source,
                f"[spindle.status_bits] {f.name}",
                f"bit {bit} is already the {seen[bit]!r} bit; allowed: a bit of its own (not "
                f"{', '.join(str(b) for b in sorted(seen))})",
            )
        seen[bit] = f.name


def default_cell_path() -> Path:
    return Path(str(resources.files("fswmpc") / "data" / DEFAULT_CELL_NAME))


def load_cell_config(path: str | Path | None = None) -> CellConfig:
    """Load and validate a cell file; ``None`` gives the shipped default."""
    path = default_cell_path() if path is None else Path(path)
    return cell_config_from_dict(load_toml(path), str(path))
