"""The object reset as an explicit state machine over any `Winch`.

    idle -> lifting -> holding -> lowering -> releasing -> idle      (any phase -> fault)

Lifting winds the tether in at `lift_speed` towards `palm_wound`; the object has reached the
palm when the winch current rises above `palm_current` (or the winch lags its set-point by
`max_lag`) within `palm_window` of `palm_wound`, or when `palm_wound` itself is reached. A
current rise or lag earlier than that is a stall (a snagged tether or a swinging object caught on a
finger): the tether is paid out by `retry_drop` and lifted again, up to `lift_retries` times,
then the reset fails. Holding waits
`hold_time`. Lowering pays out slowly to `start_wound` (object hanging at its start pose),
releasing pays out to `slack_wound` and checks the current has dropped (the tether is slack).
Each moving phase has a timeout; `abort` (e-stop) releases the winch at once. Every transition
is recorded with its reason. The set-point ramps by speed x the time since the last step, but
never by more than `MAX_RAMP_STEP` s worth, so a late step (a loaded computer) cannot jump it
ahead of the winch and look like a stall.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

from reset_crane.winch import Winch, WinchState

MAX_RAMP_STEP = 0.1  # s; a late step moves the set-point no further than this long a step


class Phase(str, Enum):
    IDLE = "idle"
    LIFTING = "lifting"
    HOLDING = "holding"
    LOWERING = "lowering"
    RELEASING = "releasing"
    FAULT = "fault"


@dataclass
class CraneConfig:
    """Targets, speeds and timeouts of the reset (lengths: tether wound in from rest, m)."""

    palm_wound: float = 0.15
    """m wound in when the object is in the palm (length limit)"""
    palm_window: float = 0.03
    """m before palm_wound where a current rise means 'in palm'"""
    palm_current: float = 0.6
    """A; winch current that means the object is held up"""
    lift_speed: float = 0.04
    """m/s while lifting"""
    lift_timeout: float = 8.0
    """s allowed for lifting (retries included)"""
    lift_retries: int = 2
    """stalls while lifting that are retried (paid out by retry_drop, then lifted again)"""
    retry_drop: float = 0.03
    """m paid out after a stall while lifting, before lifting again"""
    hold_time: float = 2.0
    """s holding the object in the palm"""
    start_wound: float = 0.05
    """m wound in with the object at its start pose"""
    lower_speed: float = 0.02
    """m/s while lowering"""
    lower_timeout: float = 10.0
    """s allowed for lowering"""
    slack_wound: float = 0.0
    """m wound in once the tether is slack (the rest position)"""
    release_speed: float = 0.05
    """m/s while releasing slack"""
    release_timeout: float = 5.0
    """s allowed for releasing slack"""
    slack_current: float = 0.2
    """A; below this after releasing, the tether is slack"""
    stall_current: float = 0.9
    """A; above this while lowering or releasing is a stall"""
    max_lag: float = 0.02
    """m the winch may trail its set-point before it counts as blocked"""
    tolerance: float = 0.003
    """m; a target is reached within this"""


@dataclass
class Transition:
    time: float  # s
    source: Phase
    target: Phase
    reason: str


@dataclass
class ResetSequence:
    """Drive with `start(now)`, then `step(now)` every control period until not `running`."""

    winch: Winch
    config: CraneConfig = field(default_factory=CraneConfig)
    log: Callable[[str], None] = print
    phase: Phase = Phase.IDLE
    transitions: list[Transition] = field(default_factory=list)
    result: tuple[bool, str] = (False, "no reset yet")
    _setpoint: float = 0.0
    _entered: float = 0.0
    _last_step: float = 0.0
    _retries: int = 0
    _backoff_to: float | None = None
    """m wound in to pay out to after a stall while lifting (None: lifting)"""

    @property
    def running(self) -> bool:
        return self.phase not in (Phase.IDLE, Phase.FAULT)

    def start(self, now: float) -> tuple[bool, str]:
        """Begin a reset; refused (with the reason) while one is running or the winch is bad."""
        if self.running:
            return False, f"reset refused: a reset is already running ({self.phase.value})"
        fault = self.winch.engage()
        state = None if fault else self.winch.read()
        if fault or state.fault:
            self._to(Phase.FAULT, now, f"winch fault: {fault or state.fault}")
            return False, self.result[1]
        self._setpoint = state.wound
        self._last_step = now
        self._retries, self._backoff_to = 0, None
        self._to(Phase.LIFTING, now, "reset requested")
        return True, "reset started"

    def abort(self, reason: str, now: float) -> None:
        """Stop now (e-stop): the winch is released and the reset fails with `reason`."""
        self.winch.release()
        if self.running:
            self._to(Phase.FAULT, now, reason)

    def step(self, now: float) -> Phase:
        """Advance the sequence by one control period."""
        if not self.running:
            return self.phase
        dt, self._last_step = max(0.0, min(now - self._last_step, MAX_RAMP_STEP)), now
        state = self.winch.read()
        if state.fault:
            self._fail(now, f"winch fault: {state.fault}")
            return self.phase
        c = self.config
        if self.phase is Phase.LIFTING:
            self._lifting(state, dt, now)
        elif self.phase is Phase.HOLDING:
            if now - self._entered >= c.hold_time:
                self._setpoint = state.wound  # lower from where the object really is
                self._to(Phase.LOWERING, now, f"held {c.hold_time:.1f} s")
        elif self.phase is Phase.LOWERING:
            if self._move(state, c.start_wound, c.lower_speed, c.lower_timeout, dt, now):
                self._to(Phase.RELEASING, now, f"lowered to {state.wound:.3f} m")
        elif self.phase is Phase.RELEASING and self._move(
                state, c.slack_wound, c.release_speed, c.release_timeout, dt, now):
            if state.current > c.slack_current:
                self._fail(now, f"tether still taut after releasing ({state.current:.2f} A)")
            else:
                self._to(Phase.IDLE, now, "object at the start pose, tether slack")
                self.result = (True, "reset done: lifted, held, lowered, slack released")
        return self.phase

    def _lifting(self, state: WinchState, dt: float, now: float) -> None:
        c = self.config
        timed_out = now - self._entered > c.lift_timeout
        if self._backoff_to is not None and not timed_out:
            if state.wound > self._backoff_to + c.tolerance:  # paying out after a stall
                self._advance(self._backoff_to, c.lift_speed, dt)
                return
            self._backoff_to = None
        blocked = (state.current >= c.palm_current
                   or abs(self._setpoint - state.wound) > c.max_lag)
        if abs(state.wound - c.palm_wound) <= c.tolerance:
            self._to(Phase.HOLDING, now, f"length limit reached ({state.wound:.3f} m)")
        elif blocked and state.wound >= c.palm_wound - c.palm_window:
            self.winch.hold()
            self._to(Phase.HOLDING, now, f"object in the palm ({state.current:.2f} A at "
                                         f"{state.wound:.3f} m)")
        elif blocked and self._retries < c.lift_retries and not timed_out:
            self._retries += 1
            self._setpoint = state.wound
            self._backoff_to = max(c.slack_wound, state.wound - c.retry_drop)
            self.log(f"stall while lifting at {state.wound:.3f} m ({state.current:.2f} A): "
                     f"paying out {c.retry_drop:.3f} m to lift again "
                     f"(retry {self._retries} of {c.lift_retries})")
        elif blocked:
            self._fail(now, f"stall while lifting at {state.wound:.3f} m ({state.current:.2f} A)"
                       + (f" after {self._retries} retries" if self._retries else ""))
        elif timed_out:
            self._fail(now, f"lifting timed out after {c.lift_timeout:.1f} s")
        else:
            self._advance(c.palm_wound, c.lift_speed, dt)

    def _move(self, state: WinchState, target: float, speed: float, timeout: float, dt: float,
              now: float) -> bool:
        """Ramp the set-point towards `target`; True once the winch is there."""
        c = self.config
        if abs(state.wound - target) <= c.tolerance:
            return True
        if state.current >= c.stall_current or abs(self._setpoint - state.wound) > c.max_lag:
            self._fail(now, f"stall while {self.phase.value} at {state.wound:.3f} m "
                            f"({state.current:.2f} A)")
        elif now - self._entered > timeout:
            self._fail(now, f"{self.phase.value} timed out after {timeout:.1f} s")
        else:
            self._advance(target, speed, dt)
        return False

    def _advance(self, target: float, speed: float, dt: float) -> None:
        step = speed * dt
        self._setpoint += max(-step, min(step, target - self._setpoint))
        fault = self.winch.command(self._setpoint)
        if fault:
            self._fail(self._last_step, f"winch fault: {fault}")

    def _fail(self, now: float, reason: str) -> None:
        self.winch.hold()
        self._to(Phase.FAULT, now, reason)

    def _to(self, phase: Phase, now: float, reason: str) -> None:
        self.transitions.append(Transition(now, self.phase, phase, reason))
        self.log(f"{self.phase.value} -> {phase.value}: {reason}")
        if phase is Phase.FAULT:
            self.result = (False, f"reset failed in {self.phase.value}: {reason}")
        self.phase = phase
        self._entered = now
