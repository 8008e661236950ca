"""The simulated Model Q hand, valve, apple and reset crane (MuJoCo, no ROS).

`HandSim` is the hardware stand-in: servo goals in, sensor readings out (the same quantities the
hand driver, valve encoder and tracker give on the robot), camera frames and torque on/off.
`SimCrane` resets the gaiting scene's apple with the reset crane's own `ResetSequence` over the
sim's tether (`SimWinch`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from mopac_ros.sim.hand_model.model import ModelRandomizer, Randomization, load_model
from mopac_ros.tasks import MOTOR_NAMES, SIM_MOTOR_LIMITS, SensorReading
from openhand_driver.motors import clip_goals
from reset_crane.sequence import CraneConfig, Phase, ResetSequence
from reset_crane.winch import WinchState

SERVO_JOINTS = {"twist": "twist", "pair": "pair_spool", "finger": "finger_spool",
                "thumb": "thumb_spool"}
"""Which MJCF joint each servo drives (the spool of its tendon, or the turntable)."""
HAND_ACTUATOR_GROUP = 1
"""Actuator group of the four servos in the MJCF (torque off disables this group)."""
WINCH_ACTUATOR_GROUP = 2
"""Actuator group of the crane's winch in the MJCF."""
OPEN_GOALS = np.zeros(4)
"""Servo goals (rad) of the open hand with the power pair centred."""
START_GRASP_GOALS = np.array([0.0, 0.6, 0.6, 0.6])
"""Servo goals (rad) that hold the apple at the start of a gaiting episode."""
CAMERA = "tag_cam"
MAX_TAG_DISTANCE = 0.6
"""Farthest tag (m) the camera counts as seen."""
MAX_TAG_TILT = math.radians(70.0)
"""Largest angle between the tag's normal and the line of sight that counts as seen."""
CRANE_PERIOD = 0.04
"""Sim time (s) between steps of a running crane sequence in `SimCrane.advance`."""
WINCH_AMPS_PER_NEWTON = 2.3 / 15.0
"""The winch's force as a current: an XM430 whose stall current (2.3 A) pulls its force range."""
SIM_CRANE = CraneConfig(
    palm_wound=0.49, palm_window=0.01, lift_speed=0.08, lift_timeout=12.0, hold_time=1.5,
    start_wound=0.05, lower_speed=0.15, lower_timeout=5.0, release_speed=0.05,
    release_timeout=3.0, slack_current=0.1, tolerance=0.005)
"""The reset of the gaiting scene: the rope reeled in 0.49 m draws the apple up to 18 mm below the
palm (the winch sags 4 mm under its weight); lowered, the rope is slack once the apple sits in the
grasp."""
GRASP_TOLERANCE = 0.03
"""Largest drop (m) of the apple below where the rope held it that still counts as grasped."""
START_OFFSET = 0.01
"""Farthest (m, in x and in y) the apple lies off the rope's line before a gaiting reset lifts it"""


