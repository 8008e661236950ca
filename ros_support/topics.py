"""Every topic and service name of the graph and the QoS of its topics, each defined once: grep a
constant to find where a topic is produced and consumed. What flows on them: docs/architecture.md
("Topic contract")."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

# --- QoS ------------------------------------------------------------------------------------
SENSOR_QOS = qos_profile_sensor_data
"""Best effort, keep last 5: joint states and camera streams (a late sample is worth nothing)."""
COMMAND_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable, depth 1: /hand/command (only the latest goals matter)."""
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable, transient local, depth 1: a late subscriber gets the present state (/estop,
/hand/torque_enabled)."""
LATCHED_HISTORY_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable, transient local, depth 10: every recent transition kept for late or slow
subscribers (/crane/state)."""
EVENT_QOS = QoSProfile(depth=10)
"""Reliable, volatile, depth 10 (rclpy's default): /diagnostics, statuses, object poses, /clock."""
STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable, depth 100: the env/learner exchange (observation, action, transition, episode)."""
TRANSITION_QUEUE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable, depth 1000: the learner's /mopac/transition subscription."""
RELIABLE_IMAGE_QOS = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
"""The tracker's /camera/image_raw subscription with `image_reliable` (publisher reliable too)."""
DEBUG_IMAGE_QOS = QoSProfile(depth=1)
"""/apriltag/image_annotated: only the newest debug image matters."""

# --- the hand (hand driver or sim) -----------------------------------------------------------
HAND_COMMAND = "/hand/command"
"""sensor_msgs/JointState position goals by joint name, COMMAND_QOS: env -> hand."""
HAND_JOINT_STATES = "/hand/joint_states"
"""sensor_msgs/JointState, SENSOR_QOS: hand -> env."""
HAND_TORQUE_ENABLED = "/hand/torque_enabled"
"""std_msgs/Bool, LATCHED_QOS: hand -> env."""
HAND_ENABLE = "/hand/enable"
"""std_srvs/SetBool service: operator (`python -m bringup enable`) -> hand."""
HAND_REBOOT = "/hand/reboot"
"""std_srvs/Trigger service: operator -> hand driver."""
ESTOP = "/estop"
"""std_msgs/Bool, LATCHED_QOS: operator -> hand, sim, crane, env."""

# --- valve, camera, object ---------------------------------------------------------------------
VALVE_JOINT_STATES = "/valve/joint_states"
"""sensor_msgs/JointState (name `valve`), SENSOR_QOS: valve encoder or sim -> env."""
VALVE_HOME = "/valve/home"
"""std_srvs/Trigger service of the valve encoder."""
CAMERA_IMAGE = "/camera/image_raw"
"""sensor_msgs/Image, SENSOR_QOS (or RELIABLE_IMAGE_QOS): sim or camera driver -> tracker."""
CAMERA_INFO = "/camera/camera_info"
"""sensor_msgs/CameraInfo, SENSOR_QOS: sim or camera driver -> tracker."""
ANNOTATED_IMAGE = "/apriltag/image_annotated"
"""sensor_msgs/Image, DEBUG_IMAGE_QOS: tracker -> anyone."""
OBJECT_POSE = "/object/pose"
"""geometry_msgs/PoseStamped, EVENT_QOS (the env subscribes with SENSOR_QOS): tracker or sim."""
OBJECT_VISIBLE = "/object/visible"
"""std_msgs/Bool, EVENT_QOS (the env subscribes with SENSOR_QOS): tracker or sim."""
SIM_OBJECT_POSE = "/sim/object_pose"
"""geometry_msgs/PoseStamped ground truth, EVENT_QOS: sim or twin -> anyone."""
TWIN_JOINT_STATES = "/twin/joint_states"
"""sensor_msgs/JointState ground truth (hand joints, `valve`, `winch` in m), SENSOR_QOS: twin."""
TWIN_FAULT = "/twin/fault"
"""std_msgs/String (a YAML mapping, `Twin.inject`), EVENT_QOS: tests, operator -> twin."""
CLOCK = "/clock"
"""rosgraph_msgs/Clock, EVENT_QOS: sim -> every node with use_sim_time."""

# --- reset crane (crane node or sim) -----------------------------------------------------------
CRANE_RESET = "/crane/reset"
"""std_srvs/Trigger service: env -> crane."""
CRANE_STATE = "/crane/state"
"""std_msgs/String, LATCHED_HISTORY_QOS: crane -> anyone."""

# --- learning ---------------------------------------------------------------------------------
OBSERVATION = "/mopac/observation"
"""std_msgs/Float64MultiArray segments, STEP_QOS: env -> learner."""
ACTION = "/mopac/action"
"""std_msgs/Float64MultiArray segments, STEP_QOS: learner -> env."""
TRANSITION = "/mopac/transition"
"""std_msgs/Float64MultiArray segments, STEP_QOS: env -> learner, recorder."""
EPISODE = "/mopac/episode"
"""diagnostic_msgs/DiagnosticStatus, STEP_QOS: env -> anyone."""
LEARNER_STATUS = "/mopac/learner/status"
"""diagnostic_msgs/DiagnosticStatus, EVENT_QOS: learner -> env, anyone."""
SAVE = "/mopac/save"
"""std_srvs/Trigger service: operator -> learner (checkpoint now)."""

DIAGNOSTICS = "/diagnostics"
"""diagnostic_msgs/DiagnosticArray, EVENT_QOS: every node -> anyone."""
