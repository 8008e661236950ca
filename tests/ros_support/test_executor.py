"""PoolExecutor over real DDS: every message delivered once, inline groups on the spinning
thread, a blocked pool callback does not stop the others, a callback's error ends the spin.
`single_threaded`: the EventsExecutor unless asked otherwise, each choice delivering every
message once and ending its spin on a callback's error."""

import sys
import threading

import pytest
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Int32

from ros_support.executor import EXECUTOR_VARIABLE, PoolExecutor, single_threaded
from tests.ros_helpers import wait_until


@pytest.fixture
def node(ros_domain_id):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = rclpy.create_node("executor_test", context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def _spin(executor, stop: threading.Event, errors: list) -> threading.Thread:
    def loop() -> None:
        try:
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.05)
        except Exception as err:  # what a callback raised
            errors.append(err)
    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return thread


def test_inline_and_pool_callbacks_each_get_every_message_once(node):
    inline_group = MutuallyExclusiveCallbackGroup()
    executor = PoolExecutor(num_threads=2, inline=[inline_group], context=node.context)
    executor.add_node(node)
    inline, pooled, release = [], [], threading.Event()
    node.create_subscription(Int32, "/inline", lambda m: inline.append(
        (m.data, threading.get_ident())), 1000, callback_group=inline_group)
    blocker_started = threading.Event()

    def blocking(msg: Int32) -> None:  # holds one pool thread until released, like /mopac/save
        blocker_started.set()
        release.wait(30.0)

    node.create_subscription(Int32, "/block", blocking, 10,
                             callback_group=MutuallyExclusiveCallbackGroup())
    node.create_subscription(Int32, "/pooled", lambda m: pooled.append(
        (m.data, threading.get_ident())), 1000, callback_group=MutuallyExclusiveCallbackGroup())
    stop, errors = threading.Event(), []
    spinner = _spin(executor, stop, errors)
    try:
        pubs = {}
        for topic in ("/inline", "/pooled", "/block"):
            pubs[topic] = node.create_publisher(Int32, topic, 1000)
        wait_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 30.0,
                   what="subscriptions matched")
        pubs["/block"].publish(Int32(data=0))
        wait_until(blocker_started.is_set, 30.0, what="the blocking callback")
        for i in range(200):
            pubs["/inline"].publish(Int32(data=i))
            pubs["/pooled"].publish(Int32(data=i))
        wait_until(lambda: len(inline) == 200 and len(pooled) == 200, 30.0,
                   what="200 messages on each topic while a pool thread is blocked")
    finally:
        release.set()
        stop.set()
        spinner.join(10.0)
        executor.shutdown()
    assert sorted(d for d, _ in inline) == list(range(200))  # each exactly once
    assert sorted(d for d, _ in pooled) == list(range(200))
    assert {t for _, t in inline} == {spinner.ident}  # inline: on the spinning thread
    assert spinner.ident not in {t for _, t in pooled}  # the others: on pool threads
    assert not errors


@pytest.mark.parametrize("inline", [True, False])
def test_a_callback_error_ends_the_spin(node, inline):
    group = MutuallyExclusiveCallbackGroup()
    executor = PoolExecutor(num_threads=2, inline=[group] if inline else [],
                            context=node.context)
    executor.add_node(node)

    def fail(msg: Int32) -> None:
        raise RuntimeError(f"bad message {msg.data}")

    node.create_subscription(Int32, "/fail", fail, 10, callback_group=group)
    stop, errors = threading.Event(), []
    spinner = _spin(executor, stop, errors)
    try:
        pub = node.create_publisher(Int32, "/fail", 10)
        wait_until(lambda: pub.get_subscription_count() > 0, 30.0, what="subscription")
        pub.publish(Int32(data=7))
        wait_until(lambda: not spinner.is_alive(), 30.0, what="the spin to end")
    finally:
        stop.set()
        executor.shutdown()
    assert len(errors) == 1 and "bad message 7" in str(errors[0])


def test_single_threaded_is_the_events_executor_unless_asked_otherwise(node, monkeypatch):
    monkeypatch.delenv(EXECUTOR_VARIABLE, raising=False)
    chosen = [single_threaded(node.context), single_threaded(node.context, events=False)]
    monkeypatch.setenv(EXECUTOR_VARIABLE, "single")
    chosen.append(single_threaded(node.context))
    for executor in chosen:
        executor.shutdown()
    assert [type(e).__name__ for e in chosen] == ["EventsExecutor", "SingleThreadedExecutor",
                                                  "SingleThreadedExecutor"]
    monkeypatch.setenv(EXECUTOR_VARIABLE, "event")
    with pytest.raises(ValueError, match="MOPAC_ROS_EXECUTOR must be events or single, not "
                                         "'event'"):
        single_threaded(node.context)


def test_an_rclpy_without_the_events_executor_is_refused(node, monkeypatch):
    monkeypatch.delenv(EXECUTOR_VARIABLE, raising=False)
    monkeypatch.setitem(sys.modules, "rclpy.experimental", None)  # as before rclpy 7.1.4
    with pytest.raises(ValueError, match=r"rclpy 7\.1\.4 or newer.*MOPAC_ROS_EXECUTOR=single"):
        single_threaded(node.context)
    monkeypatch.setenv(EXECUTOR_VARIABLE, "single")
    executor = single_threaded(node.context)
    executor.shutdown()
    assert isinstance(executor, SingleThreadedExecutor)


@pytest.mark.parametrize("events", [True, False])
def test_single_threaded_delivers_every_message_once_and_ends_on_an_error(node, events):
    executor = single_threaded(node.context, events=events)
    executor.add_node(node)
    received = []

    def on_message(msg: Int32) -> None:
        if msg.data < 0:
            raise RuntimeError(f"bad message {msg.data}")
        received.append((msg.data, threading.get_ident()))

    node.create_subscription(Int32, "/data", on_message, 1000)
    stop, errors = threading.Event(), []
    spinner = _spin(executor, stop, errors)
    try:
        pub = node.create_publisher(Int32, "/data", 1000)
        wait_until(lambda: pub.get_subscription_count() > 0, 30.0, what="subscription")
        for i in range(200):
            pub.publish(Int32(data=i))
        wait_until(lambda: len(received) == 200, 30.0, what="200 messages")
        pub.publish(Int32(data=-1))
        wait_until(lambda: not spinner.is_alive(), 30.0, what="the spin to end")
    finally:
        stop.set()
        executor.shutdown()
    assert sorted(d for d, _ in received) == list(range(200))  # each exactly once
    assert {t for _, t in received} == {spinner.ident}
    assert len(errors) == 1 and "bad message -1" in str(errors[0])
