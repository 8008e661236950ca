"""Settings and probes the tests of openhand_driver and reset_crane share for the emulated bus."""

from __future__ import annotations

import bisect
import statistics
import time

from openhand_driver import protocol as pr
from openhand_driver.emulated_bus import EmulatedBus

# ms; the emulator thread shares a loaded 2-core machine, so replies get a wider margin than
# the 16 ms dynamixel-sdk assumes (a hardware latency timer has nothing to do with it here).
LATENCY_MS = 40.0


def record_sync_reads(bus: EmulatedBus) -> list[float]:
    """From now on, the wall-clock time (s, time.time(): the nodes' ROS clock) at which `bus`
    gets each SYNC_READ, appended to the returned list."""
    arrivals: list[float] = []
    handle = bus.handle

    def handle_and_record(packet: pr.Packet) -> list[tuple[int, bytes]]:
        if packet.instruction == pr.SYNC_READ:
            arrivals.append(time.time())
        return handle(packet)

    bus.handle = handle_and_record
    return arrivals


def median_lag_to_next_read(stamps: list[float], reads: list[float]) -> float:
    """Median over `stamps` (s) of the time until the next SYNC_READ reached the bus: a reading
    stamped when it is asked for comes just before its read, one stamped when it is answered
    a cycle's remainder before the next read."""
    lags = [reads[i] - s for s in stamps if (i := bisect.bisect_left(reads, s)) < len(reads)]
    return statistics.median(lags)
