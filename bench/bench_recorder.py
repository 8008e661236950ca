"""Speed of MCAP recording and reading: the writer alone, the recorder node over DDS at the sim
profile's rates (loss counted), and offline loading of transitions.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=130 MUJOCO_GL=egl \
        .venv/bin/python bench/bench_recorder.py [--seconds 20] [--skip-dds | --sim]

Results go to docs/benchmarks/recorder.md by hand (command, machine, figures).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from proc_stats import cpu_seconds  # bench/, this script's folder
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image, JointState

from mopac_ros.offline import read_transitions
from mopac_ros.recorder.mcap_reader import RunReader
from mopac_ros.recorder.mcap_writer import RunWriter, Topic, WriterConfig
from mopac_ros.recorder.qos import QosProfile
from tests.mopac_ros.recorder_publisher import transition
from tests.mopac_ros.synthetic_runs import write_synthetic_run
from tests.ros_helpers import NodeProcess, RosProbe, wait_until

PUBLISHER = str(Path(__file__).resolve().parents[1] / "tests/mopac_ros/recorder_publisher.py")


def writer_throughput(root: Path, compression: str, seconds_of_data: int = 10) -> dict:
    """Write `seconds_of_data` of sim-profile traffic (100 Hz joint states and transitions,
    30 Hz 320x240 rgb8 frames of a smooth synthetic image) as fast as possible."""
    js = serialize_message(JointState(name=["twist", "pair", "finger", "thumb"],
                                      position=[0.1] * 4, velocity=[0.0] * 4, effort=[0.0] * 4))
    tr = serialize_message(transition(1))
    y, x = np.mgrid[0:240, 0:320]
    frame = np.stack([x % 256, y % 256, (x + y) % 256], -1).astype(np.uint8).tobytes()
    image = serialize_message(Image(height=240, width=320, encoding="rgb8", step=960,
                                    data=frame))
    writer = RunWriter(root / f"writer_{compression}", WriterConfig(compression=compression))
    for name, kind in [("/js", "sensor_msgs/msg/JointState"),
                       ("/tr", "std_msgs/msg/Float64MultiArray"),
                       ("/img", "sensor_msgs/msg/Image")]:
        writer.add_topic(Topic(name, kind, [QosProfile()]))
    count = size = 0
    start = time.perf_counter()
    for i in range(100 * seconds_of_data):
        t = i * 10_000_000
        for topic, data in [("/js", js), ("/tr", tr)] + ([("/img", image)] if i % 3 == 0 else []):
            writer.write(topic, data, t)
            count += 1
            size += len(data)
    writer.close()
    elapsed = time.perf_counter() - start
    on_disk = sum(p.stat().st_size for p in writer.run_dir.glob("*.mcap"))
    return {"compression": compression, "messages/s": count / elapsed,
            "MB/s": size / elapsed / 1e6, "ratio": size / on_disk,
            "realtime_x": seconds_of_data / elapsed}


def recorder_total(diagnostics: list) -> int:
    for status in diagnostics[-1].status if diagnostics else ():
        if status.name == "recorder":
            return sum(int(kv.value) for kv in status.values if kv.key.startswith("/"))
    return 0


def settled(diagnostics: list, expected: int, quiet_s: float = 3.0) -> None:
    """Wait until the recorder reports `expected` messages or its count stops growing."""
    last, since = -1, time.monotonic()
    while (total := recorder_total(diagnostics)) < expected:
        if total != last:
            last, since = total, time.monotonic()
        elif time.monotonic() - since > quiet_s:
            return
        time.sleep(0.1)


def recorder_over_dds(root: Path, domain: int, rate: float, image_every: int, seconds: float,
                      best_effort: bool) -> dict:
    """Publisher process at `rate` Hz (joint states + transitions) and rate/image_every Hz
    320x240 rgb8 images -> recorder process; count what reached the file."""
    from diagnostic_msgs.msg import DiagnosticArray

    run = root / f"dds_{int(rate)}_{image_every}_{int(best_effort)}"
    count = int(rate * seconds)
    with RosProbe(domain) as probe:
        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        recorder = NodeProcess("mopac_ros.recorder", domain, {
            "run_dir": str(run), "topics": ["/test/joint_states", "/test/transition",
                                            "/test/image"], "diagnostics_period": 0.2})
        with recorder:
            wait_until(lambda: diagnostics, 60, what="recorder up")
            cpu0 = cpu_seconds(recorder.proc.pid)
            with NodeProcess(PUBLISHER, domain, {"count": count, "rate": rate,
                                                 "image_every": image_every,
                                                 "best_effort": best_effort}) as pub:
                wait_until(lambda: "published" in pub.output(), seconds * 3 + 60,
                           what="publisher done")
                line = pub.output()
            settled(diagnostics, 2 * count + len(range(0, count, image_every)))
            cpu = cpu_seconds(recorder.proc.pid) - cpu0
            recorder.stop(signal.SIGINT)
    published_in = float(re.search(r"in ([\d.]+) s", line).group(1))
    got = Counter(m.topic for m in RunReader(run).messages())
    images = len(range(0, count, image_every))
    size = sum(len(m.data) for m in RunReader(run).messages())
    return {"rate_hz": rate, "image_hz": rate / image_every, "best_effort": best_effort,
            "published": {"joint": count, "transition": count, "image": images},
            "recorded": {"joint": got["/test/joint_states"],
                         "transition": got["/test/transition"], "image": got["/test/image"]},
            "messages/s": (2 * count + images) / published_in, "MB/s": size / published_in / 1e6,
            "recorder_cpu_%": 100 * cpu / published_in}


def sim_recording(root: Path, domain: int, seconds: float, fast: bool = False) -> dict:
    """The MuJoCo sim node (320x240 rgb8 camera at 30 Hz, 100 Hz joint states, real time)
    recorded whole. The sim stamps /clock and both joint states of a tick alike, and a camera
    image and its camera_info alike: a stamp one topic of its group lacks is a lost message.
    `fast`: no rendering, as fast as the sim goes (the CI profile)."""
    run = root / f"sim_{int(fast)}"
    params = ({"render": False, "real_time_factor": 0.0} if fast else
              {"image_width": 320, "image_height": 240, "real_time_factor": 1.0})
    with NodeProcess("mopac_ros.sim", domain, params) as sim:
        with NodeProcess("mopac_ros.recorder", domain, {"run_dir": str(run)}) as recorder:
            last = "/valve/joint_states" if fast else "/camera/image_raw"
            wait_until(lambda: f"recording {last}" in recorder.output(), 120,
                       what="recorder subscribed to the sim's topics")
            start = time.monotonic()
            cpu0 = cpu_seconds(recorder.proc.pid)
            time.sleep(seconds)  # a benchmark window, not a wait for a condition
            cpu = cpu_seconds(recorder.proc.pid) - cpu0
            elapsed = time.monotonic() - start
            recorder.stop(signal.SIGINT)
        assert sim.alive(), sim.output()
    topics = ("/clock", "/hand/joint_states", "/valve/joint_states",
              *(() if fast else ("/camera/image_raw", "/camera/camera_info")))
    stamps: dict[str, list[float]] = {t: [] for t in topics}
    size = count = 0
    for raw, msg in RunReader(run).decoded():
        count += 1
        size += len(raw.data)
        if raw.topic in stamps:
            t = msg.clock if raw.topic == "/clock" else msg.header.stamp
            stamps[raw.topic].append(t.sec + t.nanosec * 1e-9)
    out = {"fast": fast, "seconds": elapsed, "messages": count, "messages/s": count / elapsed,
           "MB/s": size / elapsed / 1e6, "recorder_cpu_%": 100 * cpu / elapsed}
    for group in (topics[:3], topics[3:]) if not fast else (topics,):
        published = set().union(*(stamps[t] for t in group))
        for topic in group:
            out[topic] = f"{len(stamps[topic])} recorded, {len(published - set(stamps[topic]))} " \
                         f"missing of {len(published)}"
    return out


def offline_loading(root: Path, steps: int = 20_000) -> dict:
    run = root / "offline"
    write_synthetic_run(run, steps)
    start = time.perf_counter()
    raw = sum(1 for _ in RunReader(run).messages())
    t_raw = time.perf_counter() - start
    start = time.perf_counter()
    n = sum(1 for _ in read_transitions([run]))
    t_seg = time.perf_counter() - start
    assert raw == n == steps
    return {"transitions": steps, "raw messages/s": raw / t_raw, "transitions/s": n / t_seg}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--skip-dds", action="store_true")
    parser.add_argument("--sim", action="store_true",
                        help="only record the MuJoCo sim node for --seconds")
    args = parser.parse_args()
    domain = int(os.environ.get("ROS_DOMAIN_ID", "130"))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if args.sim:
            for fast in (False, True):
                print("sim", sim_recording(root, domain, args.seconds, fast), flush=True)
            return
        for compression in ("zstd", "lz4", "none"):
            print("writer", writer_throughput(root, compression), flush=True)
        print("offline", offline_loading(root), flush=True)
        if not args.skip_dds:
            # sim profile: 100 Hz joint states, 30 Hz camera (sensor QoS); then 3x those rates
            # (a rendering sim at 3x real time), then small messages only at 4,000/s
            for rate, every, best_effort in [(100.0, 3, True), (100.0, 3, False),
                                             (300.0, 3, True), (300.0, 3, False),
                                             (2000.0, 10**6, True), (2000.0, 10**6, False)]:
                print("dds", recorder_over_dds(root, domain, rate, every, args.seconds,
                                               best_effort), flush=True)


if __name__ == "__main__":
    main()
