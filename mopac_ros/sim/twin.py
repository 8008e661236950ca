"""The hardware twin's physics side, without ROS: a `HandSim` scene behind emulated Dynamixel
buses whose registers are tied to its joints.

Three buses, as on the robot: the hand (the hand driver's default motor table, IDs 10-13), the
valve's encoder servo (ID 1) and the crane's winch (ID 20). A servo tied to a joint is a
`CoupledServo`: the calibration of the node that drives it (joint = offset + gear * direction *
(counts - zero_offset) * 2π/4096; gear 1 for the hand and valve, the spool radius in m/rad for
the winch) turns Goal Position into the joint's target and the joint back into Present Position
and Velocity; the actuator force into Present Current; Torque Enable and Current Limit bound
the actuator force; `overload_time` s at the current limit latch the Overload hardware error,
which switches torque off (the Shutdown register's rule). The control-table rules (EEPROM locks,
position limits, the Bus Watchdog, REBOOT, injected faults) stay `EmulatedServo`'s; a servo
with no joint in the scene (the winch in `valve`, the valve in `gaiting`) keeps its motor model.

    twin = Twin("gaiting").start()     # the buses serve on ptys: twin.buses["hand"].path
    twin.advance(now)                  # often: registers -> physics, step to `now`, back
    twin.close()
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mopac_ros.sim.hand_sim import SERVO_JOINTS, HandSim
from mopac_ros.tasks import MOTOR_NAMES
from openhand_driver import control_table as ct
from openhand_driver.emulated_bus import EmulatedBus
from openhand_driver.emulated_servo import EmulatedServo, ServoFaults
from openhand_driver.motors import (
    MAX_CURRENT_LIMIT,
    RAD_PER_COUNT,
    TORQUE_CONSTANT,
    Motor,
    amps_to_current_units,
    current_units_to_amps,
    default_hand,
)
from openhand_driver.valve import DEFAULT_VALVE
from reset_crane.winch import WinchConfig

BUSES = ("hand", "valve", "crane")
"""The twin's buses, named as the symlinks the twin node makes for them."""
WINCH_REST = 0.34
"""Winch joint position (m) where the winch servo starts (its rest, 0 m wound in): the tether
slack with the apple in the grasp, and a dropped apple hanging on it 0.15 m of tether
(the crane's default `palm_wound`) below its place at the palm."""
WINCH_STIFFNESS = 3000.0
"""N/m: the winch actuator's position gain in the twin (the MJCF's 300 N/m is the sim crane's);
a real XM430's position loop holds its spool to a few counts, so under the tether's load the
twin's winch, like the real one, stays within the crane's 3 mm tolerance of its goal."""
WINCH_START_COUNTS = 2048
"""Present Position of the winch servo at its rest."""
OVERLOAD_TIME = 2.0
"""s at the current limit after which a servo latches its Overload error."""
OVERLOAD_FRACTION = 0.95
"""|current| at or above this fraction of the Current Limit counts as at the limit."""
VALVE_KP = 5.0
"""N·m/rad: position gain of the valve servo with torque on (homing; no MJCF actuator)."""
VALVE_KD = 0.5
"""N·m·s/rad: its damping gain."""
GEARBOX_BREAKAWAY = 0.12
"""N·m: torque that back-drives an XM430's gearbox (the valve joint's friction loss). The
winch's gearbox holds with torque off: its actuator keeps the joint where torque went off with
at most this torque, so a hanging apple does not unwind it."""
DROP_FORCE = 20.0
"""N, downwards on the apple while an injected drop lasts."""
DROP_TIME = 0.5
"""s an injected drop pulls the apple at most..."""
DROP_DISTANCE = 0.06
"""m: ... and no further below where it was (then it falls by itself)."""


