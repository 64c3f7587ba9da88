"""The sketch's frame encoder, built on the host, against FRAME.md and the Python driver.

``firmware/pcc_imu_streamer/frame.h`` is the code the Uno runs to read the BNO055s and encode a
frame; ``tests/firmware_host.cpp`` includes it with a mocked I2C bus (BNO055 register files, a
TCA9548A) and prints the frames it builds. Its bytes must equal FRAME.md's examples, which this
module parses out of the page (so the page and the test cannot diverge), and the driver's
decoder must read them back as the register values that went in. The AVR build itself is
``.ci/run``'s (``make -C firmware/pcc_imu_streamer``).
"""

from __future__ import annotations

import binascii
import re
import shutil
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from pcc_estimation.drivers.imu_protocol import (
    ACCEL_SCALE,
    GYRO_SCALE,
    MAG_SCALE,
    QUAT_SCALE,
    FrameDecoder,
    ImuFrame,
    encode_frame,
    frame_length,
)
from pcc_estimation.recording import QUAT_FAULTS, quaternion_faults

from .conftest import TOL_FRAME_LSB

ROOT = Path(__file__).resolve().parents[1]
FRAME_MD = ROOT / "firmware" / "FRAME.md"
SKETCH = ROOT / "firmware" / "pcc_imu_streamer"
HOST_SRC = Path(__file__).with_name("firmware_host.cpp")

# A byte line of an example: upper-case hex pairs, then (after two spaces) what they are.
_BYTE_LINE = re.compile(r"((?:[0-9A-F]{2} )*[0-9A-F]{2})(?: {2,}.*)?")
_HEAD_LINE = re.compile(r"(fused|raw), seq (\d+), t_us (\d+)")
_IMU_LINE = re.compile(r"imu (0x[0-9A-F]{2}): (.*)")
_FIELDS = {"q": 4, "calib": 1, "gyro": 3, "accel": 3, "mag": 3}


@dataclass(frozen=True)
class Imu:
    """One BNO055 on the mocked bus.

    ``regs``: qw qx qy qz, calib, gx gy gz, ax ay az, mx my mz as the chip stores them (int16
    register values, CALIB_STAT byte); ``present`` False: nothing answers its address.
    """

    address: int
    regs: tuple[int, ...]
    present: bool = True
    channel: int = -1


@dataclass(frozen=True)
class Frame:
    """What the sketch reads for one frame, and (for FRAME.md's examples) the bytes it sends."""

    raw: bool
    seq: int
    t_us: int
    imus: tuple[Imu, ...]
    data: bytes = b""
    title: str = ""


def _parse_imu(line: str) -> Imu:
    address, rest = _IMU_LINE.fullmatch(line).groups()
    if rest == "absent":
        return Imu(int(address, 16), (0,) * 14, present=False)
    values = {name: [0] * size for name, size in _FIELDS.items()}
    for field in rest.split(", "):
        name, *nums = field.split()
        assert name in _FIELDS and len(nums) == _FIELDS[name], f"FRAME.md: bad field {field!r}"
        values[name] = [int(v, 0) for v in nums]
    return Imu(int(address, 16), tuple(v for name in _FIELDS for v in values[name]))


def parse_examples(text: str) -> list[Frame]:
    """FRAME.md's examples: under ``## Examples``, a ``### title`` and a ``text`` block each."""
    section = text.split("\n## Examples\n", 1)[1]
    examples = []
    for m in re.finditer(r"^### (.+?)$.*?^```text\n(.*?)^```", section, re.S | re.M):
        title, (head, *lines) = m.group(1), m.group(2).splitlines()
        mode, seq, t_us = _HEAD_LINE.fullmatch(head).groups()
        imus = [_parse_imu(line) for line in lines if line.startswith("imu ")]
        data = bytearray()
        for line in lines[len(imus) :]:
            byte_line = _BYTE_LINE.fullmatch(line)
            assert byte_line, f"FRAME.md, example {title!r}: not a byte line: {line!r}"
            data += bytes.fromhex(byte_line.group(1))
        examples.append(Frame(mode == "raw", int(seq), int(t_us), tuple(imus), bytes(data), title))
    return examples


EXAMPLES = parse_examples(FRAME_MD.read_text())


