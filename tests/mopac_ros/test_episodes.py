"""`OperatorGate`: which e-stop and torque states let the env node run episodes."""

from __future__ import annotations

from mopac_ros.env.episodes import OperatorGate


def test_closed_until_the_hand_reports_torque_on():
    gate = OperatorGate()
    assert gate.hold() == "no torque state" and not gate.needs_operator()
    gate.set_torque(True)
    assert gate.hold() == "" and gate.interruption(gate.losses) == ""


def test_releasing_the_estop_leaves_the_gate_closed_until_torque_is_on_again():
    gate = OperatorGate()
    gate.set_torque(True)
    start = gate.losses
    gate.set_estop(True)
    assert gate.hold() == "e-stop" and gate.needs_operator()
    gate.set_torque(False)  # the hand's own report of the e-stop
    gate.set_estop(False)
    assert gate.hold() == "torque off" and gate.needs_operator()
    gate.set_torque(True)  # the operator's /hand/enable
    assert gate.hold() == ""
    # an episode that began before the e-stop must not go on, though the gate is open again
    assert gate.interruption(start) == "torque lost"
    assert gate.interruption(gate.losses) == ""


def test_a_torque_report_overtaken_by_the_estop_cannot_carry_an_episode_on():
    gate = OperatorGate()
    gate.set_torque(True)
    gate.set_estop(True)
    gate.set_torque(True)  # sent before the e-stop, arriving after it
    gate.set_estop(False)
    start = gate.losses
    gate.set_torque(False)  # the hand's report of the e-stop comes after all
    assert gate.hold() == "torque off" and gate.interruption(start) == "torque off"


def test_an_estop_published_before_the_hand_came_up_closes_the_gate():
    gate = OperatorGate()
    gate.set_estop(True)
    gate.set_estop(False)
    assert gate.hold() == "torque off"


def test_a_torque_loss_counts_once_and_a_repeated_state_not_at_all():
    gate = OperatorGate()
    gate.set_torque(False)  # the hand starts off: nothing lost
    assert gate.losses == 0 and gate.hold() == "torque off"
    gate.set_torque(True)
    gate.set_torque(True)
    gate.set_torque(False)
    gate.set_torque(False)
    assert gate.losses == 1
    gate.set_estop(True)
    gate.set_estop(True)  # a re-published e-stop
    assert gate.losses == 2