class HandSim:
    """One MuJoCo scene (`valve`, `knob` or `gaiting`) driven like the real hand.

    Goals are clipped to `limits` (SIM_MOTOR_LIMITS) by the hand driver's own `clip_goals`, so
    the simulated and the real hand enforce limits alike: non-finite goals, unknown names and
    length mismatches raise ValueError and change nothing; `clipped_goals` counts commands that
    were clipped. `rng` draws the start valve angle and sensor noise (an env may replace it).
    """

    def __init__(self, scene: str = "valve", randomization: Randomization | None = None,
                 seed: int | None = None):
        self.scene = scene
        self.model = load_model(scene)
        self.data = mujoco.MjData(self.model)
        self.randomization = randomization or Randomization()
        self.randomizer = ModelRandomizer(self.model, self.randomization)
        self.rng = np.random.default_rng(seed)
        self.limits = dict(SIM_MOTOR_LIMITS)
        self.clipped_goals = 0
        self.enabled = True
        m = self.model
        self._timestep = float(m.opt.timestep)
        self._servo_qpos = np.array([m.joint(SERVO_JOINTS[n]).qposadr[0] for n in MOTOR_NAMES])
        self._servo_dof = np.array([m.joint(SERVO_JOINTS[n]).dofadr[0] for n in MOTOR_NAMES])
        self._servo_act = np.array([m.actuator(n).id for n in MOTOR_NAMES])
        self._rest_qpos = [(m.jnt_qposadr[j], m.qpos_spring[m.jnt_qposadr[j]])
                           for j in range(m.njnt) if m.joint(j).name.endswith("_j1")]
        self._palm_site = m.site("crane_hole").id
        self._tag_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tag")
        valve = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "valve")
        self.has_valve = valve >= 0
        self._valve_qpos, self._valve_dof = m.jnt_qposadr[valve], m.jnt_dofadr[valve]
        self._object_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "apple")
        self.has_object = self._object_body >= 0
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.reset()

    # --- time and stepping -------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        """Physics timestep (s)."""
        return self._timestep

    def step(self, duration: float) -> None:
        """Advance the physics by `duration` s (rounded to whole timesteps, at least one)."""
        mujoco.mj_step(self.model, self.data, nstep=max(1, round(duration / self.timestep)))

    # --- servos ------------------------------------------------------------------------------
    def command(self, names: list[str], positions: list[float]) -> np.ndarray:
        """Set the goals (rad) of the servos `names` (others keep theirs); return all goals."""
        clipped, violations = clip_goals(names, positions, self.limits)
        if violations:
            self.clipped_goals += 1
        goals = dict(zip(MOTOR_NAMES, self.goals(), strict=True))
        goals.update(zip(names, clipped, strict=True))
        self.data.ctrl[self._servo_act] = [goals[n] for n in MOTOR_NAMES]
        return self.goals()

    def set_goals(self, goals: np.ndarray | dict[str, float]) -> np.ndarray:
        """Set servo goals (rad) by name or in MOTOR_NAMES order; return the clipped goals."""
        if isinstance(goals, dict):
            return self.command(list(goals), list(goals.values()))
        g = np.asarray(goals, dtype=float).reshape(-1)
        if g.shape != (len(MOTOR_NAMES),):
            raise ValueError(f"need {len(MOTOR_NAMES)} goals, got shape {g.shape}")
        return self.command(list(MOTOR_NAMES), g.tolist())

    def goals(self) -> np.ndarray:
        """Current servo goals (rad)."""
        return self.data.ctrl[self._servo_act].copy()

    def enable(self, on: bool) -> None:
        """Servo torque on or off (off: no servo force; finger springs back-drive the spools).

        Turning torque on sets the goals to the present positions, as a servo does.
        """
        self.enabled = bool(on)
        bit = 1 << HAND_ACTUATOR_GROUP
        if not on:
            self.model.opt.disableactuator |= bit
            return
        self.model.opt.disableactuator &= ~bit
        self.set_goals(self.data.qpos[self._servo_qpos])

    def restore_actuators(self, disableactuator: int) -> None:
        """Set `model.opt.disableactuator` (servo and winch torque bits) as saved from it."""
        self.model.opt.disableactuator = disableactuator
        self.enabled = not disableactuator & (1 << HAND_ACTUATOR_GROUP)

    def back_emf(self) -> np.ndarray:
        """Each servo's back-EMF as a torque (N·m, MOTOR_NAMES order): its joint's damping x its
        speed."""
        return self.model.dof_damping[self._servo_dof] * self.data.qvel[self._servo_dof]

    def motor_torque(self) -> np.ndarray:
        """Each servo's motor torque (N·m, MOTOR_NAMES order), what its current measures: the
        actuator's torque less the back-EMF; 0 with torque off."""
        if not self.enabled:
            return np.zeros(len(MOTOR_NAMES))
        return self.data.actuator_force[self._servo_act] - self.back_emf()

    # --- sensors -----------------------------------------------------------------------------
    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth object position (m) and quaternion (w, x, y, z) in the palm frame."""
        d = self.data
        return (d.xpos[self._object_body] - d.site_xpos[self._palm_site],
                d.xquat[self._object_body].copy())

    def tag_visible(self, width: int = 640, height: int = 480, camera: str = CAMERA) -> bool:
        """Whether the camera would see the apple's tag: its centre inside the image, within
        MAX_TAG_DISTANCE, and facing the camera within MAX_TAG_TILT (fingers' occlusion is not
        modelled). What fast mode reports as /object/visible."""
        if not self.has_object:
            return False
        position, rotation = self.camera_pose(camera)
        tag = self.data.site_xpos[self._tag_site]
        in_camera = rotation.T @ (tag - position)
        distance = float(np.linalg.norm(in_camera))
        if in_camera[2] <= 0 or distance > MAX_TAG_DISTANCE:
            return False
        fx, fy, cx, cy = self.camera_intrinsics(width, height, camera)
        u, v = cx + fx * in_camera[0] / in_camera[2], cy + fy * in_camera[1] / in_camera[2]
        if not (0 <= u < width and 0 <= v < height):
            return False
        normal = self.data.site_xmat[self._tag_site].reshape(3, 3)[:, 2]  # into the card
        return float(normal @ (tag - position)) > math.cos(MAX_TAG_TILT) * distance

    def read(self, object_visible: bool | None = None) -> SensorReading:
        """Sensor quantities now, with sensor noise if randomisation asks for it.

        `object_visible` defaults to `tag_visible()`.
        """
        d = self.data
        position = d.qpos[self._servo_qpos].copy()
        velocity = d.qvel[self._servo_dof].copy()
        effort = self.motor_torque()
        valve = (float(d.qpos[self._valve_qpos]), float(d.qvel[self._valve_dof])) \
            if self.has_valve else (0.0, 0.0)
        reading = SensorReading(self.time, position, velocity, effort, *valve)
        if self.has_object:
            reading.object_position, reading.object_quaternion = self.object_pose()
            reading.object_visible = self.tag_visible() if object_visible is None \
                else object_visible
        noise = self.randomization.sensor_noise
        if noise > 0:
            reading.motor_position += self.rng.normal(0, noise, 4)
            reading.motor_velocity += self.rng.normal(0, 10 * noise, 4)
            reading.motor_effort += self.rng.normal(0, 0.05 * noise, 4)
            reading.valve_angle += float(self.rng.normal(0, noise))
        return reading

    # --- resets ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Start state: open hand; a random valve angle; in `gaiting` the apple in the start grasp
        (`start_grasp`).

        Redraws randomised model parameters first (a no-op with randomisation off).
        """
        self.randomizer.apply(self.rng)
        self.model.opt.disableactuator = 0  # servos and winch torque on
        self.enabled = True
        if self.has_object:
            self.start_grasp()
        else:
            self._open_hand()
            if self.has_valve:
                self.data.qpos[self._valve_qpos] = self.rng.uniform(0.0, 2.0 * math.pi / 5.0)
        mujoco.mj_forward(self.model, self.data)

    def _open_hand(self) -> None:
        """The model's initial state with every finger resting on its springs."""
        mujoco.mj_resetData(self.model, self.data)
        for adr, rest in self._rest_qpos:
            self.data.qpos[adr] = rest
        mujoco.mj_forward(self.model, self.data)

    def start_grasp(self) -> None:
        """The gaiting start as the crane makes it before every episode on the robot: the apple
        lies below the open hand at a random yaw, up to START_OFFSET off the rope's line (drawn
        with `rng`), and the whole crane sequence draws it up into the start grasp (~12 s of sim
        time, ~30 ms of wall time). Contact makes every grasp a little different, so episodes
        from the same policy differ as they do on the hand (the scripted finger gait turns the
        apple 3.6-6.1 rad from the starts of seeds 0-11). Raises RuntimeError if the crane fails."""
        self._open_hand()
        apple = self.model.joint("apple").qposadr[0]
        self.data.qpos[apple:apple + 2] += self.rng.uniform(-START_OFFSET, START_OFFSET, 2)
        yaw = self.rng.uniform(0.0, 2.0 * math.pi)
        self.data.qpos[apple + 3:apple + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        mujoco.mj_forward(self.model, self.data)
        crane = SimCrane(self)
        crane.start()
        while crane.running:
            crane.advance(CRANE_PERIOD)
        done, message = crane.result
        if not done:
            raise RuntimeError(f"no start grasp: {message}")

    # --- camera ------------------------------------------------------------------------------
    def render(self, width: int = 640, height: int = 480, camera: str = CAMERA) -> np.ndarray:
        """RGB frame (uint8, shape (height, width, 3)) from `camera`; needs MUJOCO_GL=egl headless.

        Call from one thread only (the renderer's GL context belongs to the thread that made it).
        """
        renderer = self._renderers.get((width, height))
        if renderer is None:
            renderer = self._renderers[(width, height)] = mujoco.Renderer(self.model, height, width)
        renderer.update_scene(self.data, camera=camera)
        return renderer.render()

    def camera_intrinsics(self, width: int = 640, height: int = 480,
                          camera: str = CAMERA) -> tuple[float, float, float, float]:
        """Pinhole (fx, fy, cx, cy) in pixels of the rendered `camera`."""
        fovy = math.radians(float(self.model.camera(camera).fovy[0]))
        f = 0.5 * height / math.tan(0.5 * fovy)
        return f, f, 0.5 * (width - 1), 0.5 * (height - 1)

    def camera_pose(self, camera: str = CAMERA) -> tuple[np.ndarray, np.ndarray]:
        """World position (m) and OpenCV-convention rotation (x right, y down, z forward)."""
        cam = self.data.camera(camera)
        return cam.xpos.copy(), cam.xmat.reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])

    def close(self) -> None:
        """Free the renderers; call from the thread that rendered (their GL context is current
        there: freeing it elsewhere fails with EGL_BAD_ACCESS)."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()





class SimWinch:
    """`Winch` over the gaiting scene's tether: the winch slide joint (m of rope wound in from the
    slack rest at 0) and its position actuator, whose force is the current (WINCH_AMPS_PER_NEWTON).
    """

    def __init__(self, sim: HandSim) -> None:
        self.sim = sim
        self._actuator = sim.model.actuator("winch").id
        self._qpos = sim.model.joint("winch").qposadr[0]

    def _torque(self, on: bool) -> None:
        bit = 1 << WINCH_ACTUATOR_GROUP
        opt = self.sim.model.opt
        opt.disableactuator = opt.disableactuator & ~bit if on else opt.disableactuator | bit

    def engage(self) -> str:
        """Torque on, holding the present position."""
        self.hold()
        self._torque(True)
        return ""

    def read(self) -> WinchState:
        d = self.sim.data
        return WinchState(float(d.qpos[self._qpos]),
                          abs(float(d.actuator_force[self._actuator])) * WINCH_AMPS_PER_NEWTON)

    def command(self, wound: float) -> str:
        """Goal: `wound` m of rope wound in; '' or why it was refused."""
        if not math.isfinite(wound):
            return f"refused winch goal {wound}"
        self.sim.data.ctrl[self._actuator] = wound
        return ""

    def hold(self) -> None:
        self.sim.data.ctrl[self._actuator] = self.sim.data.qpos[self._qpos]

    def release(self) -> None:
        """Torque off: the rope runs free."""
        self._torque(False)


class SimCrane:
    """The gaiting scene's reset: the crane node's `ResetSequence` over `SimWinch` (idle ->
    lifting -> holding -> lowering -> releasing -> idle, any phase -> fault), and the hand opened
    while lifting and closed to START_GRASP_GOALS from holding on, by `set_hand_goals` (goals in
    MOTOR_NAMES order, rad; `HandSim.set_goals` unless given) at every `step` of a running reset.
    Call `step` after every sim step while `running`, or `advance` the sim with it.
    """

    def __init__(self, sim: HandSim, set_hand_goals: Callable[[np.ndarray], object] | None = None,
                 log: Callable[[str], None] = lambda _: None) -> None:
        self.sim = sim
        self.sequence = ResetSequence(SimWinch(sim), SIM_CRANE, log)
        self.set_hand_goals = set_hand_goals or sim.set_goals
        self._held_z = math.nan

    @property
    def phase(self) -> Phase:
        return self.sequence.phase

    @property
    def running(self) -> bool:
        return self.sequence.running

    @property
    def result(self) -> tuple[bool, str]:
        """(success, message) of the last reset: the sequence's, failed if the apple ended more
        than GRASP_TOLERANCE below where the rope held it."""
        done, message = self.sequence.result
        if done and self._held_z - self.sim.object_pose()[0][2] > GRASP_TOLERANCE:
            return False, "reset failed: the apple is not in the grasp"
        return done, message

    def start(self) -> tuple[bool, str]:
        """Begin a reset (refused while one runs); the winch's torque goes on."""
        return self.sequence.start(self.sim.time)

    def abort(self, reason: str) -> None:
        """Stop now (e-stop): winch torque off; a running reset ends in fault."""
        self.sequence.abort(reason, self.sim.time)

    def step(self) -> None:
        """Advance a running reset to the sim's time and command the hand for its phase."""
        if not self.running:
            return
        lifting = self.phase is Phase.LIFTING
        self.sequence.step(self.sim.time)
        if lifting and self.phase is Phase.HOLDING:
            self._held_z = float(self.sim.object_pose()[0][2])
        if self.running:
            self.set_hand_goals(OPEN_GOALS if self.phase is Phase.LIFTING else START_GRASP_GOALS)

    def advance(self, duration: float) -> None:
        """Step the sim by `duration` s, CRANE_PERIOD at a time, and the reset after each."""
        for _ in range(max(1, round(duration / CRANE_PERIOD))):
            self.sim.step(CRANE_PERIOD)
            self.step()
