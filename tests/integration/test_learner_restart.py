"""A learner killed mid-run: the hand holds still within the action timeout, a restarted learner
resumes from its checkpoint and acts again, and the recorder's log holds every step."""

from __future__ import annotations

import signal
from collections import Counter

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from mopac_ros import segments
from tests.ros_helpers import NodeProcess, RosProbe, wait_until

SIM = {"render": False, "real_time_factor": 2.0, "joint_state_rate": 50.0}
ENV = {"use_sim_time": True, "episode_steps": 20, "episodes_per_epoch": 2, "eval_episodes": 1,
       "home_time": 0.2, "transition_subscribers": 3}
LEARNER = {"algo": "mopac", "use_sim_time": True, "plot": False,
           "overrides": ["random_steps=40", "epoch_length=40", "model_train_freq=40",
                         "updates_per_step=2", "rollout_start_states=200", "model.max_epochs=5",
                         "mpr.num_samples=10"]}


def test_killed_learner_holds_the_hand_resumes_and_loses_no_logged_step(ros_domain_id,
                                                                          tmp_path):
    run, log = tmp_path / "learner", tmp_path / "log"
    learner_params = {**LEARNER, "run_dir": str(run)}
    recorder = NodeProcess("mopac_ros.recorder", ros_domain_id, {
        "run_dir": str(log), "topics": ["/mopac/transition", "/mopac/episode"]})
    with RosProbe(ros_domain_id) as probe, recorder, \
            NodeProcess("mopac_ros.sim", ros_domain_id, SIM), \
            NodeProcess("mopac_ros.env", ros_domain_id, ENV) as env:
        commands = probe.collect("/hand/command", JointState, 100)
        transitions = probe.collect("/mopac/transition", Float64MultiArray, 100)
        learner = NodeProcess("mopac_ros.learner", ros_domain_id, learner_params)
        with learner:
            wait_until(lambda: "checkpoint" in learner.output(), 300,
                       what=f"a first checkpoint\n{learner.output()}\n{env.output()}")
            learner.stop(signal.SIGKILL)
        killed_at = len(transitions)
        wait_until(lambda: len(transitions) >= killed_at + 8, 120, what="steps without a learner")
        held = [segments.from_msg(m) for m in list(transitions)[killed_at + 2:]]
        assert held and not any(t["valid"][0] for t in held)  # marked, kept out of learning
        goals = [np.array(c.position) for c in list(commands)[-6:]]
        assert all(np.allclose(g, goals[0]) for g in goals)  # the hand holds its goals

        resumed = NodeProcess("mopac_ros.learner", ros_domain_id, learner_params)
        with resumed:
            wait_until(lambda: "resumed from" in resumed.output(), 120, what=resumed.output())
            restarted_at = len(transitions)
            wait_until(lambda: any(segments.from_msg(m)["valid"][0]
                                   for m in list(transitions)[restarted_at:]), 120,
                       what=f"valid steps after the restart\n{env.output()}")
            before = (run / "checkpoint.pt").stat().st_mtime_ns
            # the killed learner's service endpoints may not have timed out yet
            reply = probe.call(Trigger, "/mopac/save", Trigger.Request(), timeout=120,
                               resend_after=10)
            assert reply.success, reply.message
            assert (run / "checkpoint.pt").stat().st_mtime_ns > before
    # Exit order: env, sim, recorder (it drains and closes its file), then the probe.
    from rosbags.highlevel import AnyReader

    per_episode: Counter = Counter()
    lengths: dict[int, int] = {}
    with AnyReader([log]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/mopac/transition":
                per_episode[int(segments.from_msg(msg)["episode"][0])] += 1
            else:
                values = {kv.key: kv.value for kv in msg.values}
                lengths[int(values["episode"])] = int(values["length"])
    assert sum(per_episode.values()) >= len(transitions)  # all the probe got (it may miss the
    # env's very last message at shutdown; the recorder, stopped after the env, does not)
    assert {e: per_episode[e] for e in lengths} == lengths
