"""Bringup profiles: the YAML that lists a graph's processes, `--set` overrides, params files.

ROS-free. A profile file looks like (every key but `nodes` optional; docs/bringup.md):

    profile: sim
    ros_domain_id: null           # null: the environment's ROS_DOMAIN_ID
    discovery_range: LOCALHOST    # ROS_AUTOMATIC_DISCOVERY_RANGE of every process
    use_sim_time: true            # given to every ROS node that does not set it itself
    run_dir: runs/sim-${stamp}    # shared by the nodes as ${run_dir}
    shutdown_timeout: 10.0        # s per shutdown stage before SIGTERM, again before SIGKILL
    exit_when: {node: learner, exits: true}
    elsewhere: []                 # nodes of the graph other hosts run (--only / --except)
    env: {FASTRTPS_DEFAULT_PROFILES_FILE: ${repo}/apriltag_tracker/config/fastdds_large_images.xml}
    nodes:
      - name: sim
        module: mopac_ros.sim     # python -m mopac_ros.sim --ros-args --params-file ...
        role: actuator
        critical: true
        parameters: {scene: valve, use_sim_time: false}
"""

from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(__file__).parent / "config"
NODE_PARAMETERS_FILE = Path(__file__).parent / "node_parameters.yaml"
REPO_DIR = Path(__file__).resolve().parent.parent
"""`${repo}`: the folder holding the project's packages (the repository root of a checkout; of
an installed wheel, site-packages, where the packages' config files are installed too)."""
PROFILES = ("sim", "real", "offline", "sim_gaiting", "twin")

# Shutdown stages, first to last: the controller stops commanding, actuators make the hardware
# safe, the learner saves, sensors stop, the recorder logs all of it, and the hardware itself
# (the twin's emulated servos) goes last, after every node that talks to it.
SHUTDOWN_ORDER = ("controller", "actuator", "learning", "sensor", "recorder", "hardware")
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
GLOBAL_KEYS = ("ros_domain_id", "discovery_range", "use_sim_time", "run_dir", "shutdown_timeout")
_NODE_KEYS = {"name", "module", "command", "args", "ros", "parameters", "critical", "role", "env",
              "stop_timeout", "ready_file"}
_PROFILE_KEYS = {"profile", *GLOBAL_KEYS, "exit_when", "env", "nodes", "elsewhere"}
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_VAR = re.compile(r"\$\{([^}]*)\}")


class ProfileError(ValueError):
    """A profile file or an override that cannot be used; the message says what and where."""


@dataclass
class NodeSpec:
    """One process of the graph."""

    name: str
    """unique name: log prefix `[name]`, logs/NAME.log, params/NAME.yaml"""
    role: str
    """one of SHUTDOWN_ORDER; decides when it is stopped"""
    module: str | None = None
    """run as `python -m MODULE ARGS...` (exactly one of module, command)"""
    command: list[str] | None = None
    """run as this command line; never a ROS node with a params file"""
    args: list[str] = field(default_factory=list)
    """arguments after the module (before `--ros-args`)"""
    ros: bool = True
    """a ROS node: gets `--ros-args --params-file params/NAME.yaml`"""
    parameters: dict[str, Any] = field(default_factory=dict)
    """ROS parameters (`ros__parameters`); nested mappings give dotted names"""
    critical: bool = True
    """its death shuts the graph down and makes the exit code non-zero"""
    env: dict[str, str] = field(default_factory=dict)
    """extra environment variables of this process"""
    stop_timeout: float | None = None
    """s from SIGINT to SIGTERM (and SIGTERM to SIGKILL); None = the profile's shutdown_timeout"""
    ready_file: str | None = None
    """the next node starts once the node has made this file (e.g. the twin's ports are up)"""


@dataclass
class ExitWhen:
    """The main job's end: the graph shuts down when `node` exits (with code 0: success)."""

    node: str
    exits: bool = True


