"""The emulated XM430 bus, driven by plain dynamixel-sdk over its pseudo-terminal."""

from __future__ import annotations

import itertools
import os
import time

import dynamixel_sdk as sdk

from openhand_driver import control_table as ct
from openhand_driver import protocol as pr
from tests.ros_helpers import wait_until


def test_ping_answers_with_the_model_and_absent_ids_time_out(sdk_port):
    port, ph = sdk_port
    assert ph.ping(port, 10) == (ct.XM430_W350_MODEL, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    found, result = ph.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS and sorted(found) == [10, 11, 12, 13]


def test_eeprom_is_write_protected_while_torque_is_on(sdk_port, emulator):
    port, ph = sdk_port
    assert ph.write1ByteTxRx(port, 10, ct.OPERATING_MODE.address, 4) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 10, ct.TORQUE_ENABLE.address, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 10, ct.OPERATING_MODE.address, 3) == (
        sdk.COMM_SUCCESS, pr.ERR_ACCESS)
    assert emulator.servo(10).get(ct.OPERATING_MODE) == 4
    # Read-only items refuse writes whatever the torque.
    assert ph.write2ByteTxRx(port, 11, ct.MODEL_NUMBER.address, 1)[1] == pr.ERR_ACCESS


def test_goal_out_of_the_position_limits_is_refused(sdk_port, emulator):
    port, ph = sdk_port
    ph.write4ByteTxRx(port, 11, ct.MAX_POSITION_LIMIT.address, 3000)
    assert ph.write4ByteTxRx(port, 11, ct.GOAL_POSITION.address, 3500)[1] == pr.ERR_DATA_LIMIT
    assert emulator.servo(11).get(ct.GOAL_POSITION) != 3500


def test_motor_follows_the_goal_with_first_order_dynamics(sdk_port, emulator):
    port, ph = sdk_port
    start = ph.read4ByteTxRx(port, 12, ct.PRESENT_POSITION.address)[0]
    ph.write4ByteTxRx(port, 12, ct.GOAL_POSITION.address, start + 600)
    ph.write1ByteTxRx(port, 12, ct.TORQUE_ENABLE.address, 1)
    seen = [start]

    def arrived():
        position, result, _ = ph.read4ByteTxRx(port, 12, ct.PRESENT_POSITION.address)
        if result == sdk.COMM_SUCCESS:  # a read timed out on a loaded machine returns 0
            seen.append(position)
        return abs(seen[-1] - (start + 600)) <= 1

    wait_until(arrived, 10, 0.01, "the servo to reach its goal")
    assert all(b >= a for a, b in itertools.pairwise(seen))  # no overshoot
    assert len(set(seen)) > 2  # it moved through intermediate positions


def test_sync_write_then_sync_read_of_the_state_block(sdk_port, emulator):
    port, ph = sdk_port
    writer = sdk.GroupSyncWrite(port, ph, ct.GOAL_POSITION.address, 4)
    for sid in (10, 11, 12, 13):
        ph.write1ByteTxRx(port, sid, ct.TORQUE_ENABLE.address, 1)
        writer.addParam(sid, list((1000 + 100 * sid).to_bytes(4, "little")))
    assert writer.txPacket() == sdk.COMM_SUCCESS
    wait_until(lambda: [emulator.register(s, ct.GOAL_POSITION) for s in (10, 11, 12, 13)] == [
        2000, 2100, 2200, 2300], 5, what="the sync write to land")
    reader = sdk.GroupSyncRead(port, ph, ct.STATE_BLOCK_ADDRESS, ct.STATE_BLOCK_SIZE)
    for sid in (10, 11, 12, 13):
        reader.addParam(sid)

    def all_there():
        if reader.txRxPacket() != sdk.COMM_SUCCESS:  # a reply late on a loaded machine
            return False
        return all(abs(reader.getData(s, ct.PRESENT_POSITION.address, 4) - (1000 + 100 * s)) <= 1
                   for s in (10, 11, 12, 13))

    wait_until(all_there, 10, 0.02, "all four servos at their goals")


def test_broadcast_torque_off_reaches_every_servo_without_replies(sdk_port, emulator):
    port, ph = sdk_port
    for sid in (10, 11, 12, 13):
        ph.write1ByteTxRx(port, sid, ct.TORQUE_ENABLE.address, 1)
    assert ph.write1ByteTxOnly(port, sdk.BROADCAST_ID, ct.TORQUE_ENABLE.address, 0) == 0
    wait_until(lambda: not any(s.torque_on for s in emulator.servos.values()), 5,
               what="every torque off")
    assert ph.ping(port, 10)[1] == sdk.COMM_SUCCESS  # no stray broadcast replies in the way


