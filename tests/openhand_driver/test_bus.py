"""`DynamixelBus` against the emulated bus: set-up, cycles, and faults as typed values."""

from __future__ import annotations

import pytest

from openhand_driver import control_table as ct
from openhand_driver import protocol as pr
from openhand_driver.bus import DynamixelBus, Port, Reading, ServoSetup
from openhand_driver.faults import FaultKind
from tests.openhand_driver.emulation import LATENCY_MS
from tests.ros_helpers import wait_until

IDS = [13, 12, 11, 10]


def drain(bus) -> None:
    """Return once the emulator has handled every packet sent so far: it handles them in order,
    so after a PING to servo 13 has come back nothing sent before is still uncounted."""
    assert bus.ping(13) is None


def test_configure_writes_the_eeprom_with_torque_off(bus, emulator):
    emulator.servo(11).table[ct.TORQUE_ENABLE.address] = 1
    setup = ServoSetup(operating_mode=ct.MODE_POSITION, current_limit=342,
                       position_limits=(205, 2048), return_delay=0, watchdog=25)
    assert bus.configure(11, setup) == []
    servo = emulator.servo(11)
    assert not servo.torque_on
    assert [servo.get(i) for i in (ct.CURRENT_LIMIT, ct.MIN_POSITION_LIMIT,
                                   ct.MAX_POSITION_LIMIT, ct.RETURN_DELAY_TIME,
                                   ct.BUS_WATCHDOG)] == [342, 205, 2048, 0, 25]


def test_the_reply_timeout_follows_the_latency_timer(emulator):
    port = Port(emulator.path, latency_ms=1.0)
    assert port.openPort() and port.setBaudRate(1_000_000)
    try:
        port.setPacketTimeout(14)  # bytes of a 4-byte READ's status packet
        assert port.packet_timeout == pytest.approx(14 * port.tx_time_per_byte + 2 * 1.0 + 2.0)
    finally:
        port.closePort()


def test_ping_checks_the_model_number(bus, emulator):
    assert bus.ping(10) is None
    emulator.servo(10).table[0:2] = (1060).to_bytes(2, "little")  # an XL430
    fault = bus.ping(10)
    assert fault.kind is FaultKind.WRONG_MODEL and "1060" in fault.detail


def test_one_cycle_reads_the_state_block_and_writes_goals(bus, emulator):
    for sid in IDS:
        assert bus.set_torque(sid, True) is None
    assert bus.write_goals({13: 1500, 12: 1600, 11: 1700, 10: 1800})
    wait_until(lambda: [emulator.register(s, ct.GOAL_POSITION) for s in IDS] == [
        1500, 1600, 1700, 1800], 5, what="the sync write to land")  # no reply to wait for
    emulator.servo(12).load = -40.0
    states = bus.read_states(IDS)
    assert list(states) == IDS and all(isinstance(s, Reading) for s in states.values())
    for sid in IDS:
        assert states[sid].position == emulator.servo(sid).get(ct.PRESENT_POSITION)
    assert states[12].current < 0


def test_lost_replies_are_retried_and_persistent_silence_is_a_timeout(bus, emulator):
    emulator.servo(13).faults.drop_replies = 2  # within the 2 retries
    value, fault = bus.read(13, ct.MODEL_NUMBER)
    assert (value, fault) == (ct.XM430_W350_MODEL, None)
    emulator.servo(13).faults.drop_replies = -1
    value, fault = bus.read(13, ct.MODEL_NUMBER)
    assert value is None and fault.kind is FaultKind.TIMEOUT and fault.servo_id == 13


def test_corrupt_replies_are_a_typed_fault(bus, emulator):
    emulator.servo(11).faults.corrupt_replies = -1
    fault = bus.set_torque(11, True)
    assert fault.kind is FaultKind.CORRUPT
    emulator.clear_faults()
    assert bus.set_torque(11, True) is None


def test_a_rejected_write_is_not_retried_and_says_why(bus, emulator):
    bus.set_torque(10, True)
    drain(bus)
    before = emulator.received[10, pr.WRITE]
    fault = bus.write(10, ct.OPERATING_MODE, ct.MODE_EXTENDED_POSITION)
    assert fault.kind is FaultKind.REJECTED and "available" in fault.detail
    drain(bus)
    assert emulator.received[10, pr.WRITE] == before + 1  # not retried


