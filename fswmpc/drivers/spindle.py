"""Driver of the spindle servo drive over Modbus (pymodbus client; TCP or RTU).

Reads speed feedback, torque, the status word and the trip code with one
request per register table (input / holding) covering the configured
addresses, decoded with the cell file's register map -- a placeholder layout
that MUST be checked against the drive's manual (docs/hardware.md). No
retries: pymodbus is created with ``retries=0`` and every failure surfaces:
no reply within ``timeout_s`` is :class:`DeviceTimeout`, a refused or broken
connection is :class:`LinkLost`, a Modbus exception response is
:class:`ModbusExceptionReply` (with the exception code). A tripped drive is
not an error of the link: it is reported on the reading (``tripped``,
``trip_code``). After a :class:`LinkLost` the next :meth:`read` connects again
(one attempt, as part of that read): the loss has been raised and counted in
``link_losses``, nothing is retried behind the caller's back.
"""

from __future__ import annotations

import logging
import time

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException
from pymodbus.framer import FramerType

from fswmpc.drivers.config import RegisterSpec, SpindleConfig
from fswmpc.drivers.interfaces import (
    DeviceTimeout,
    LinkLost,
    ModbusExceptionReply,
    SpindleDrive,
    SpindleReading,
)

_FUNCTION = {"input": 4, "holding": 3}
MAX_REGISTERS_PER_READ = 125  # Modbus limit of one read request


def decode_register(spec: RegisterSpec, words: list[int]) -> float:
    """Register words -> engineering value (type, word order, scale of ``spec``)."""
    if spec.n_registers == 1:
        raw = words[0] & 0xFFFF
        if spec.type == "int16" and raw >= 0x8000:
            raw -= 0x10000
    else:
        hi, lo = (words[0], words[1]) if spec.word_order == "big" else (words[1], words[0])
        raw = ((hi & 0xFFFF) << 16) | (lo & 0xFFFF)
        if spec.type == "int32" and raw >= 0x80000000:
            raw -= 0x100000000
    return raw * spec.scale


class ModbusSpindleDrive(SpindleDrive):
    """The spindle drive over Modbus TCP or RTU (see module docstring)."""

    def __init__(self, config: SpindleConfig):
        self.config = config
        self._client: ModbusTcpClient | ModbusSerialClient | None = None
        self.requests = 0
        self.timeouts = 0
        self.exceptions = 0
        self.link_losses = 0
        self._blocks = self._plan_blocks()
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # failures are raised, not logged

    def _plan_blocks(self) -> list[tuple[str, int, int]]:
        """(table, first address, count) reads covering every configured register."""
        blocks = []
        for table in ("input", "holding"):
            specs = [r for r in self.config.registers.values() if r.table == table]
            if not specs:
                continue
            specs.sort(key=lambda r: r.address)
            start = specs[0].address
            end = start
            for r in specs:
                if r.address + r.n_registers - start > MAX_REGISTERS_PER_READ:
                    blocks.append((table, start, end - start))
                    start = r.address
                end = max(end, r.address + r.n_registers)
            blocks.append((table, start, end - start))
        return blocks

    @property
    def where(self) -> str:
        c = self.config
        return f"{c.host}:{c.tcp_port}" if c.transport == "tcp" else c.serial_port

    # ------------------------------------------------------------------ life cycle
    def open(self) -> None:
        if self.is_open:
            return
        c = self.config
        if c.transport == "tcp":
            client = ModbusTcpClient(c.host, port=c.tcp_port, timeout=c.timeout_s, retries=0)
        else:
            client = ModbusSerialClient(
                c.serial_port,
                framer=FramerType.RTU,
                baudrate=c.baudrate,
                bytesize=8,
                parity=c.parity,
                stopbits=c.stopbits,
                timeout=c.timeout_s,
                retries=0,
            )
        if not client.connect():
            client.close()
            raise LinkLost(f"spindle: cannot connect to the drive at {self.where} ({c.transport})")
        self._client = client

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        self._client = None

    @property
    def is_open(self) -> bool:
        return self._client is not None

    # ------------------------------------------------------------------ reads
    def _read_block(self, table: str, address: int, count: int) -> list[int]:
        client = self._client
        if client is None:
            raise LinkLost("spindle: not open")
        read = client.read_input_registers if table == "input" else client.read_holding_registers
        self.requests += 1
        try:
            reply = read(address, count=count, device_id=self.config.device_id)
        except ConnectionException as exc:
            self.link_losses += 1
            raise LinkLost(f"spindle: connection to {self.where} lost: {exc}") from exc
        except ModbusIOException as exc:
            self.timeouts += 1
            raise DeviceTimeout(f"spindle: no reply from {self.where} within {self.config.timeout_s} s") from exc
        except (ModbusException, OSError) as exc:
            self.link_losses += 1
            raise LinkLost(f"spindle: Modbus failure at {self.where}: {exc}") from exc
        if reply.isError():
            self.exceptions += 1
            code = getattr(reply, "exception_code", 0)
            raise ModbusExceptionReply(
                _FUNCTION[table],
                code,
                f"spindle {table} registers {address}..{address + count - 1}",
            )
        words = list(reply.registers)
        if len(words) < count:
            raise LinkLost(f"spindle: short reply ({len(words)} of {count} registers)")
        return words

    def read(self) -> SpindleReading:
        """Poll speed, torque, status and trip code once."""
        tables: dict[tuple[str, int], int] = {}
        for table, start, count in self._blocks:
            for i, w in enumerate(self._read_block(table, start, count)):
                tables[(table, start + i)] = w
        t = time.monotonic()
        values = {}
        for name, spec in self.config.registers.items():
            words = [tables[(spec.table, spec.address + i)] for i in range(spec.n_registers)]
            values[name] = decode_register(spec, words)
        status = int(values["status"]) & 0xFFFFFFFF
        bits = self.config.status_bits
        return SpindleReading(
            t_s=t,
            torque_Nm=values["torque"],
            speed_rpm=values["speed"],
            status_word=status,
            ready=bool(status >> bits.ready & 1),
            running=bool(status >> bits.running & 1),
            tripped=bool(status >> bits.tripped & 1),
            trip_code=int(values["trip_code"]),
        )