def check_decoded(got: ImuFrame, sent: Frame) -> None:
    """The decoder read exactly the register values that went in, at the format's scales."""
    regs = np.array([imu.regs for imu in sent.imus])
    assert (got.seq, got.t_us) == (sent.seq % 2**16, sent.t_us % 2**32)
    np.testing.assert_array_equal(got.quat_wxyz, regs[:, 0:4] * QUAT_SCALE)
    calib = regs[:, 4:5] >> np.array([6, 4, 2, 0]) & 3
    np.testing.assert_array_equal(got.calib, calib)
    if not sent.raw:
        assert got.gyro is None and got.accel is None and got.mag is None
        return
    np.testing.assert_array_equal(got.gyro, regs[:, 5:8] * GYRO_SCALE)
    np.testing.assert_array_equal(got.accel, regs[:, 8:11] * ACCEL_SCALE)
    np.testing.assert_array_equal(got.mag, regs[:, 11:14] * MAG_SCALE)


def test_frame_md_examples_are_frames_the_driver_reads():
    """Each example is self-consistent (length, CRC by Python's own CRC-CCITT) and decodes to
    its register values; together they cover the format's edge cases."""
    assert len(EXAMPLES) >= 4
    for ex in EXAMPLES:
        body = ex.data[2:-2]
        assert ex.data[:2] == b"\xa5\x5a", ex.title
        assert len(ex.data) == frame_length(len(ex.imus), ex.raw), ex.title
        # binascii.crc_hqx is CRC-16/CCITT with the init given: CCITT-FALSE with 0xFFFF.
        assert ex.data[-2:] == binascii.crc_hqx(body, 0xFFFF).to_bytes(2, "little"), ex.title
        (got,) = FrameDecoder().feed(ex.data)
        check_decoded(got, ex)
        regs = np.array([imu.regs for imu in ex.imus])
        vecs = (regs[:, 5:8] * GYRO_SCALE, regs[:, 8:11] * ACCEL_SCALE, regs[:, 11:14] * MAG_SCALE)
        calib = regs[:, 4:5] >> np.array([6, 4, 2, 0]) & 3
        again = encode_frame(
            ex.seq, ex.t_us, regs[:, :4] * QUAT_SCALE, calib, *(vecs if ex.raw else ())
        )
        assert again == ex.data, f"{ex.title}: the driver's encoder disagrees"
    regs = np.concatenate([[imu.regs for imu in ex.imus] for ex in EXAMPLES])
    assert {ex.raw for ex in EXAMPLES} == {False, True}
    assert regs.min() == -32768 and regs.max() == 32767 and (regs[:, 0:4] < 0).any()
    assert any(b"\xa5\x5a" in ex.data[2:] for ex in EXAMPLES)  # a sync inside the payload
    assert any(not imu.present for ex in EXAMPLES for imu in ex.imus)
    assert any(ex.seq == 2**16 - 1 and ex.t_us == 2**32 - 1 for ex in EXAMPLES)


def test_sketch_encodes_through_frame_h():
    """The .ino sends what frame.h builds: no second encoder on the board."""
    ino = (SKETCH / "pcc_imu_streamer.ino").read_text()
    assert '#include "frame.h"' in ino
    assert "build_frame(" in ino and "crc16(" not in ino and "0xA5" not in ino


