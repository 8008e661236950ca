"""The reset state machine driving the Dynamixel winch on the emulated bus."""

from __future__ import annotations

import itertools
import time

import pytest

from openhand_driver import control_table as ct
from openhand_driver.bus import DynamixelBus
from openhand_driver.faults import FaultKind
from reset_crane.sequence import Phase, ResetSequence
from reset_crane.winch import DynamixelWinch, WinchConfig
from tests.openhand_driver.emulation import LATENCY_MS
from tests.reset_crane.conftest import WINCH_ID, fast_config
from tests.ros_helpers import wait_until


def run(seq: ResetSequence, timeout: float = 30.0, until=None) -> Phase:
    """Step every 10 ms until the reset ends or `until(seq)` holds (then it must still run)."""
    def done():
        seq.step(time.monotonic())
        return not seq.running or (until is not None and until(seq))
    wait_until(done, timeout, 0.01, "the reset sequence")
    if until is not None:
        assert seq.running, f"the reset ended early: {seq.result}"
    return seq.phase


def phases(seq: ResetSequence) -> list[str]:
    return [t.target.value for t in seq.transitions]


def test_normal_sequence_goes_through_every_phase(winch, winch_bus):
    config = fast_config()
    seq = ResetSequence(winch, config, log=lambda _: None)
    assert seq.start(time.monotonic()) == (True, "reset started")
    assert run(seq) is Phase.IDLE
    assert phases(seq) == ["lifting", "holding", "lowering", "releasing", "idle"]
    assert seq.result[0], seq.result
    assert "length limit" in seq.transitions[1].reason
    history = winch_bus.servo(WINCH_ID).goal_history
    within = config.tolerance * abs(winch.to_counts(1.0) - winch.to_counts(0.0))  # counts
    assert abs(max(history) - winch.to_counts(config.palm_wound)) <= within  # up to the palm
    assert abs(history[-1] - winch.to_counts(config.slack_wound)) <= within  # back to slack
    peak = history.index(max(history))
    assert all(b >= a for a, b in itertools.pairwise(history[:peak + 1]))


def test_object_reaching_the_palm_is_detected_from_the_current(winch, winch_bus):
    config = fast_config()
    with winch_bus.lock:
        winch_bus.servo(WINCH_ID).obstacle = winch.to_counts(config.palm_wound - 0.005)
    seq = ResetSequence(winch, config, log=lambda _: None)
    seq.start(time.monotonic())
    run(seq, until=lambda s: s.phase is not Phase.LIFTING)
    assert seq.phase is Phase.HOLDING and "in the palm" in seq.transitions[-1].reason
    with winch_bus.lock:
        winch_bus.servo(WINCH_ID).obstacle = None
    assert run(seq) is Phase.IDLE and seq.result[0]


def snagged(winch, winch_bus) -> tuple[ResetSequence, list[str]]:
    """A started reset whose tether snags 8 mm in, and the lines it logs."""
    with winch_bus.lock:
        winch_bus.servo(WINCH_ID).obstacle = winch.to_counts(0.008)
    lines: list[str] = []
    seq = ResetSequence(winch, fast_config(), log=lines.append)
    seq.start(time.monotonic())
    return seq, lines


def test_a_snag_far_from_the_palm_is_a_stall(winch, winch_bus):
    seq, lines = snagged(winch, winch_bus)
    config = seq.config
    assert run(seq) is Phase.FAULT
    assert "stall while lifting at 0.00" in seq.result[1]
    assert f"after {config.lift_retries} retries" in seq.result[1]
    assert sum("paying out" in line for line in lines) == config.lift_retries


def test_a_snag_that_comes_free_is_lifted_again_after_paying_out(winch, winch_bus):
    seq, lines = snagged(winch, winch_bus)
    run(seq, until=lambda s: any("paying out" in line for line in lines))
    with winch_bus.lock:  # the swinging object slips off the finger it caught on
        winch_bus.servo(WINCH_ID).obstacle = None
    assert run(seq) is Phase.IDLE and seq.result[0], seq.transitions
    assert [t.target for t in seq.transitions].count(Phase.LIFTING) == 1


