"""`EpisodeLoop` without ROS: a world whose clock moves only when the loop waits, a valve turning
at a constant speed, and a learner that is a function of the observation. What it publishes:
transitions (valid or not), episode summaries, motor goals; when it holds: stale sensors, an
e-stop or torque loss, an epoch end before the learner has caught up."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable

import numpy as np
import pytest

from mopac_ros.env.episode_loop import EpisodeLoop
from mopac_ros.env.episodes import EnvConfig, EpisodeRecord, LearnerProgress
from mopac_ros.tasks import SensorReading

DT = 0.2
VALVE_SPEED = 0.5  # rad/s: a step turns the valve DT * VALVE_SPEED
GOOD = np.array([0.5, -0.5, 2.0, -3.0])  # the last two out of range


class Log:
    """rclpy's logger as the loop calls it: (severity, message) in order."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str, **_) -> None:
        self.lines.append(("info", message))

    def warning(self, message: str, **_) -> None:
        self.lines.append(("warning", message))

    def error(self, message: str, **_) -> None:
        self.lines.append(("error", message))


class World:
    """The loop's ports: the clock (s) advances in `wait_clock` and, for a missed action, to
    the action deadline; `policy(observation)` answers (None: no action in time); `on_idle`
    holds what happens during the loop's next holds, one per poll."""

    def __init__(self, policy: Callable[[dict], np.ndarray | None] = lambda obs: GOOD):
        self.policy = policy
        self.time = 0.0
        self.stale_reason = ""
        self.valve_offset = 0.0  # rad added to the valve reading
        self.valve_speed = VALVE_SPEED  # rad/s
        self.connected = True
        self.reset_failure = ""
        self.on_idle: list[Callable[[], object]] = []
        self.idles = 0
        self.commands: list[np.ndarray] = []
        self.observations: list[dict] = []
        self.transitions: list[dict] = []
        self.episodes: list[EpisodeRecord] = []

    def running(self) -> bool:
        return True

    def idle(self) -> None:
        self.idles += 1
        assert self.idles < 1000, "the loop holds for good"
        if self.on_idle:
            self.on_idle.pop(0)()
        else:
            time.sleep(0.005)

    def now(self) -> float:
        return self.time

    def wait_clock(self, start: float, duration: float) -> None:
        self.time = max(self.time, start + duration)

    def stale(self) -> str:
        return self.stale_reason

    def reading(self) -> SensorReading:
        return SensorReading(time=self.time, motor_position=self.commands[-1].copy(),
                             motor_velocity=np.zeros(4), motor_effort=np.zeros(4),
                             valve_angle=self.valve_speed * self.time + self.valve_offset,
                             valve_velocity=self.valve_speed)

    def learner_connected(self) -> bool:
        return self.connected

    def command(self, goals: np.ndarray) -> None:
        self.commands.append(np.array(goals))

    def act(self, observation: dict, deadline: float) -> np.ndarray | None:
        self.observations.append(observation)
        action = self.policy(observation)
        if action is None:
            self.time = max(self.time, deadline)
        return action

    def publish_transition(self, transition: dict) -> None:
        self.transitions.append(transition)

    def publish_episode(self, record: EpisodeRecord) -> None:
        self.episodes.append(record)

    def reset_object(self) -> str:
        return self.reset_failure

    def ended(self) -> list[tuple[int, bool, int, str]]:
        """(episode, evaluation, steps, end reason) of every episode so far."""
        return [(r.episode, r.evaluation, r.steps, r.end_reason) for r in self.episodes]


def make_loop(world: World, **cfg) -> EpisodeLoop:
    """A valve loop of 1 episode of 4 steps, the hand's torque on."""
    defaults = {"dt": DT, "episode_steps": 4, "episodes": 1, "episodes_per_epoch": 2,
                "eval_episodes": 1, "home_time": 1.0, "wait_for_training": False}
    loop = EpisodeLoop(EnvConfig(**{**defaults, **cfg}), world, Log())
    loop.gate.set_torque(True)
    return loop


