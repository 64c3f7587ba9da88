"""Tendon motors: dynamixel-sdk through a pty to an emulated Protocol 2.0 bus."""

from __future__ import annotations

import time

import numpy as np
import pytest
from dynamixel_sdk import PacketHandler

from pcc_estimation.drivers.dynamixel_bus import (
    INST_SYNC_READ,
    INST_SYNC_WRITE,
    EmulatedDynamixelBus,
    dxl_crc,
)
from pcc_estimation.drivers.motors import MotorError, TendonMotors

IDS = [1, 2, 3]


def test_crc_matches_the_sdk():
    data = bytes(range(200))
    assert dxl_crc(data) == PacketHandler(2.0).updateCRC(0, list(data), len(data))


@pytest.fixture
def bus():
    b = EmulatedDynamixelBus(IDS)
    yield b
    b.stop()


def test_set_and_read_lengths(bus):
    with TendonMotors(
        bus.port,
        IDS,
        spool_radius=0.01,
        min_length=[-0.05] * 3,
        max_length=[0.05] * 3,
        profile_velocity=0,
    ) as motors:
        assert all(bus.torque(i) for i in IDS)
        goal = np.array([-0.01, 0.0, 0.02])  # m, relative to the start
        motors.set_lengths(goal)
        time.sleep(0.05)
        np.testing.assert_allclose(motors.read_lengths(), goal, atol=2 * np.pi * 0.01 / 4096)
        # tendon 1 shortened by 1 cm on a 1 cm spool: 1/(2 pi) turn of positive ticks
        assert bus.position(1) == round(4096 / (2 * np.pi))
        insts = {inst for _, inst in bus.packets}
        assert INST_SYNC_WRITE in insts and INST_SYNC_READ in insts
        with pytest.raises(MotorError, match=r"tendon 3 \(motor 3\) length 0.0600 m is outside"):
            motors.set_lengths([0.0, 0.0, 0.06])
    assert not any(bus.torque(i) for i in IDS)  # torque off on close


def test_motors_move_at_profile_velocity(bus):
    with TendonMotors(bus.port, IDS, spool_radius=0.01, profile_velocity=50) as motors:
        motors.set_lengths([-0.05, 0.0, 0.0])  # 0.8 turn
        time.sleep(0.1)
        mid = motors.read_lengths()[0]
        assert -0.05 < mid < -0.001  # on its way (50 * 0.229 rpm = 0.19 turn/s)


def test_torque_off_on_exception(bus):
    with pytest.raises(RuntimeError, match="boom"), TendonMotors(bus.port, IDS, 0.01):
        raise RuntimeError("boom")
    assert not any(bus.torque(i) for i in IDS)


def test_unopenable_port_is_one_line():
    with pytest.raises(MotorError, match="/dev/nonexistent-u2d2: cannot open the motor port"):
        TendonMotors("/dev/nonexistent-u2d2", IDS, spool_radius=0.01)


def test_silent_motor_is_named():
    b = EmulatedDynamixelBus(IDS, silent=(2,))
    try:
        with pytest.raises(MotorError, match=r"motor 2 does not answer \(ping"):
            TendonMotors(b.port, IDS, spool_radius=0.01)
        assert not b.torque(1)
    finally:
        b.stop()
