"""An emulated Dynamixel Protocol 2.0 bus of XM430-W210-T motors on a pseudo-terminal.

It implements the packet format (header ``FF FF FD 00``, ID, length, instruction, parameters with
byte stuffing, CRC-16 poly 0x8005), PING, READ, WRITE, SYNC READ and SYNC WRITE, status packets
with error bytes (access error when the operating mode is written with torque on, data range
for bad addresses, CRC error), and motors whose present position moves toward the goal at the
profile velocity while torque is on. Faults: ``silent`` IDs never answer (a motor that is off or
unplugged), ``silent_after`` IDs stop answering that many seconds after the bus starts (a cable
pulled mid-run), and :meth:`EmulatedDynamixelBus.hardware_fault` puts a motor in the XM430's
shutdown (torque off, the alert bit in every status packet, the cause in Hardware Error Status);
``lose_answers`` drops that many of the next status packets (the instructions are carried out:
noise on the line, or a host too slow to read them in time).

Motor time is the monotonic clock, read when a request is served: a host too busy to serve the
bus promptly delays answers (the driver retries), never the motion. With ``state_file`` the bus
rewrites that JSON file (atomically) whenever a torque enable changes and when it stops:
``{"torque": {"1": false, ...}, "silent": [...]}``; another process (a test) can then see which
motors were left torqued, however the driving process ended.
"""

from __future__ import annotations

import json
import os
import select
import struct
import threading
import time
from collections.abc import Mapping
from pathlib import Path

from .crc import crc16
from .emulators import PtyDevice
from .xm430 import (
    ERR_ACCESS,
    ERR_ALERT,
    ERR_CRC,
    ERR_DATA_RANGE,
    ERR_INSTRUCTION,
    POSITION_MODE,
    TICKS_PER_TURN,
    VELOCITY_UNIT_RPM,
    XM430,
)

__all__ = ["dxl_crc", "EmulatedDynamixelBus", "XM430"]

HEADER = b"\xff\xff\xfd\x00"
INST_PING, INST_READ, INST_WRITE, INST_STATUS = 0x01, 0x02, 0x03, 0x55
INST_SYNC_READ, INST_SYNC_WRITE = 0x82, 0x83


def dxl_crc(data: bytes) -> int:
    """Dynamixel Protocol 2.0 CRC-16 (poly 0x8005, init 0, not reflected)."""
    return crc16(data, 0x8005, 0)


def _stuff(params: bytes) -> bytes:
    return params.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def _unstuff(params: bytes) -> bytes:
    return params.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


class _Motor:
    def __init__(self) -> None:
        self.table = bytearray(XM430.TABLE_SIZE)
        struct.pack_into("<H", self.table, XM430.MODEL_NUMBER, XM430.MODEL)
        self.table[XM430.OPERATING_MODE] = POSITION_MODE
        self._pos = 0.0
        self._t = time.monotonic()

    def _advance(self) -> None:
        now = time.monotonic()
        dt, self._t = now - self._t, now
        if not self.table[XM430.TORQUE_ENABLE]:
            return
        goal = struct.unpack_from("<i", self.table, XM430.GOAL_POSITION)[0]
        vel = struct.unpack_from("<I", self.table, XM430.PROFILE_VELOCITY)[0]
        step = (
            abs(goal - self._pos)
            if vel == 0
            else vel * VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_TURN * dt
        )
        self._pos += max(-step, min(step, goal - self._pos))
        struct.pack_into("<i", self.table, XM430.PRESENT_POSITION, int(round(self._pos)))

    @property
    def alert(self) -> int:
        return ERR_ALERT if self.table[XM430.HARDWARE_ERROR_STATUS] else 0

    def read(self, addr: int, length: int) -> bytes:
        self._advance()
        return bytes(self.table[addr : addr + length])

    def write(self, addr: int, data: bytes) -> int:
        self._advance()
        if addr + len(data) > XM430.TABLE_SIZE or addr < 0:
            return ERR_DATA_RANGE
        if addr <= XM430.OPERATING_MODE < addr + len(data) and self.table[XM430.TORQUE_ENABLE]:
            return ERR_ACCESS  # EEPROM area is locked while torque is on
        self.table[addr : addr + len(data)] = data
        if self.alert:  # in shutdown torque stays off until a reboot
            self.table[XM430.TORQUE_ENABLE] = 0
        return 0

    def shutdown(self, bits: int) -> None:
        self._advance()
        self.table[XM430.HARDWARE_ERROR_STATUS] |= bits
        self.table[XM430.TORQUE_ENABLE] = 0