@dataclass
class Profile:
    """A graph: global settings and the nodes in start order."""

    name: str
    nodes: list[NodeSpec]
    ros_domain_id: int | None = None
    """None: the environment's ROS_DOMAIN_ID (or ROS's default, 0)"""
    discovery_range: str = "LOCALHOST"
    use_sim_time: bool = False
    run_dir: str = "runs/${profile}-${stamp}"
    shutdown_timeout: float = 10.0
    exit_when: ExitWhen | None = None
    env: dict[str, str] = field(default_factory=dict)
    elsewhere: tuple[str, ...] = ()
    """nodes of the profile another host runs (`--only` / `--except`: a graph split by host)"""

    def node(self, name: str) -> NodeSpec:
        for n in self.nodes:
            if n.name == name:
                return n
        raise ProfileError(f"no node {name!r} in profile {self.name!r} "
                           f"(nodes: {', '.join(n.name for n in self.nodes)})")

    def stop_timeout(self, node: NodeSpec) -> float:
        """s the supervisor waits after each stop signal to this node before the next."""
        return node.stop_timeout if node.stop_timeout is not None else self.shutdown_timeout

    def shutdown_stages(self) -> list[list[NodeSpec]]:
        """Nodes grouped by role in SHUTDOWN_ORDER, each stage in reverse start order."""
        stages = [[n for n in reversed(self.nodes) if n.role == role] for role in SHUTDOWN_ORDER]
        return [s for s in stages if s]


def select_nodes(profile: Profile, only: list[str] = (), exclude: list[str] = ()) -> Profile:
    """The part of a graph split over hosts that this host runs: the nodes named in `only`, or
    every node but those in `exclude` (`--only` / `--except`; node names as in the profile). A
    name the profile does not have is an error, as is a part without nodes. When the `exit_when`
    node runs elsewhere this part has no end of its own (it runs until stopped)."""
    if only and exclude:
        raise ProfileError("give --only or --except, not both")
    for name in (*only, *exclude):
        profile.node(name)
    keep = [n for n in profile.nodes if (n.name in only if only else n.name not in exclude)]
    if not keep:
        raise ProfileError(f"--except {','.join(exclude)} leaves no node of profile "
                           f"{profile.name!r} to start")
    gone = tuple(n.name for n in profile.nodes if n not in keep)
    exit_when = profile.exit_when
    if exit_when is not None and exit_when.node in gone:
        exit_when = None
    return replace(profile, nodes=keep, exit_when=exit_when,
                   elsewhere=(*profile.elsewhere, *gone))


def config_path(profile: str) -> Path:
    """The default profile file bringup/config/PROFILE.yaml."""
    return CONFIG_DIR / f"{profile}.yaml"


