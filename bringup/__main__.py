"""python -m bringup sim|real|twin|offline [--config FILE] [--set NODE.PARAM=VALUE ...]
                  [--run-dir DIR] [--domain ID] [--only NODE,... | --except NODE,...]
python -m bringup echo TOPIC [--once] [--count N] [--type pkg/msg/Type]
python -m bringup list
python -m bringup enable [--off] [--timeout S]

Starts a node graph from a profile (docs/bringup.md), inspects the running graph, or switches
the hand's torque on (or off) for the operator (docs/hardware.md).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys

from bringup.profiles import PROFILES, Profile, ProfileError, config_path, load_profile
from bringup.supervisor import Supervisor


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("echo", "list"):
        from bringup import echo  # imports rclpy; the supervisor does not need it

        return echo.main(argv)
    if argv and argv[0] == "enable":
        from bringup import enable

        return enable.main(argv[1:])
    parser = argparse.ArgumentParser(
        prog="python -m bringup", description="Start a MoPAC node graph from a profile.",
        epilog="Inspect a running graph: `python -m bringup echo TOPIC` (see echo --help) and "
               "`python -m bringup list`. Re-enable the hand after an e-stop: "
               "`python -m bringup enable` (see enable --help).")
    parser.add_argument("profile", nargs="?", choices=PROFILES,
                        help="profile; its file is bringup/config/PROFILE.yaml")
    parser.add_argument("--config", metavar="FILE", help="profile file instead of the default")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="NODE.PARAM=VALUE",
                        help="override a node's ROS parameter (value read as YAML), or a "
                             "setting: ros_domain_id, discovery_range, use_sim_time, run_dir, "
                             "shutdown_timeout; may be repeated")
    parser.add_argument("--domain", type=int, metavar="ID",
                        help="ROS_DOMAIN_ID of the graph (same as --set ros_domain_id=ID)")
    parser.add_argument("--run-dir", metavar="DIR",
                        help="run folder (default from the profile, runs/PROFILE-STAMP)")
    part = parser.add_mutually_exclusive_group()
    part.add_argument("--only", metavar="NODE,...", type=_names, default=[],
                      help="start only these nodes of the profile (a graph split over hosts: "
                           "e.g. --only learner on the workstation)")
    part.add_argument("--except", dest="exclude", metavar="NODE,...", type=_names, default=[],
                      help="start every node but these (e.g. --except learner on the robot PC)")
    parser.add_argument("--dry-run", action="store_true",
                        help="write the run folder's params files, print the commands, start "
                             "nothing")
    args = parser.parse_args(argv)
    if args.profile is None and args.config is None:
        parser.error("give a profile (sim, real, twin, offline) or --config FILE")
    try:
        domain = [] if args.domain is None else [f"ros_domain_id={args.domain}"]
        profile = load_profile(args.config or config_path(args.profile),
                               [*args.overrides, *domain], args.run_dir, only=args.only,
                               exclude=args.exclude)
    except ProfileError as e:
        print(f"bringup: error: {e}", file=sys.stderr)
        return 2
    missing = missing_modules(profile)
    if missing:
        level = "warning" if args.dry_run else "error"
        print(f"bringup: {level}: profile {profile.name}: no such module for "
              f"{', '.join(missing)}", file=sys.stderr)
        if not args.dry_run:
            return 2
    supervisor = Supervisor(profile)
    if args.dry_run:
        supervisor.prepare()
        for spec in profile.nodes:
            print(f"{spec.name}: {' '.join(supervisor.command(spec))}")
        print(f"run folder: {profile.run_dir}")
        return 0
    return supervisor.run()


def _names(text: str) -> list[str]:
    """`a,b` -> ["a", "b"] (node names of --only / --except)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected NODE[,NODE...]")
    return names


def missing_modules(profile: Profile) -> list[str]:
    """`name (module)` of every node whose `module` Python cannot find."""
    return [f"{n.name} ({n.module})" for n in profile.nodes
            if n.module is not None and not module_exists(n.module)]


def module_exists(module: str) -> bool:
    """True if `python -m module` would find it (imports its parent packages, not it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


if __name__ == "__main__":
    sys.exit(main())
