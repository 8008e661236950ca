"""Load the Model Q scenes (MJCF in this folder) and apply domain randomisation to a model.

Scenes: `valve` (penta-valve), `knob` (round knob), `gaiting` (tagged apple and reset crane).
The AprilTag texture is generated here (tag36h11) and handed to MuJoCo as an in-memory asset.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

MODEL_DIR = Path(__file__).resolve().parent
SCENES = {"valve": "valve.xml", "knob": "knob.xml", "gaiting": "gaiting.xml"}

TAG_ID = 0
TAG_CELLS = 8
"""The tag's black square spans 8 cells (6 x 6 data bits and a one-cell black border)."""
CARD_CELLS = 10
"""The card adds one white cell on every side, as the detector needs."""
CARD_SIZE = 0.036
"""Edge of the square tag card in the MJCF (m); the box half-size there is CARD_SIZE / 2."""
TAG_SIZE = CARD_SIZE * TAG_CELLS / CARD_CELLS
"""Edge of the tag's black square (m): the `tag_size` pupil-apriltags wants."""


def tag_texture_png(tag_id: int = TAG_ID, cell_px: int = 40) -> bytes:
    """PNG bytes of the card texture: a tag36h11 marker with a white margin of one cell."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, TAG_CELLS * cell_px, borderBits=1)
    card = cv2.copyMakeBorder(marker, cell_px, cell_px, cell_px, cell_px, cv2.BORDER_CONSTANT,
                              value=255)
    # MuJoCo maps a 2-D texture onto a box's -z face (the card's face seen from below) mirrored,
    # so the texture is stored mirrored and the rendered tag reads the right way round.
    ok, png = cv2.imencode(".png", cv2.flip(card, 1))
    if not ok:
        raise RuntimeError("could not encode the tag texture")
    return png.tobytes()


def load_model(scene: str) -> mujoco.MjModel:
    """Compile the MJCF of `scene` (one of SCENES)."""
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; choose one of {sorted(SCENES)}")
    assets = {"tag.png": tag_texture_png()}
    return mujoco.MjModel.from_xml_path(str(MODEL_DIR / SCENES[scene]), assets=assets)


@dataclass
class Randomization:
    """Domain randomisation: each value is a relative spread; 0 (the default) leaves it off.

    A spread s scales a nominal quantity by a factor drawn uniformly from [1 - s, 1 + s].
    """

    friction: float = 0.0
    """Sliding friction of every geom."""
    damping: float = 0.0
    """Joint damping (fingers, servos, valve)."""
    valve_friction: float = 0.0
    """Breakaway (friction loss) torque of the valve and every other joint that has one."""
    mass: float = 0.0
    """Body masses (and their inertias, scaled alike)."""
    sensor_noise: float = 0.0
    """Standard deviation of Gaussian noise on motor positions (rad) and valve angle (rad);
    velocities get 10x and efforts 0.05x in their own units. Applied when sensors are read."""

    @property
    def active(self) -> bool:
        return any(v > 0 for v in (self.friction, self.damping, self.valve_friction, self.mass,
                                   self.sensor_noise))


class ModelRandomizer:
    """Keeps a model's nominal parameters and redraws randomised ones on every `apply`."""

    def __init__(self, model: mujoco.MjModel, config: Randomization):
        self.model = model
        self.config = config
        self._friction = model.geom_friction[:, 0].copy()
        self._damping = model.dof_damping.copy()
        self._frictionloss = model.dof_frictionloss.copy()
        self._mass = model.body_mass.copy()
        self._inertia = model.body_inertia.copy()

    def state(self) -> dict[str, np.ndarray]:
        """The model parameters this randomiser writes, as they are now."""
        m = self.model
        return {"geom_friction": m.geom_friction.copy(), "dof_damping": m.dof_damping.copy(),
                "dof_frictionloss": m.dof_frictionloss.copy(), "body_mass": m.body_mass.copy(),
                "body_inertia": m.body_inertia.copy()}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Write back parameters saved by `state`."""
        for name, value in state.items():
            getattr(self.model, name)[:] = value

    def apply(self, rng: np.random.Generator) -> None:
        """Write freshly drawn parameters into the model (nominal ones when all spreads are 0)."""
        c, m = self.config, self.model

        def factor(spread: float, n: int) -> np.ndarray:
            return rng.uniform(1 - spread, 1 + spread, n) if spread > 0 else np.ones(n)

        m.geom_friction[:, 0] = self._friction * factor(c.friction, m.ngeom)
        m.dof_damping[:] = self._damping * factor(c.damping, m.nv)
        m.dof_frictionloss[:] = self._frictionloss * factor(c.valve_friction, m.nv)
        scale = factor(c.mass, m.nbody)
        m.body_mass[:] = self._mass * scale
        m.body_inertia[:] = self._inertia * scale[:, None]
