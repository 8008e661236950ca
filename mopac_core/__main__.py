"""Command line: `python -m mopac_core train ...`, `python -m mopac_core plot RUN...`."""

from __future__ import annotations

import argparse
import sys

from mopac_core.config import ALGOS, AgentConfig, apply_override, preset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mopac_core", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    # defaults (None here) are TrainConfig's, so a resume can tell what was asked for
    train = sub.add_parser("train", help="train an agent on a Gymnasium task")
    train.add_argument("--env", help="Gymnasium id (default InvertedPendulum-v5)")
    train.add_argument("--algo", choices=ALGOS, help="(default mopac)")
    train.add_argument("--steps", type=int, help="total env steps (default 5000)")
    train.add_argument("--seed", type=int, help="(default 0)")
    train.add_argument("--out", default=None, help="run folder (default runs/ENV/ALGO/seedS)")
    train.add_argument("--eval-episodes", type=int, help="(default 5)")
    train.add_argument("--threads", type=int, help="torch threads (default 1)")
    train.add_argument("--device", help="torch device of training: cpu (default), cuda, cuda:N")
    train.add_argument("--snapshot-every", type=int, metavar="STEPS",
                       help="also keep the checkpoint every STEPS env steps as "
                            "RUN/checkpoint_STEPS.pt (a multiple of the epoch length)")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override an agent setting, e.g. --set updates_per_step=10 "
                            "--set mpr.num_samples=50 (repeatable)")
    train.add_argument("--resume", default=None, metavar="DIR",
                       help="continue the run in DIR (to --steps total if given; --threads, "
                            "--device and --snapshot-every may change too; any other option "
                            "given must match the checkpoint)")
    train.add_argument("--keep-checkpoint-settings", action="store_true",
                       help="with --resume: continue with the checkpoint's settings where the "
                            "options given differ (instead of refusing)")

    plot = sub.add_parser("plot", help="learning curves of run folders as a PNG")
    plot.add_argument("runs", nargs="+", help="run folders, or folders containing runs")
    plot.add_argument("--out", default="learning_curve.png")
    plot.add_argument("--metric", default="eval/return")

    args = parser.parse_args(argv)
    if args.command == "plot":
        from mopac_core.plot import plot_runs

        print(plot_runs(args.runs, args.out, args.metric))
        return 0

    from mopac_core.run_folder import RunFolderBusy
    from mopac_core.trainer import TrainConfig, Trainer

    for assignment in args.set:  # an unknown setting fails here, before anything is loaded
        try:
            apply_override(AgentConfig(), assignment)
        except KeyError as err:
            raise SystemExit(f"--set {err.args[0]}") from None
    given = {k: getattr(args, k) for k in ("env", "algo", "seed", "eval_episodes", "threads",
                                          "device", "snapshot_every")
             if getattr(args, k) is not None}
    if args.keep_checkpoint_settings and not args.resume:
        parser.error("--keep-checkpoint-settings applies to --resume only")
    if args.resume and args.out:
        parser.error("--out with --resume: a resumed run continues in its own folder")
    try:
        if args.resume:
            trainer = Trainer.resume(args.resume, args.steps, settings=given,
                                     overrides=args.set,
                                     keep_settings=args.keep_checkpoint_settings)
        else:
            cfg = TrainConfig(**given, **({} if args.steps is None else {"steps": args.steps}))
            cfg.out = args.out or f"runs/{cfg.env}/{cfg.algo}/seed{cfg.seed}"
            agent_cfg = preset(cfg.env, cfg.algo)
            for assignment in args.set:
                apply_override(agent_cfg, assignment)
            trainer = Trainer(cfg, agent_cfg)
    except ValueError as err:  # CheckpointError, or a setting this run cannot take
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"training {trainer.cfg.algo} on {trainer.cfg.env} for {trainer.cfg.steps} steps "
          f"-> {trainer.out}", flush=True)
    if hasattr(trainer.agent, "precision"):
        print(trainer.agent.precision, flush=True)
    try:
        trainer.run()
    except RunFolderBusy as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