def load_profile(path: str | Path, overrides: list[str] = (), run_dir: str | None = None,
                 stamp: str | None = None, only: list[str] = (),
                 exclude: list[str] = ()) -> Profile:
    """Read a profile file, keep the part `only` / `exclude` select (select_nodes), apply
    `--set` overrides (to that part's nodes: one naming a node that runs elsewhere is an error),
    and resolve `${...}` in it.

    `run_dir` (from `--run-dir`) wins over the file and the overrides; relative paths are made
    absolute against the current directory. `stamp` defaults to the local time, YYYYmmdd-HHMMSS.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ProfileError(f"cannot read profile {path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ProfileError(f"{path}: not a text (UTF-8 YAML) file") from None
    except yaml.YAMLError as e:
        raise ProfileError(f"{path}: not valid YAML: {' '.join(str(e).split())}") from None
    profile = parse_profile(data, default_name=path.stem, where=str(path))
    if only or exclude:
        profile = select_nodes(profile, list(only), list(exclude))
    for item in overrides:
        profile = apply_override(profile, item)
    if run_dir is not None:
        profile.run_dir = run_dir
    profile = resolve(profile, stamp or time.strftime("%Y%m%d-%H%M%S"))
    for node in profile.nodes:  # every value must make a params file, before anything starts
        if node.ros:
            ros_parameters(profile, node)
    return profile


def parse_profile(data: Any, default_name: str = "profile", where: str = "profile") -> Profile:
    """A Profile from the parsed YAML mapping, with every field checked."""
    if not isinstance(data, dict):
        raise ProfileError(f"{where}: a profile is a mapping with a `nodes` list")
    _no_unknown(data, _PROFILE_KEYS, where)
    nodes_data = data.get("nodes")
    if not isinstance(nodes_data, list) or not nodes_data:
        raise ProfileError(f"{where}: `nodes` must be a non-empty list")
    nodes = [_parse_node(item, f"{where}: nodes[{i}]") for i, item in enumerate(nodes_data)]
    for n in nodes:
        check_parameters(n, flatten(n.parameters), f"{where}: node {n.name}")
    seen: set[str] = set()
    for n in nodes:
        if n.name in seen:
            raise ProfileError(f"{where}: two nodes are named {n.name!r}")
        seen.add(n.name)
    profile = Profile(name=str(data.get("profile") or default_name), nodes=nodes,
                      env=_str_map(data.get("env"), f"{where}: env"))
    for key in GLOBAL_KEYS:
        if key in data and data[key] is not None:
            profile = _set_global(profile, key, data[key], where)
    if data.get("exit_when") is not None:
        profile.exit_when = _parse_exit_when(data["exit_when"], profile, where)
    elsewhere = data.get("elsewhere") or []
    if not (isinstance(elsewhere, list) and all(isinstance(n, str) and _NAME.match(n)
                                                for n in elsewhere)) or seen & set(elsewhere):
        raise ProfileError(f"{where}: `elsewhere` lists the names of nodes other hosts run "
                           "(none of this profile's)")
    profile.elsewhere = tuple(elsewhere)
    return profile


def _parse_node(item: Any, where: str) -> NodeSpec:
    if not isinstance(item, dict):
        raise ProfileError(f"{where}: a node is a mapping (name, module or command, role, ...)")
    _no_unknown(item, _NODE_KEYS, where)
    name = item.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise ProfileError(f"{where}: `name` must be letters, digits and _ (got {name!r})")
    where = f"{where} ({name})"
    module, command = item.get("module"), item.get("command")
    if (module is None) == (command is None):
        raise ProfileError(f"{where}: give exactly one of `module` and `command`")
    if module is not None and not (isinstance(module, str) and module):
        raise ProfileError(f"{where}: `module` must be a dotted module name")
    if command is not None and not (isinstance(command, list) and command
                                    and all(isinstance(c, str) for c in command)):
        raise ProfileError(f"{where}: `command` must be a non-empty list of strings")
    role = item.get("role")
    if role not in SHUTDOWN_ORDER:
        raise ProfileError(f"{where}: `role` must be one of {', '.join(SHUTDOWN_ORDER)} "
                           f"(got {role!r})")
    ros = item.get("ros", module is not None)
    if not isinstance(ros, bool) or (ros and command is not None):
        raise ProfileError(f"{where}: `ros` is true or false, and only a module is a ROS node")
    parameters = item.get("parameters") or {}
    if not isinstance(parameters, dict):
        raise ProfileError(f"{where}: `parameters` must be a mapping")
    if parameters and not ros:
        raise ProfileError(f"{where}: only a ROS node takes `parameters`")
    args = item.get("args") or []
    if not isinstance(args, list):
        raise ProfileError(f"{where}: `args` must be a list")
    critical = item.get("critical", True)
    if not isinstance(critical, bool):
        raise ProfileError(f"{where}: `critical` must be true or false")
    stop_timeout = item.get("stop_timeout")
    if stop_timeout is not None:
        stop_timeout = _seconds(stop_timeout, f"{where}: stop_timeout")
    ready_file = item.get("ready_file")
    if ready_file is not None and not (isinstance(ready_file, str) and ready_file):
        raise ProfileError(f"{where}: `ready_file` must be a path")
    return NodeSpec(name=name, role=role, module=module, command=command,
                    args=[str(a) for a in args], ros=ros, parameters=dict(parameters),
                    critical=critical, env=_str_map(item.get("env"), f"{where}: env"),
                    stop_timeout=stop_timeout, ready_file=ready_file)


def _seconds(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
        raise ProfileError(f"{where} must be a positive number of seconds")
    return float(value)


def _parse_exit_when(data: Any, profile: Profile, where: str) -> ExitWhen:
    if not isinstance(data, dict) or set(data) - {"node", "exits"} or "node" not in data:
        raise ProfileError(f"{where}: exit_when is {{node: NAME, exits: true}}")
    if data.get("exits", True) is not True:
        raise ProfileError(f"{where}: exit_when supports only `exits: true`")
    profile.node(str(data["node"]))
    return ExitWhen(node=str(data["node"]))


def _set_global(profile: Profile, key: str, value: Any, where: str) -> Profile:
    if key == "ros_domain_id":
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or not 0 <= value <= 232):
            raise ProfileError(f"{where}: ros_domain_id must be an integer 0..232 or null")
    elif key == "discovery_range":
        value = str(value).upper()
        if value not in DISCOVERY_RANGES:
            raise ProfileError(f"{where}: discovery_range must be one of "
                               f"{', '.join(DISCOVERY_RANGES)}")
    elif key == "use_sim_time":
        if not isinstance(value, bool):
            raise ProfileError(f"{where}: use_sim_time must be true or false")
    elif key == "run_dir":
        if not isinstance(value, str) or not value:
            raise ProfileError(f"{where}: run_dir must be a path")
    elif key == "shutdown_timeout":
        value = _seconds(value, f"{where}: shutdown_timeout")
    return replace(profile, **{key: value})


def apply_override(profile: Profile, item: str) -> Profile:
    """Apply one `--set`: `NODE.PARAM=VALUE` (a ROS parameter; PARAM may be dotted) or
    `KEY=VALUE` for a global setting (GLOBAL_KEYS). VALUE is read as YAML: 3, 0.5, true,
    [1.0, 2.0], text."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ProfileError(f"--set {item!r}: expected NODE.PARAM=VALUE or SETTING=VALUE")
    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        raise ProfileError(f"--set {item!r}: the value is not valid YAML") from None
    if "." not in key:
        if key not in GLOBAL_KEYS:
            raise ProfileError(f"--set {item!r}: {key!r} has no NODE. prefix and is not a "
                               f"setting ({', '.join(GLOBAL_KEYS)})")
        return _set_global(profile, key, value, f"--set {item!r}")
    node_name, param = key.split(".", 1)
    if node_name in profile.elsewhere:
        raise ProfileError(f"--set {item!r}: {node_name} runs on another host (not in this "
                           "part of the graph); set it in that host's bringup")
    node = profile.node(node_name)
    if not node.ros:
        raise ProfileError(f"--set {item!r}: {node_name} is not a ROS node; it has no parameters")
    check_parameters(node, [param], f"--set {item!r}")
    parameters = {**flatten(node.parameters), param: value}  # replaces a nested spelling too
    nodes = [replace(n, parameters=parameters) if n is node else n for n in profile.nodes]
    return replace(profile, nodes=nodes)