def test_transitions_chain_the_steps_and_hold_the_executed_action():
    world = World()
    loop = make_loop(world)
    loop.run()
    rows = world.transitions
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3]
    assert [o["step"] for o in world.observations] == [0, 1, 2, 3]
    for obs, row in zip(world.observations, rows, strict=True):
        np.testing.assert_array_equal(obs["obs"], row["obs"])
        assert obs["episode"] == row["episode"] == 0 and obs["evaluation"] == 0.0
    for row, following in itertools.pairwise(rows):
        np.testing.assert_array_equal(row["next_obs"], following["obs"])
    executed = np.clip(GOOD, -1, 1)
    for row in rows:
        np.testing.assert_array_equal(row["action"], executed)
        assert row["reward"] == pytest.approx(DT * VALVE_SPEED)
        assert (row["valid"], row["terminated"], row["evaluation"]) == (1.0, 0.0, 0.0)
    assert [r["truncated"] for r in rows] == [0.0, 0.0, 0.0, 1.0]
    # the valve features of the last observation: sin, cos of 5 x angle, speed
    angle = VALVE_SPEED * world.time
    np.testing.assert_allclose(rows[-1]["next_obs"][-3:],
                               [math.sin(5 * angle), math.cos(5 * angle), VALVE_SPEED])
    # home pose, the goals of each step, and the last goals held at the end
    goals = loop.action_map.goals(executed)
    np.testing.assert_array_equal(np.array(world.commands),
                                  [np.zeros(4), goals, goals, goals, goals, goals])
    assert world.time == pytest.approx(1.0 + 4 * DT)  # home_time, then dt per step
    assert world.ended() == [(0, False, 4, "time limit")]
    assert world.episodes[0].episode_return == pytest.approx(4 * DT * VALVE_SPEED)
    assert loop.action_map.clipped == 4
    assert loop.counts == {"missed_actions": 0, "episodes": 1, "interrupted_episodes": 0,
                           "transitions": 4}
    assert loop.learner.sent == 4 and loop.last_reason == "time limit"


def test_a_step_without_an_action_holds_the_goals_and_is_marked_invalid():
    world = World(lambda obs: GOOD if obs["step"] % 2 == 0 else None)
    loop = make_loop(world)
    loop.run()
    rows = world.transitions
    assert [r["valid"] for r in rows] == [1.0, 0.0, 1.0, 0.0]
    assert all(np.all(r["action"] == 0.0) for r in rows[1::2])
    goals = loop.action_map.goals(np.clip(GOOD, -1, 1))
    np.testing.assert_array_equal(world.commands[1:], [goals] * 5)  # held through missed steps
    assert all(r["reward"] == pytest.approx(DT * VALVE_SPEED) for r in rows)  # still dt apart
    assert world.episodes[0].missed_actions == 2 and loop.counts["missed_actions"] == 2
    assert loop.learner.sent == 2  # only valid steps count for training


def test_stale_sensors_end_the_episode_without_that_step_and_the_next_waits_for_fresh_ones():
    world = World()

    def policy(obs: dict) -> np.ndarray:
        if obs["step"] == 2:
            world.stale_reason = "joint states stopped (0.60 s old)"
            world.on_idle = [lambda: None, lambda: setattr(world, "stale_reason", "")]
        return GOOD

    world.policy = policy
    loop = make_loop(world, episodes=2)
    loop.run()
    assert world.ended() == [(0, False, 2, "joint states stopped (0.60 s old)"),
                             (1, False, 4, "time limit")]
    assert world.idles == 2  # the second episode waited for fresh readings
    # step 2 was asked for but never became a transition; the ids go on
    assert [(int(r["episode"]), int(r["step"])) for r in world.transitions] == [
        (0, 0), (0, 1), (1, 3), (1, 4), (1, 5), (1, 6)]
    assert loop.counts["interrupted_episodes"] == 0


def test_a_non_finite_reading_ends_the_episode_with_its_name():
    world = World()
    world.policy = lambda obs: (setattr(world, "valve_offset", math.nan), GOOD)[1]
    make_loop(world).run()
    [(_, _, steps, reason)] = world.ended()
    assert steps == 0 and reason.startswith("sensor reading valve_angle is not finite")