@pytest.mark.parametrize("phase, overrides", [
    ("lifting", {"lift_speed": 0.01, "lift_timeout": 0.3}),
    ("lowering", {"lower_speed": 0.005, "lower_timeout": 0.3}),
    ("releasing", {"release_speed": 0.005, "release_timeout": 0.3}),
])
def test_each_timeout_fails_the_reset_with_its_reason(winch, phase, overrides):
    seq = ResetSequence(winch, fast_config(**overrides), log=lambda _: None)
    seq.start(time.monotonic())
    assert run(seq) is Phase.FAULT
    assert seq.result == (False, f"reset failed in {phase}: {phase} timed out after 0.3 s")
    assert phases(seq)[-2] == phase


def test_estop_mid_lift_stops_the_winch(winch, winch_bus):
    seq = ResetSequence(winch, fast_config(lift_speed=0.02), log=lambda _: None)
    seq.start(time.monotonic())
    run(seq, until=lambda s: s.winch.read().wound > 0.005)
    seq.abort("e-stop", time.monotonic())
    assert seq.phase is Phase.FAULT and seq.result == (False, "reset failed in lifting: e-stop")
    assert not winch_bus.servo(WINCH_ID).torque_on
    assert seq.step(time.monotonic()) is Phase.FAULT  # nothing moves after the abort


def test_a_second_request_during_a_reset_is_refused(winch):
    seq = ResetSequence(winch, fast_config(), log=lambda _: None)
    assert seq.start(time.monotonic())[0]
    ok, message = seq.start(time.monotonic())
    assert not ok and "already running (lifting)" in message
    assert run(seq) is Phase.IDLE


def test_a_servo_fault_fails_the_reset_and_says_why(winch, winch_bus):
    seq = ResetSequence(winch, fast_config(lift_speed=0.02), log=lambda _: None)
    seq.start(time.monotonic())
    run(seq, until=lambda s: s.winch.read().wound > 0.003)
    winch_bus.latch_error(WINCH_ID, ct.HW_OVERLOAD)
    assert run(seq) is Phase.FAULT
    assert "overload" in seq.result[1]


def test_a_late_step_does_not_jump_the_set_point_into_a_false_stall(winch, winch_bus):
    seq = ResetSequence(winch, fast_config(), log=lambda _: None)
    began = time.monotonic()
    seq.start(began)
    seq.step(began + 0.01)
    seq.step(began + 2.0)  # the control loop stalled for 2 s (0.1 m of ramp at 0.05 m/s)
    goal = winch_bus.register(WINCH_ID, ct.GOAL_POSITION)
    assert goal <= winch.to_counts(0.0056)  # 0.01 s + 0.1 s at 0.05 m/s, not 0.03 m

    def finished():  # carry on in the clock of the stalled step
        seq.step(time.monotonic() + 2.0)
        return not seq.running
    wait_until(finished, 30, 0.01, "the reset to end")
    assert seq.phase is Phase.IDLE, seq.result


def test_a_winch_missing_at_start_up_is_set_up_by_the_next_reset(winch_bus):
    winch_bus.servo(WINCH_ID).faults.vanished = True
    with DynamixelBus(winch_bus.path, latency_ms=LATENCY_MS) as bus:
        winch = DynamixelWinch(bus, WinchConfig(servo_id=WINCH_ID))
        assert winch.setup().kind is FaultKind.TIMEOUT
        seq = ResetSequence(winch, fast_config(), log=lambda _: None)
        ok, message = seq.start(time.monotonic())
        assert not ok and "timeout" in message
        winch_bus.servo(WINCH_ID).faults.vanished = False
        assert seq.start(time.monotonic()) == (True, "reset started")
        assert run(seq) is Phase.IDLE, seq.result
