"""mopac_ros: the ROS 2 side of MoPAC and the MuJoCo simulation of the Model Q hand.

Rendering is headless by default: MUJOCO_GL falls back to `egl` (CPU Mesa works) unless set.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