def test_a_task_termination_ends_the_episode_on_a_terminal_transition():
    world = World()  # gaiting with the object never seen: dropped after drop_timeout (0.5 s)
    loop = make_loop(world, scene="gaiting", episode_steps=10)
    loop.run()
    assert world.ended() == [(0, False, 3, "drop: object not seen")]
    last = world.transitions[-1]
    assert (last["terminated"], last["truncated"], last["reward"]) == (1.0, 0.0, 0.0)


def test_evaluation_episodes_follow_every_epoch_and_are_not_counted_for_training():
    world = World()
    loop = make_loop(world, episodes=6, episodes_per_epoch=2, eval_episodes=1)
    loop.run()
    assert [e[1] for e in world.ended()] == [False, False, True, False, False, True]
    assert {(int(r["episode"]), r["evaluation"]) for r in world.transitions} == {
        (0, 0.0), (1, 0.0), (2, 1.0), (3, 0.0), (4, 0.0), (5, 1.0)}
    assert {(o["episode"], o["evaluation"]) for o in world.observations} == {
        (0, 0.0), (1, 0.0), (2, 1.0), (3, 0.0), (4, 0.0), (5, 1.0)}
    assert loop.learner.sent == 4 * 4


def test_at_an_epoch_end_the_loop_waits_until_the_learner_trained_on_every_sent_step():
    world = World()
    loop = make_loop(world, episodes=3, wait_for_training=True)
    loop.learner.report("a", 100, 0)  # heard of at 100 env steps: 8 more to train on
    seen = []

    def report(env_steps: int, pending: int) -> Callable[[], None]:
        def hold() -> None:
            seen.append(len(world.episodes))
            loop.learner.report("a", env_steps, pending)
        return hold

    world.on_idle = [report(107, 0), report(108, 1), report(108, 0)]
    loop.run()
    assert seen == [2, 2, 2] and world.idles == 3  # held before the evaluation episode
    assert world.ended()[2][:2] == (2, True)
    assert ("info", "epoch done: waiting for the learner to train on 8 steps") in loop.log.lines


def test_a_learner_that_never_catches_up_is_given_up_after_training_timeout():
    world = World()
    loop = make_loop(world, episodes=3, wait_for_training=True, training_timeout=0.05)
    loop.run()
    assert [e[:2] for e in world.ended()] == [(0, False), (1, False), (2, True)]
    assert ("warning", "learner not caught up after 0 s (None); going on") in loop.log.lines


def test_a_restarted_learner_is_waited_for_from_where_it_started():
    progress = LearnerProgress()
    assert not progress.report("a", 0, 0) and progress.caught_up()
    progress.sent = 30
    assert progress.report("a", 20, 0) is False and not progress.caught_up()
    assert progress.report("b", 12, 0) is True  # lost what came after its checkpoint
    assert progress.caught_up() and progress.sent == 0
    progress.sent = 5
    progress.report("b", 17, 0)
    assert progress.caught_up()


def test_the_loop_starts_once_sensors_are_fresh_and_a_learner_listens():
    world = World()
    world.stale_reason, world.connected = "no joint states yet", False
    world.on_idle = [lambda: setattr(world, "stale_reason", ""), lambda: None,
                     lambda: setattr(world, "connected", True)]
    loop = make_loop(world)
    loop.run()
    assert world.idles == 3 and world.ended() == [(0, False, 4, "time limit")]
    assert [m for _, m in loop.log.lines if "waiting for a learner" in m] == [
        "waiting for a learner and 1 subscriber(s) of /mopac/transition"]


def test_an_estop_interrupts_the_episode_and_its_place_runs_again_once_the_operator_enables():
    world = World()
    loop = make_loop(world, episodes=2, episodes_per_epoch=1, eval_episodes=1)

    def policy(obs: dict) -> np.ndarray:
        if obs["step"] == 2:
            loop.gate.set_estop(True)
            world.on_idle = [lambda: loop.gate.set_estop(False),  # the hand stays off
                             lambda: None, lambda: loop.gate.set_torque(True)]  # enabled
        return GOOD

    world.policy = policy
    loop.run()
    assert world.ended() == [(0, False, 2, "interrupted: e-stop"), (1, False, 4, "time limit"),
                             (2, True, 4, "time limit")]
    assert [int(r["step"]) for r in world.transitions if r["episode"] == 0] == [0, 1]
    # no goal after the e-stop until the next episode's home pose
    np.testing.assert_array_equal(world.commands[4], np.zeros(4))
    assert len(world.commands) == 1 + 3 + 2 * 6
    assert loop.counts["interrupted_episodes"] == 1
    assert [line for line in loop.log.lines if "operator" in line[1] or "enabled" in line[1]] == [
        ("warning", "waiting for the operator: e-stop (release /estop, then python -m bringup "
                    "enable)"),
        ("warning", "waiting for the operator: torque off (python -m bringup enable)"),
        ("info", "hand enabled: episodes go on from the home pose")]


