"""bringup/node_parameters.yaml, which bringup checks profiles and `--set` against, is what the
nodes declare: every node module of the project started as a real process and asked over DDS
for its parameter names (rcl_interfaces/ListParameters)."""

from __future__ import annotations

import yaml
from rcl_interfaces.srv import ListParameters

from bringup.profiles import declared_parameters
from tests.ros_helpers import NodeProcess, RosProbe

# module: (ROS node name, the parameters it needs to start here)
NODES = {
    "openhand_driver.hand_driver": ("hand_driver", {"port": "emulated"}),
    "openhand_driver.valve_encoder": ("valve_encoder", {"port": "emulated"}),
    "reset_crane.crane": ("reset_crane", {"port": "emulated"}),
    "mopac_ros.sim": ("sim", {"render": False}),
    "mopac_ros.sim.twin_node": ("twin", {"render": False}),
    "apriltag_tracker.tracker": ("apriltag_tracker", {}),
    "mopac_ros.recorder": ("recorder", {"run_dir": "{tmp}/recording"}),
    "mopac_ros.learner": ("mopac_learner", {"run_dir": "{tmp}/learner"}),
    "mopac_ros.env": ("mopac_env", {}),
}


def test_the_registry_lists_every_node_module_and_what_it_declares(ros_domain_id, tmp_path):
    assert set(declared_parameters()) == set(NODES)
    procs = [NodeProcess(module, ros_domain_id,
                         {k: v.format(tmp=tmp_path) if isinstance(v, str) else v
                          for k, v in params.items()})
             for module, (_, params) in NODES.items()]
    try:
        with RosProbe(ros_domain_id) as probe:
            declared = {}
            for module, (node, _) in NODES.items():
                reply = probe.call(ListParameters, f"/{node}/list_parameters",
                                   ListParameters.Request(), timeout=120)
                declared[module] = sorted(reply.result.names)
    finally:
        outputs = {p.module: p.output() for p in procs}
        for p in procs:
            p.stop()
    expected = {module: sorted(names) for module, names in declared_parameters().items()}
    assert declared == expected, (
        "bringup/node_parameters.yaml differs from what the nodes declare; the nodes say:\n"
        + yaml.safe_dump(declared, default_flow_style=None, width=1 << 16)
        + "\n".join(f"--- {m}\n{o[-2000:]}" for m, o in outputs.items()))