@dataclass
class CoupledServo:
    """One emulated servo tied to one joint of the scene (joint units: rad or m)."""

    servo: EmulatedServo
    motor: Motor
    """the calibration of the node that reads it: counts <-> servo angle (rad)"""
    qpos: int
    dof: int
    actuator: int | None
    """the MJCF actuator that drives the joint, None: torque applied to the joint (the valve)"""
    max_force: float
    """joint units: the actuator's force range (the servo's stall force at the joint)"""
    gear: float = 1.0
    """joint units per servo rad"""
    offset: float = 0.0
    """joint position at the servo angle 0"""
    hold_force: float = 0.0
    """joint units: the force the gearbox holds with torque off (0: none, it is back-driven)"""
    held_at: float | None = None
    """joint position where the gearbox holds it (while torque is off)"""
    load: float = 0.0
    """injected external torque at the servo (N·m, servo direction)"""
    at_limit_since: float | None = None

    def target(self) -> float:
        """Joint target (joint units) of the Goal Position register."""
        return self.offset + self.gear * self.motor.to_rad(self.servo.get(ct.GOAL_POSITION))

    def force_limit(self) -> float:
        """Largest actuator force (joint units): 0 with torque off, else the Current Limit's."""
        if not self.servo.torque_on:
            return 0.0
        amps = current_units_to_amps(self.servo.get(ct.CURRENT_LIMIT))
        return min(self.max_force, amps * TORQUE_CONSTANT / self.gear)

    def counts(self, position: float) -> float:
        """Servo counts (unwrapped) at a joint position."""
        return (self.motor.zero_offset
                + self.motor.direction * (position - self.offset) / self.gear / RAD_PER_COUNT)

    def set_present(self, position: float, velocity: float, force: float, now: float,
                    overload_time: float) -> None:
        """Present values from the joint (position, velocity) and the actuator force (joint
        units); latch Overload after `overload_time` s at the Current Limit."""
        s, d = self.servo, self.motor.direction
        s.position = self.counts(position)
        s.velocity = d * velocity / self.gear / RAD_PER_COUNT
        s.current = d * amps_to_current_units(force * self.gear / TORQUE_CONSTANT)
        limit = s.get(ct.CURRENT_LIMIT)
        if s.torque_on and limit > 0 and abs(s.current) >= OVERLOAD_FRACTION * limit:
            if self.at_limit_since is None:
                self.at_limit_since = now
            elif now - self.at_limit_since >= overload_time:
                s.latch_error(ct.HW_OVERLOAD, now)
        else:
            self.at_limit_since = None
        s.advance(now)