def test_a_torque_blip_during_a_step_interrupts_the_episode_though_the_gate_is_open_again():
    world = World()
    loop = make_loop(world, episodes=1)

    def policy(obs: dict) -> np.ndarray:
        if obs["step"] == 1:
            loop.gate.set_torque(False)
            loop.gate.set_torque(True)
        return GOOD

    world.policy = policy
    loop.run()
    assert world.ended() == [(0, False, 1, "interrupted: torque lost"),
                             (1, False, 4, "time limit")]
    assert world.idles == 0


def test_a_failed_reset_ends_the_episode_before_any_step():
    world = World()
    world.reset_failure = "reset failed: timeout"
    loop = make_loop(world, reset_object=True)
    loop.run()
    assert world.ended() == [(0, False, 0, "reset failed: timeout")]
    assert world.observations == [] and len(world.commands) == 2  # home, held
    assert loop.log.lines[-1][0] == "warning"


def test_a_reset_refused_for_an_estop_counts_as_an_interruption():
    world = World()
    loop = make_loop(world, reset_object=True)

    def refused() -> str:
        if world.episodes:
            return ""
        loop.gate.set_estop(True)
        world.on_idle = [lambda: loop.gate.set_estop(False), lambda: loop.gate.set_torque(True)]
        return "reset failed: e-stop"

    world.reset_object = refused
    loop.run()
    assert world.ended() == [(0, False, 0, "interrupted: e-stop (reset failed: e-stop)"),
                             (1, False, 4, "time limit")]


def test_a_valve_that_stops_turning_while_the_hand_moves_is_reported_once_until_it_turns_again():
    """Episodes of 4 steps whose actions swing the goals end to end (23.4 rad of goal travel
    after the first step's move from home): three in a row with the valve still give one
    warning, kept as the diagnostics' message; the valve turning again in the fifth clears it.
    A hand that stands still never counts, however still the valve is."""
    swing = np.array([1.0, 1.0, 1.0, 1.0])

    def policy(obs: dict) -> np.ndarray:
        if obs["episode"] == 4 and world.valve_speed == 0.0:  # it turns from here on
            world.valve_speed, world.valve_offset = VALVE_SPEED, -VALVE_SPEED * world.time
        return swing if obs["step"] % 2 == 0 else -swing

    world = World(policy)
    world.valve_speed = 0.0
    loop = make_loop(world, episodes=5, eval_episodes=0)
    stall_messages = []
    loop.finish_episode = lambda record, finish=loop.finish_episode: (
        finish(record), stall_messages.append(loop.stall_message))
    loop.run()
    warnings = [m for level, m in loop.log.lines if level == "warning"]
    assert len(warnings) == 1 and warnings[0].startswith("valve stalled: 3 episodes in a row")
    assert stall_messages == ["", "", warnings[0], warnings[0], ""]
    # three end-to-end swings (twist 1.2, spools 3 x 2.2) after the move from home
    assert world.episodes[0].goal_travel == pytest.approx(3 * 7.8)
    assert [r.reward_travel for r in world.episodes[:4]] == [0.0] * 4
    assert loop.stalled_episodes == 0
    assert loop.log.lines[-1] == ("info", "the valve turns again (0.40 rad in episode 4)")

    still = World(lambda obs: GOOD)  # to one pose from home, then held: no goal travel
    still.valve_speed = 0.0
    loop = make_loop(still, episodes=4, eval_episodes=0)
    loop.run()
    assert loop.stalled_episodes == 0 and not [m for lv, m in loop.log.lines if lv == "warning"]