def test_latched_hardware_error_sets_alert_and_only_reboot_clears_it(sdk_port, emulator):
    port, ph = sdk_port
    ph.write1ByteTxRx(port, 13, ct.TORQUE_ENABLE.address, 1)
    emulator.latch_error(13, ct.HW_OVERLOAD)
    bits, result, error = ph.read1ByteTxRx(port, 13, ct.HARDWARE_ERROR_STATUS.address)
    assert (bits, result, error) == (ct.HW_OVERLOAD, sdk.COMM_SUCCESS, pr.ALERT)
    assert not emulator.servo(13).torque_on  # overload is in the default Shutdown mask
    assert ph.write1ByteTxRx(port, 13, ct.TORQUE_ENABLE.address, 1) == (
        sdk.COMM_SUCCESS, pr.ALERT | pr.ERR_RESULT_FAIL)
    assert ph.reboot(port, 13) == (sdk.COMM_SUCCESS, pr.ALERT)
    assert ph.read1ByteTxRx(port, 13, ct.HARDWARE_ERROR_STATUS.address) == (0, 0, 0)
    assert ph.write1ByteTxRx(port, 13, ct.TORQUE_ENABLE.address, 1) == (sdk.COMM_SUCCESS, 0)


def test_injected_faults_and_recovery(sdk_port, emulator):
    port, ph = sdk_port
    faults = emulator.servo(10).faults
    faults.drop_replies = 1
    assert ph.ping(port, 10)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.ping(port, 10)[1] == sdk.COMM_SUCCESS
    faults.corrupt_replies = 1
    assert ph.ping(port, 10)[1] == sdk.COMM_RX_CORRUPT
    faults.vanished = True
    assert ph.ping(port, 10)[1] == sdk.COMM_RX_TIMEOUT
    emulator.clear_faults()
    assert ph.ping(port, 10)[1] == sdk.COMM_SUCCESS
    faults = emulator.servo(10).faults
    faults.reply_delay = 0.01
    began = time.monotonic()
    assert ph.ping(port, 10)[1] == sdk.COMM_SUCCESS
    assert time.monotonic() - began >= 0.01


def test_instruction_with_a_bad_crc_gets_a_crc_error_status(emulator):
    fd = os.open(emulator.path, os.O_RDWR | os.O_NOCTTY)
    try:
        packet = bytearray(pr.build_packet(11, pr.PING))
        packet[-2] ^= 0x55
        os.write(fd, bytes(packet))
        parser = pr.PacketParser()
        replies = wait_until(lambda: parser.feed(os.read(fd, 64)), 5, what="a status packet")
    finally:
        os.close(fd)
    assert replies[0].servo_id == 11 and replies[0].instruction == pr.STATUS
    assert replies[0].params[0] == pr.ERR_CRC


def test_bus_watchdog_stops_the_servo_and_blocks_goals_until_cleared(sdk_port, emulator):
    port, ph = sdk_port
    ph.write1ByteTxRx(port, 12, ct.TORQUE_ENABLE.address, 1)
    ph.write1ByteTxRx(port, 12, ct.BUS_WATCHDOG.address, 2)  # 40 ms
    wait_until(lambda: emulator.register(12, ct.BUS_WATCHDOG) == -1, 5, 0.05,
               "the watchdog to expire")
    assert ph.write4ByteTxRx(port, 12, ct.GOAL_POSITION.address, 100)[1] == pr.ERR_DATA_RANGE
    ph.write1ByteTxRx(port, 12, ct.BUS_WATCHDOG.address, 0)
    assert ph.write4ByteTxRx(port, 12, ct.GOAL_POSITION.address, 100) == (sdk.COMM_SUCCESS, 0)


def test_runs_as_its_own_process_and_prints_its_pty(tmp_path):
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "openhand_driver.emulated_bus", "--ids", "7"],
                            stdout=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        port = sdk.PortHandler(path)
        assert port.openPort()
        assert sdk.PacketHandler(2.0).ping(port, 7)[0] == ct.XM430_W350_MODEL
        port.closePort()
    finally:
        proc.terminate()
        assert proc.wait(20) == 0