def test_a_dropped_sync_read_reply_is_recovered_by_a_single_read(bus, emulator):
    emulator.servo(12).faults.drop_replies = 1
    states = bus.read_states(IDS)
    assert all(isinstance(s, Reading) for s in states.values())
    assert bus.missing == set()


def test_a_vanished_servo_is_missing_and_the_others_keep_their_cycle(bus, emulator):
    bus.probe_interval = bus.first_probe = 0.5
    emulator.servo(12).faults.vanished = True
    states = bus.read_states(IDS)
    assert states[12].kind is FaultKind.MISSING
    assert all(isinstance(states[s], Reading) for s in (13, 11, 10))
    drain(bus)
    before = emulator.received.copy()
    states = bus.read_states(IDS)
    assert states[12].kind is FaultKind.MISSING
    drain(bus)
    sent = emulator.received - before
    assert sent[pr.BROADCAST_ID, pr.SYNC_READ] == 1
    assert not any(sid == 12 for sid, _ in sent)  # nothing addressed to the missing servo
    emulator.servo(12).faults.vanished = False
    wait_until(lambda: isinstance(bus.read_states(IDS)[12], Reading), 10, 0.05,
               "servo 12 to be probed and back")
    assert bus.missing == set()


def test_a_missing_servo_is_probed_once_at_doubling_intervals(emulator):
    clock = [100.0]
    with DynamixelBus(emulator.path, probe_interval=0.4, first_probe=0.05,
                      latency_ms=LATENCY_MS, clock=lambda: clock[0]) as bus:
        emulator.servo(12).faults.vanished = True
        assert bus.read_states(IDS)[12].kind is FaultKind.MISSING  # at t = 0
        probes = []
        for t in (0.04, 0.06, 0.12, 0.17, 0.30, 0.38, 0.80, 1.00, 1.19, 1.21):
            clock[0] = 100.0 + t
            drain(bus)
            before = emulator.received[12, pr.PING]
            assert bus.read_states(IDS)[12].kind is FaultKind.MISSING
            drain(bus)
            sent = emulator.received[12, pr.PING] - before
            assert sent in (0, 1)  # one ping per probe: no retries
            if sent:
                probes.append(t)
        # Probes due at 0.05, then +0.1, +0.2, +0.4 (the cap), +0.4 after each probe seen.
        assert probes == [0.06, 0.17, 0.38, 0.80, 1.21]
        emulator.servo(12).faults.vanished = False
        clock[0] += 0.4
        assert isinstance(bus.read_states(IDS)[12], Reading) and bus.missing == set()


def test_alert_bit_and_health_report_a_latched_error_until_reboot(bus, emulator):
    emulator.latch_error(13, ct.HW_OVERHEATING)
    assert bus.read_states([13])[13].alert
    health, fault = bus.read_health(13)
    assert fault is None and health.hardware_error == ct.HW_OVERHEATING
    assert health.voltage == 12.0 and health.temperature == 32
    fault = bus.set_torque(13, True)
    assert fault.kind is FaultKind.HARDWARE and "overheating" in fault.detail
    assert bus.reboot(13) is None
    assert not bus.read_states([13])[13].alert
    assert bus.set_torque(13, True) is None


def test_estop_broadcast_turns_every_servo_off(bus, emulator):
    for sid in IDS:
        bus.set_torque(sid, True)
    bus.estop()
    assert bus.ping(10) is None  # the broadcast is processed before the next reply
    assert not any(s.torque_on for s in emulator.servos.values())


def test_a_vanished_adapter_gives_port_faults_not_exceptions(bus, emulator):
    assert bus.set_torque(10, True) is None
    emulator.close()  # like pulling the USB cable
    assert bus.write_goals({10: 2048}) is False
    states = bus.read_states(IDS)
    assert all(s.kind is FaultKind.MISSING for s in states.values())
    assert bus.set_torque(10, False).kind is FaultKind.PORT
    bus.estop()  # no exception: there is nothing left to send to