class Twin:
    """A MuJoCo scene behind the robot's three emulated buses (see the module docstring).

    `clock` is the buses' and the overload timer's clock (s); `advance(now)` steps the physics
    to `now` on it, counted from the first call.
    """

    def __init__(self, scene: str = "valve", seed: int | None = None,
                 overload_time: float = OVERLOAD_TIME,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.sim = HandSim(scene, seed=seed)
        self.overload_time = overload_time
        self.clock = clock
        hand = default_hand()
        winch = WinchConfig()
        self.buses = {"hand": EmulatedBus([m.servo_id for m in hand], clock),
                      "valve": EmulatedBus([DEFAULT_VALVE.servo_id], clock),
                      "crane": EmulatedBus([winch.servo_id], clock)}
        m, d = self.sim.model, self.sim.data
        self.coupled: dict[str, list[CoupledServo]] = {name: [] for name in BUSES}
        for motor in hand:
            joint = m.joint(SERVO_JOINTS[motor.name])
            act = m.actuator(motor.name).id
            self._couple("hand", motor, joint, act, float(m.actuator_forcerange[act, 1]))
        if self.sim.has_valve:
            self._couple("valve", DEFAULT_VALVE, m.joint("valve"), None,
                         MAX_CURRENT_LIMIT * TORQUE_CONSTANT)
        self._winch_actuator = None
        if self.sim.has_object:
            act = self._winch_actuator = m.actuator("winch").id
            motor = Motor("winch", winch.servo_id, winch.direction, WINCH_START_COUNTS)
            joint = m.joint("winch")
            d.qpos[joint.qposadr[0]] = d.ctrl[act] = WINCH_REST
            m.actuator_gainprm[act, 0], m.actuator_biasprm[act, 1] = (WINCH_STIFFNESS,
                                                                      -WINCH_STIFFNESS)
            self._couple("crane", motor, joint, act, float(m.actuator_forcerange[act, 1]),
                         gear=winch.spool_radius, offset=WINCH_REST,
                         hold_force=GEARBOX_BREAKAWAY / winch.spool_radius)
        self._drop_until, self._drop_below = -math.inf, 0.0
        self._apple = m.body("apple").id if self.sim.has_object else None
        self._start: float | None = None
        self._steps = 0
        self.sim.enable(True)  # the MJCF actuator groups on; each servo's torque bounds its own
        self._sync(self.clock(), push=False)
        for c in self.all_coupled():
            c.servo.factory_defaults()  # power-on registers at the joint's start position

    def _couple(self, bus: str, motor: Motor, joint: Any, actuator: int | None,
                max_force: float, gear: float = 1.0, offset: float = 0.0,
                hold_force: float = 0.0) -> None:
        servo = self.buses[bus].servo(motor.servo_id)
        servo.external_plant = True
        self.coupled[bus].append(CoupledServo(servo, motor, int(joint.qposadr[0]),
                                              int(joint.dofadr[0]), actuator, max_force, gear,
                                              offset, hold_force))

    def all_coupled(self) -> list[CoupledServo]:
        return [c for bus in BUSES for c in self.coupled[bus]]

    def start(self) -> Twin:
        """Serve the buses (a thread each)."""
        for bus in self.buses.values():
            bus.start()
        return self

    def close(self) -> None:
        for bus in self.buses.values():
            bus.close()

    # --- physics ---------------------------------------------------------------------------
    def advance(self, now: float) -> int:
        """Registers -> physics, the physics stepped to `now` (whole timesteps since the first
        call), physics -> registers. Returns the timesteps taken (0: not due yet)."""
        if self._start is None:
            self._start = now
        due = math.floor((now - self._start) / self.sim.timestep) - self._steps
        if due <= 0:
            return 0
        self._sync(now, push=True)
        self.sim.step(due * self.sim.timestep)
        self._steps += due
        self._sync(now, push=False)
        return due

    def _sync(self, now: float, push: bool) -> None:
        for bus in BUSES:
            with self.buses[bus].lock:
                if push:
                    self._push(self.coupled[bus], now)
                else:
                    self._pull(self.coupled[bus], now)

    def _push(self, coupled: list[CoupledServo], now: float) -> None:
        """Goal, torque and current limit of each servo into the scene, and injected loads."""
        m, d = self.sim.model, self.sim.data
        hand_goals = {}
        emf = dict(zip(MOTOR_NAMES, self.sim.back_emf(), strict=True))
        for c in coupled:
            c.servo.advance(now)  # the Bus Watchdog may take the goal
            limit = c.force_limit()
            applied = c.motor.direction * c.load / c.gear
            if c.actuator is None:  # a servo with no MJCF actuator: its torque applied here
                error = c.target() - d.qpos[c.qpos]
                applied += float(np.clip(VALVE_KP * error - VALVE_KD * d.qvel[c.dof],
                                         -limit, limit))
            else:
                target = c.target()
                if c.hold_force and not limit:  # the gearbox holds where torque went off
                    c.held_at = d.qpos[c.qpos] if c.held_at is None else c.held_at
                    target, limit = c.held_at, c.hold_force
                else:
                    c.held_at = None
                low, high = -limit, limit
                if c.motor.name in emf and limit > 0:
                    # the Current Limit bounds a hand servo's motor torque, the actuator's drive
                    # less its back-EMF, while the drive stays within the stall torque:
                    # back-driven faster than that allows, the motor brakes harder than the
                    # limit (its current goes above it)
                    e = emf[c.motor.name]
                    low, high = np.clip((e - limit, e + limit), -c.max_force, c.max_force)
                m.actuator_forcerange[c.actuator] = (low, high)
                if c.actuator == self._winch_actuator:
                    d.ctrl[c.actuator] = np.clip(target, *m.actuator_ctrlrange[c.actuator])
                else:
                    hand_goals[c.motor.name] = target
            d.qfrc_applied[c.dof] = applied
        if hand_goals:
            self.sim.set_goals(hand_goals)  # clipped to the sim hand's travel
        if self._apple is not None:
            pulled = self.sim.time < self._drop_until and d.xpos[self._apple, 2] > self._drop_below
            d.xfrc_applied[self._apple, 2] = -DROP_FORCE if pulled else 0.0

    def _pull(self, coupled: list[CoupledServo], now: float) -> None:
        """Present position, velocity and current of each servo from the scene."""
        d = self.sim.data
        hand = dict(zip(MOTOR_NAMES, self.sim.motor_torque(), strict=True))
        for c in coupled:
            if c.actuator is None:
                force = d.qfrc_applied[c.dof] - c.motor.direction * c.load / c.gear
            elif not c.servo.torque_on:  # no motor force, whatever the gearbox holds
                force = 0.0
            else:  # a hand servo's motor torque (less its back-EMF), or the winch's force
                force = hand.get(c.motor.name, d.actuator_force[c.actuator])
            c.set_present(float(d.qpos[c.qpos]), float(d.qvel[c.dof]), float(force), now,
                          self.overload_time)

    # --- faults and ground truth ------------------------------------------------------------
    def servo(self, servo_id: int) -> tuple[EmulatedBus, EmulatedServo]:
        """The bus and emulated servo of an ID."""
        for bus in self.buses.values():
            if servo_id in bus.servos:
                return bus, bus.servo(servo_id)
        raise ValueError(f"no servo {servo_id} in the twin (ids: {self.ids()})")

    def ids(self) -> list[int]:
        return sorted(i for bus in self.buses.values() for i in bus.servos)

    def inject(self, fault: dict[str, Any]) -> str:
        """Apply one fault; returns what was done. Keys: `servo` (ID) with any of `vanished`,
        `drop_replies`, `corrupt_replies`, `reply_delay` (s) (`ServoFaults`), `load` (N·m of
        external torque on its joint), `hardware_error` (Hardware Error Status bits to latch);
        or `drop_object: true` (the apple pulled out of the grasp); or `clear: true` (every
        injected fault and load removed; latched errors need a REBOOT)."""
        if fault.get("clear"):
            for bus in self.buses.values():
                bus.clear_faults()
            for c in self.all_coupled():
                c.load = 0.0
            return "faults cleared"
        if fault.get("drop_object"):
            if self._apple is None:
                raise ValueError(f"no object to drop in scene {self.sim.scene}")
            self._drop_until = self.sim.time + DROP_TIME
            self._drop_below = self.sim.data.xpos[self._apple, 2] - DROP_DISTANCE
            return "object dropped"
        if "servo" not in fault:
            raise ValueError(f"a fault names a servo, drop_object or clear: {fault}")
        bus, servo = self.servo(int(fault["servo"]))
        known = {"servo", "load", "hardware_error", *ServoFaults.__dataclass_fields__}
        unknown = sorted(set(fault) - known)
        if unknown:
            raise ValueError(f"unknown fault key(s) {unknown}; known: {sorted(known)}")
        with bus.lock:
            for key in ServoFaults.__dataclass_fields__:
                if key in fault:
                    setattr(servo.faults, key, type(getattr(servo.faults, key))(fault[key]))
            if "load" in fault:
                coupled = [c for c in self.all_coupled() if c.servo is servo]
                if not coupled:
                    raise ValueError(f"servo {servo.servo_id} drives no joint of this scene")
                coupled[0].load = float(fault["load"])
            if "hardware_error" in fault:
                servo.latch_error(int(fault["hardware_error"]), self.clock())
        return f"servo {servo.servo_id}: {', '.join(k for k in fault if k != 'servo')}"

    def truth(self) -> tuple[list[str], list[float]]:
        """Joint names and positions of the scene (rad, the winch in m): the hand's servo
        joints (MOTOR_NAMES), then `valve` and `winch` where the scene has them."""
        reading = self.sim.read()
        names, positions = list(MOTOR_NAMES), reading.motor_position.tolist()
        if self.sim.has_valve:
            names.append("valve")
            positions.append(reading.valve_angle)
        for c in self.coupled["crane"]:
            names.append("winch")
            positions.append(float(self.sim.data.qpos[c.qpos]))
        return names, positions

    def torque_states(self) -> dict[int, bool]:
        """Torque Enable of every servo by ID."""
        states = {}
        for bus in self.buses.values():
            with bus.lock:
                states.update({i: s.torque_on for i, s in bus.servos.items()})
        return states

    def report(self) -> dict[str, str]:
        """Per-servo torque, goal, present position and latched errors, for diagnostics."""
        values = {}
        for bus in self.buses.values():
            with bus.lock:
                for i, s in bus.servos.items():
                    values[f"servo_{i}"] = (
                        f"torque {'on' if s.torque_on else 'off'}, goal "
                        f"{s.get(ct.GOAL_POSITION)}, present {s.get(ct.PRESENT_POSITION)}, "
                        f"current {s.get(ct.PRESENT_CURRENT)}, hardware_error "
                        f"{s.hardware_error}")
        values["clipped_goals"] = str(self.sim.clipped_goals)
        return values

