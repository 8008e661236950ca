"""Bus cycle benchmark: sync read of 4 servos + sync write, on the emulated XM430 bus.

Prints, for the emulator in its own process (standing in for the servos) and in a thread of the
driver's process (`port:=emulated`):
  - free-running cycles per second and CPU time per cycle of the driver process;
  - a 100 Hz paced run of the full `HandController.cycle` (what the node's timer calls): the
    rate achieved, cycle latency percentiles and the driver process's CPU as % of one core;
and then the whole hand_driver node process at rate:=100 (joint state rate received over DDS
and the node's CPU). Uses ROS_DOMAIN_ID from the environment (default 10), loopback only.

    .venv/bin/python bench/bench_dynamixel_bus.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

from proc_stats import cpu_seconds  # bench/, this script's folder

from openhand_driver.bus import DynamixelBus, Reading
from openhand_driver.emulated_bus import EmulatedBus
from openhand_driver.hand_controller import HandConfig, HandController
from openhand_driver.motors import JOINT_NAMES, default_hand

IDS = [13, 12, 11, 10]


@contextmanager
def emulator_process() -> Iterator[str]:
    proc = subprocess.Popen([sys.executable, "-m", "openhand_driver.emulated_bus", "--ids",
                             *map(str, IDS)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        yield proc.stdout.readline().strip()
    finally:
        proc.terminate()
        proc.wait(10)


@contextmanager
def emulator_thread() -> Iterator[str]:
    with EmulatedBus(IDS) as bus:
        yield bus.path


def free_running(bus: DynamixelBus, seconds: float) -> tuple[float, float, int]:
    """(cycles/s, CPU ms per cycle, cycles with a servo not read) of back-to-back sync read +
    sync write."""
    goals = {sid: 2048 for sid in IDS}
    n, faulted, wall0, cpu0 = 0, 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        states = bus.read_states(IDS)
        faulted += any(not isinstance(s, Reading) for s in states.values())
        bus.write_goals(goals)
        n += 1
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return n / wall, 1e3 * cpu / n, faulted


def paced(bus: DynamixelBus, seconds: float, rate: float = 100.0) -> dict[str, float]:
    """The full controller cycle at `rate` Hz with a moving command."""
    hand = HandController(bus, default_hand(), HandConfig(command_timeout=60.0),
                          log=lambda _: None)
    if hand.setup():
        raise RuntimeError("set-up failed")
    hand.enable(True, time.monotonic())
    period = 1.0 / rate
    latencies, faulted = [], 0
    start = time.perf_counter()
    cpu0 = time.process_time()
    next_tick = start
    while next_tick - start < seconds:
        now = time.perf_counter()
        if now < next_tick:
            time.sleep(next_tick - now)
        t0 = time.perf_counter()
        phase = 0.5 * ((t0 - start) % 2.0 > 1.0)  # a 0.5 rad step every second
        hand.command(list(JOINT_NAMES), [phase - 0.25, 2.0, 0.5 + phase, 1.5], time.monotonic())
        faulted += len(hand.cycle(time.monotonic()).names) < len(IDS)
        latencies.append(time.perf_counter() - t0)
        next_tick += period
        if time.perf_counter() > next_tick + period:  # fell behind: skip, as a ROS timer does
            next_tick = time.perf_counter()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
    hand.enable(False, time.monotonic())
    lat = sorted(latencies)
    return {"rate_hz": len(lat) / wall, "cpu_pct_one_core": 100.0 * cpu / wall,
            "cycle_ms_median": 1e3 * statistics.median(lat),
            "cycle_ms_p99": 1e3 * lat[int(0.99 * (len(lat) - 1))],
            "cycle_ms_max": 1e3 * lat[-1], "cycles": len(lat), "faulted": faulted}


def node_process(seconds: float) -> dict[str, float]:
    """The hand_driver node at 100 Hz on a pty of this process's emulator: its own cycle rate
    (the `cycles` count in its /diagnostics over their stamps), the rate its /hand/joint_states
    arrive here at, the longest gap between their stamps, the node process's CPU (from /proc),
    and the e-stop latency: /estop published here until every emulated servo's torque is off."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool
    from std_srvs.srv import SetBool

    from ros_support.topics import LATCHED_QOS

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "10"))
    with EmulatedBus(IDS) as emulator:
        proc = subprocess.Popen([sys.executable, "-m", "openhand_driver.hand_driver",
                                 "--ros-args", "-p", f"port:={emulator.path}", "-p",
                                 "rate:=100.0"], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node("bench_probe", context=context)
        stamps: list[float] = []
        sent: list[float] = []

        def received(msg: JointState) -> None:
            stamps.append(time.perf_counter())
            sent.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)

        node.create_subscription(JointState, "/hand/joint_states", received,
                                 qos_profile_sensor_data)
        counts: list[tuple[float, int]] = []  # (stamp s, cycles) from /diagnostics

        def diagnosed(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if status.name == "hand_driver":
                    cycles = next(int(kv.value) for kv in status.values if kv.key == "cycles")
                    counts.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                                   cycles))

        node.create_subscription(DiagnosticArray, "/diagnostics", diagnosed, 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            deadline = time.perf_counter() + 60
            while len(stamps) < 50 and time.perf_counter() < deadline:
                executor.spin_once(timeout_sec=0.1)
            first, first_count, cpu0 = len(stamps), len(counts), cpu_seconds(proc.pid)
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                executor.spin_once(timeout_sec=0.1)
            wall, cpu = time.perf_counter() - t0, cpu_seconds(proc.pid) - cpu0
            estop = node.create_publisher(Bool, "/estop", LATCHED_QOS)
            enable = node.create_client(SetBool, "/hand/enable")
            while not (estop.get_subscription_count() and enable.service_is_ready()):
                executor.spin_once(timeout_sec=0.1)
            latencies = []
            for _ in range(5):
                estop.publish(Bool(data=True))
                began = time.perf_counter()
                while any(s.torque_on for s in emulator.servos.values()):
                    time.sleep(0.0002)
                latencies.append(time.perf_counter() - began)
                estop.publish(Bool(data=False))
                executor.spin_once(timeout_sec=0.2)  # let the release arrive before enabling
                future = enable.call_async(SetBool.Request(data=True))
                executor.spin_until_future_complete(future, timeout_sec=30)
                if not (future.done() and future.result().success):
                    raise RuntimeError("/hand/enable after the e-stop failed")
        finally:
            proc.terminate()
            proc.wait(20)
            executor.shutdown()
            node.destroy_node()
            context.try_shutdown()
    (t0, n0), (t1, n1) = counts[first_count], counts[-1]
    return {"cycle_hz": (n1 - n0) / (t1 - t0), "rate_hz": (len(stamps) - first) / wall,
            "max_gap_ms": 1e3 * max(b - a for a, b in itertools.pairwise(sent[first:])),
            "cpu_pct_one_core": 100.0 * cpu / wall,
            "estop_ms_median": 1e3 * statistics.median(latencies),
            "estop_ms_max": 1e3 * max(latencies)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per measurement")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores, python {sys.version.split()[0]}, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name, emulator in (("emulator in its own process", emulator_process),
                           ("emulator in a thread (port:=emulated)", emulator_thread)):
        with emulator() as path, DynamixelBus(path) as bus:
            hand = HandController(bus, default_hand(), log=lambda _: None)
            if hand.setup():  # return delay 0, as the driver sets it
                raise RuntimeError("set-up failed")
            rate, cpu_ms, faulted = free_running(bus, args.seconds)
            result = paced(bus, args.seconds)
        print(f"{name}:")
        print(f"  free-running sync read(4) + sync write: {rate:7.1f} cycles/s, "
              f"{cpu_ms:.2f} ms CPU/cycle, {faulted} cycles with a servo not read")
        print(f"  HandController at 100 Hz: {result['rate_hz']:.1f} Hz achieved, "
              f"CPU {result['cpu_pct_one_core']:.1f} % of one core, cycle median "
              f"{result['cycle_ms_median']:.2f} ms, p99 {result['cycle_ms_p99']:.2f} ms, "
              f"max {result['cycle_ms_max']:.1f} ms; {result['faulted']} of "
              f"{result['cycles']} cycles with a servo not read")
    result = node_process(2 * args.seconds)
    print(f"hand_driver node process at rate:=100 (emulator in the benchmark's process): "
          f"{result['cycle_hz']:.1f} cycles/s (its /diagnostics), /hand/joint_states received "
          f"at {result['rate_hz']:.1f} Hz (longest gap between stamps "
          f"{result['max_gap_ms']:.0f} ms), node CPU {result['cpu_pct_one_core']:.1f} % of "
          f"one core; /estop to torque off: median {result['estop_ms_median']:.1f} ms, "
          f"max {result['estop_ms_max']:.1f} ms of 5")


if __name__ == "__main__":
    main()