@cache
def declared_parameters() -> dict[str, frozenset[str]]:
    """{module: the names of the ROS parameters it declares} of the project's nodes
    (NODE_PARAMETERS_FILE)."""
    data = yaml.safe_load(NODE_PARAMETERS_FILE.read_text(encoding="utf-8"))
    return {module: frozenset(names) for module, names in data.items()}


def check_parameters(node: NodeSpec, names: Any, where: str) -> None:
    """Raise ProfileError, listing the valid names, if one of `names` is not a parameter the
    node's module declares (a ROS node ignores one it does not declare). Modules other than the
    project's nodes (not in NODE_PARAMETERS_FILE) are not checked."""
    declared = declared_parameters().get(node.module)
    unknown = sorted(set(names) - declared) if declared is not None else []
    if unknown:
        raise ProfileError(f"{where}: {node.module} has no parameter {', '.join(unknown)}; "
                           f"its parameters: {', '.join(sorted(declared))}")


def flatten(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested parameter mappings as dotted names: {a: {b: 1}} -> {"a.b": 1}."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def resolve(profile: Profile, stamp: str) -> Profile:
    """Substitute ${profile}, ${stamp} and ${repo} (REPO_DIR) in run_dir (then made absolute),
    and these and ${run_dir} in parameters, args, commands, env values and ready files."""
    variables = {"profile": profile.name, "stamp": stamp, "repo": str(REPO_DIR)}
    run_dir = _substitute(profile.run_dir, variables, "run_dir")
    variables["run_dir"] = str(Path(os.path.expanduser(run_dir)).absolute())
    nodes = []
    for n in profile.nodes:
        def sub(value: Any, where: str = f"node {n.name}") -> Any:
            return _substitute(value, variables, where)

        nodes.append(replace(
            n, args=sub(n.args), command=None if n.command is None else sub(n.command),
            parameters={k: sub(v) for k, v in flatten(n.parameters).items()},
            env={k: sub(v) for k, v in n.env.items()},
            ready_file=None if n.ready_file is None else sub(n.ready_file)))
    env = {k: _substitute(v, variables, "env") for k, v in profile.env.items()}
    return replace(profile, run_dir=variables["run_dir"], nodes=nodes, env=env)


def _substitute(value: Any, variables: dict[str, str], where: str) -> Any:
    if isinstance(value, list):
        return [_substitute(v, variables, where) for v in value]
    if not isinstance(value, str):
        return value

    def one(match: re.Match) -> str:
        if match.group(1) not in variables:
            raise ProfileError(f"{where}: unknown ${{{match.group(1)}}} in {value!r} "
                               f"(known: {', '.join(sorted(variables))})")
        return variables[match.group(1)]

    return _VAR.sub(one, value)


def ros_parameters(profile: Profile, node: NodeSpec) -> dict[str, Any]:
    """The node's ROS parameters as written to its params file (flat dotted names).

    `use_sim_time` comes from the profile unless the node sets it. Lists must be non-empty and of
    one type (rcl's params parser rule); integers in a list of floats become floats.
    """
    params = flatten(node.parameters)
    params.setdefault("use_sim_time", profile.use_sim_time)
    for name, value in params.items():
        params[name] = _ros_value(value, f"node {node.name}: parameter {name}")
    return params


def _ros_value(value: Any, where: str) -> Any:
    if value is None:
        raise ProfileError(f"{where}: no value (null) cannot be given to ROS")
    if isinstance(value, (bool, int, float, str)):
        return value
    if not isinstance(value, list):
        raise ProfileError(f"{where}: {type(value).__name__} is not a ROS parameter type")
    if not value:
        raise ProfileError(f"{where}: an empty list cannot be given in a ROS params file; "
                           "leave the parameter out to keep the node's default")
    kinds = {bool if isinstance(v, bool) else type(v) for v in value}
    if kinds == {int, float}:
        return [float(v) for v in value]
    if len(kinds) != 1 or not kinds <= {bool, int, float, str}:
        raise ProfileError(f"{where}: a list must hold only booleans, integers, floats or "
                           f"strings, not a mix ({value!r})")
    return value


def params_document(profile: Profile, node: NodeSpec) -> str:
    """Text of the node's params file: `/**: ros__parameters:` (any node name matches), so
    `python -m MODULE --ros-args --params-file FILE` by hand gets the same parameters."""
    body = yaml.dump({"/**": {"ros__parameters": ros_parameters(profile, node)}},
                     Dumper=_ParamsDumper, sort_keys=False, width=1 << 30)
    return f"# written by bringup (profile {profile.name}, node {node.name})\n{body}"


class _ParamsDumper(yaml.SafeDumper):
    """Mappings in block style, lists inline: `tag_ids: [0, 1]`."""


_ParamsDumper.add_representer(
    list, lambda d, data: d.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True))


def _no_unknown(data: dict, known: set[str], where: str) -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        raise ProfileError(f"{where}: unknown key(s) {', '.join(map(str, unknown))} "
                           f"(known: {', '.join(sorted(known))})")


def _str_map(data: Any, where: str) -> dict[str, str]:
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ProfileError(f"{where}: must be a mapping of NAME: value")
    return {str(k): "" if v is None else str(v).lower() if isinstance(v, bool) else str(v)
            for k, v in data.items()}