@pytest.fixture(scope="module")
def host_encoder(tmp_path_factory) -> Callable[[Sequence[Frame]], list[bytes]]:
    """frame.h compiled for the host on the mocked bus: frames in, their bytes out."""
    gxx = shutil.which("g++")
    if gxx is None:
        pytest.skip("no g++: the host build of the sketch's encoder is not checked")
    exe = tmp_path_factory.mktemp("firmware") / "frame_host"
    flags = ["-std=c++11", "-O1", "-Wall", "-Wextra", "-Werror", f"-I{SKETCH}"]
    build = subprocess.run([gxx, *flags, str(HOST_SRC), "-o", str(exe)], capture_output=True)
    if build.returncode:
        pytest.fail(f"g++ {HOST_SRC.name} failed:\n{build.stderr.decode()}")

    def encode(frames: Sequence[Frame]) -> list[bytes]:
        lines = []
        for f in frames:
            lines.append(f"frame {int(f.raw)} {f.seq % 2**16} {f.t_us % 2**32} {len(f.imus)}")
            for imu in f.imus:
                regs = " ".join(map(str, imu.regs))
                lines.append(f"imu {imu.channel} {imu.address} {int(imu.present)} {regs}")
        run = subprocess.run([exe], input="\n".join(lines), capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        return [bytes.fromhex(line) for line in run.stdout.split()]

    return encode


def test_host_build_sends_frame_md_examples_byte_for_byte(host_encoder):
    for ex, data in zip(EXAMPLES, host_encoder(EXAMPLES), strict=True):
        assert data.hex(" ") == ex.data.hex(" "), ex.title


def _quantised(values: np.ndarray, scale: float) -> np.ndarray:
    return np.round(values / scale).astype(int)


def test_host_frames_decode_to_what_the_imus_measured(host_encoder, rng):
    """Unit quaternions and raw readings in physical units, stored as the BNO055 would, sent by
    the host build across the seq and t_us wraps (fused, raw, and 16 IMUs through the mux),
    after a torn frame: the driver reads every frame back within half an LSB."""
    sent = []
    main_bus = [(-1, 0x28), (-1, 0x29)]
    through_mux = [(c, a) for c in range(8) for a in (0x28, 0x29)]
    for k, (raw, n) in enumerate([(False, 2)] * 3 + [(True, 2)] * 3 + [(False, 16), (True, 16)]):
        seq, t_us = 2**16 - 4 + k, 2**32 - 35_000 + 10_000 * k
        quat = rng.normal(size=(n, 4))
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        gyro, accel, mag = rng.normal(scale=(2.0, 5.0, 40.0), size=(n, 3, 3)).transpose(2, 0, 1)
        calib = rng.integers(0, 4, size=(n, 4))
        regs = np.hstack(
            [
                _quantised(quat, QUAT_SCALE),
                calib @ np.array([[64], [16], [4], [1]]),
                _quantised(gyro, GYRO_SCALE),
                _quantised(accel, ACCEL_SCALE),
                _quantised(mag, MAG_SCALE),
            ]
        )
        slots = main_bus if n == 2 else through_mux
        imus = tuple(
            Imu(a, tuple(r), channel=c) for (c, a), r in zip(slots, regs.tolist(), strict=True)
        )
        sent.append((Frame(raw, seq, t_us, imus), quat, gyro, accel, mag, calib))
    data = host_encoder([s[0] for s in sent])
    stream = data[3][: len(data[3]) // 2] + b"".join(data)
    decoder = FrameDecoder()
    got = [f for i in range(0, len(stream), 7) for f in decoder.feed(stream[i : i + 7])]
    assert len(got) == len(sent)
    assert decoder.stats.crc_errors >= 1  # the torn frame
    assert (decoder.stats.dropped, decoder.stats.restarts) == (0, 0)
    for f, (frame, quat, gyro, accel, mag, calib) in zip(got, sent, strict=True):
        check_decoded(f, frame)
        np.testing.assert_allclose(f.quat_wxyz, quat, rtol=0, atol=TOL_FRAME_LSB * QUAT_SCALE)
        np.testing.assert_array_equal(f.calib, calib)
        if frame.raw:
            for v, true, scale in ((f.gyro, gyro, GYRO_SCALE), (f.accel, accel, ACCEL_SCALE)):
                np.testing.assert_allclose(v, true, rtol=0, atol=TOL_FRAME_LSB * scale)
            np.testing.assert_allclose(f.mag, mag, rtol=0, atol=TOL_FRAME_LSB * MAG_SCALE)
    assert [f.seq for f in got[3:6]] == [65535, 0, 1]
    assert got[3].t_us > got[4].t_us  # t_us wrapped between the two


def test_host_build_reads_each_imu_through_the_mux_and_zeros_a_silent_one(host_encoder):
    """Four IMUs on two mux channels at the same two addresses: each block holds its own
    IMU's registers; one that does not answer sends zeros, a quaternion the host rejects."""
    slots = [(0, 0x28), (0, 0x29), (1, 0x28), (1, 0x29)]
    imus = tuple(
        Imu(
            a,
            (1000 * (i + 1), -i, i, 7, 0xE4 + i, 16 * i, -i, 1, 981, -i, 3, 5, 6, 7 * i),
            channel=c,
        )
        for i, (c, a) in enumerate(slots)
    )
    silent = replace(imus[2], present=False)
    frames = [Frame(True, 3, 4000, imus), Frame(True, 4, 14_000, imus[:2] + (silent, imus[3]))]
    first, second = (FrameDecoder().feed(d)[0] for d in host_encoder(frames))
    check_decoded(first, frames[0])
    expected = replace(frames[1], imus=imus[:2] + (replace(silent, regs=(0,) * 14), imus[3]))
    check_decoded(second, expected)
    faults = quaternion_faults(second.quat_wxyz)
    assert [QUAT_FAULTS[i] for i in faults] == ["", "", "zero quaternion", ""]