class EmulatedDynamixelBus(PtyDevice):
    """Motors with the given IDs behind a pty; serve requests in a background thread.

    Parameters
    ----------
    ids : list of int
    silent : tuple of int
        IDs that never answer.
    silent_after : mapping of int to float, optional
        ID -> seconds after the bus starts from which that motor no longer answers (it keeps
        its torque, as a powered motor whose cable came off does).
    state_file : str or Path, optional
        JSON file of every motor's torque enable, rewritten when one changes and on
        :meth:`stop` (see the module docstring).
    """

    def __init__(
        self,
        ids: list[int],
        silent: tuple[int, ...] = (),
        silent_after: Mapping[int, float] | None = None,
        state_file: str | Path | None = None,
    ) -> None:
        super().__init__()
        self.motors = {i: _Motor() for i in ids}
        self.silent = set(silent)
        self.lose_answers = 0  # status packets still to drop (set it to inject a fault)
        self.packets: list[tuple[int, int]] = []  # (id, instruction) of every request seen
        self.state_file = None if state_file is None else Path(state_file)
        self._lock = threading.RLock()  # motors are read by the plant's thread too
        self._buf = bytearray()
        self._stop = threading.Event()
        t0 = time.monotonic()
        self._silent_at = {int(i): t0 + float(s) for i, s in (silent_after or {}).items()}
        self._torque_seen = self._torques()
        self._save_state()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def position(self, motor_id: int) -> int:
        """Present position of a motor, ticks."""
        with self._lock:
            raw = self.motors[motor_id].read(XM430.PRESENT_POSITION, 4)
        return struct.unpack("<i", raw)[0]

    def torque(self, motor_id: int) -> bool:
        """Torque enable of a motor."""
        with self._lock:
            return bool(self.motors[motor_id].read(XM430.TORQUE_ENABLE, 1)[0])

    def hardware_fault(self, motor_id: int, bits: int) -> None:
        """Put a motor in shutdown with these Hardware Error Status bits (e.g. 0x20 overload)."""
        with self._lock:
            self.motors[motor_id].shutdown(bits)
        self._torque_changed()

    def is_silent(self, motor_id: int) -> bool:
        """Whether the motor does not answer (now)."""
        at = self._silent_at.get(motor_id)
        return motor_id in self.silent or (at is not None and time.monotonic() >= at)

    def stop(self) -> None:
        """Stop serving and close the bus."""
        self._stop.set()
        self._thread.join(2.0)
        self.disconnect()
        with self._lock:
            self._save_state()

    def _torques(self) -> dict[int, bool]:
        with self._lock:
            return {i: bool(m.table[XM430.TORQUE_ENABLE]) for i, m in self.motors.items()}

    def _torque_changed(self) -> None:
        with self._lock:  # one writer of the state file at a time
            now = self._torques()
            if now != self._torque_seen:
                self._torque_seen = now
                self._save_state()

    def _save_state(self) -> None:
        if self.state_file is None:
            return
        state = {
            "torque": {str(i): on for i, on in self._torques().items()},
            "silent": sorted(i for i in self.motors if self.is_silent(i)),
        }
        tmp = self.state_file.with_name(self.state_file.name + ".tmp")
        tmp.write_text(json.dumps(state) + "\n")
        os.replace(tmp, self.state_file)

    def _status(self, motor_id: int, error: int, params: bytes = b"") -> None:
        self._torque_changed()  # before the answer: once the driver has it, the file is current
        if self.lose_answers > 0:
            self.lose_answers -= 1
            return
        error |= self.motors[motor_id].alert
        body = bytes([motor_id]) + struct.pack("<H", len(_stuff(params)) + 4)
        pkt = HEADER + body + bytes([INST_STATUS, error]) + _stuff(params)
        self.write(pkt + struct.pack("<H", dxl_crc(pkt)))

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.02)
                if ready:
                    self._buf += os.read(self._master, 4096)
                while True:
                    with self._lock:
                        if not self._handle_one():
                            break
            except OSError:  # the driver's end closed, or stop() closed ours
                return

    def _handle_one(self) -> bool:
        buf = self._buf
        start = buf.find(HEADER)
        if start < 0:
            del buf[: max(0, len(buf) - 3)]
            return False
        del buf[:start]
        if len(buf) < 7:
            return False
        motor_id = buf[4]
        length = struct.unpack_from("<H", buf, 5)[0]
        total = 7 + length
        if len(buf) < total:
            return False
        pkt = bytes(buf[:total])
        del buf[:total]
        inst = pkt[7]
        self.packets.append((motor_id, inst))
        crc = struct.unpack_from("<H", pkt, total - 2)[0]
        params = _unstuff(pkt[8 : total - 2])
        if dxl_crc(pkt[:-2]) != crc:
            if motor_id in self.motors and not self.is_silent(motor_id):
                self._status(motor_id, ERR_CRC)
            return True
        if inst == INST_SYNC_WRITE:
            addr, size = struct.unpack_from("<HH", params, 0)
            for k in range(4, len(params), 1 + size):
                mid = params[k]
                if mid in self.motors and not self.is_silent(mid):
                    self.motors[mid].write(addr, params[k + 1 : k + 1 + size])
            self._torque_changed()
            return True
        if inst == INST_SYNC_READ:
            addr, size = struct.unpack_from("<HH", params, 0)
            for mid in params[4:]:
                if mid in self.motors and not self.is_silent(mid):
                    self._status(mid, 0, self.motors[mid].read(addr, size))
            return True
        if motor_id not in self.motors or self.is_silent(motor_id):
            return True
        motor = self.motors[motor_id]
        if inst == INST_PING:
            self._status(motor_id, 0, struct.pack("<HB", XM430.MODEL, 52))
        elif inst == INST_READ:
            addr, size = struct.unpack_from("<HH", params, 0)
            if addr + size > XM430.TABLE_SIZE:
                self._status(motor_id, ERR_DATA_RANGE)
            else:
                self._status(motor_id, 0, motor.read(addr, size))
        elif inst == INST_WRITE:
            addr = struct.unpack_from("<H", params, 0)[0]
            self._status(motor_id, motor.write(addr, params[2:]))
        else:
            self._status(motor_id, ERR_INSTRUCTION)
        return True
