"""Command line: `python -m mopac_core train ...`, `python -m mopac_core plot RUN...`."""

from __future__ import annotations

import argparse
import sys

from mopac_core.config import ALGOS, apply_override, preset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mopac_core", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train an agent on a Gymnasium task")
    train.add_argument("--env", default="InvertedPendulum-v5")
    train.add_argument("--algo", default="mopac", choices=ALGOS)
    train.add_argument("--steps", type=int, default=5000, help="total env steps")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--out", default=None, help="run folder (default runs/ENV/ALGO/seedS)")
    train.add_argument("--eval-episodes", type=int, default=5)
    train.add_argument("--threads", type=int, default=1, help="torch threads")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override an agent setting, e.g. --set updates_per_step=10 "
                            "--set mpr.num_samples=50 (repeatable)")
    train.add_argument("--resume", default=None, metavar="DIR",
                       help="continue the run in DIR (to --steps total if given)")

    plot = sub.add_parser("plot", help="learning curves of run folders as a PNG")
    plot.add_argument("runs", nargs="+", help="run folders, or folders containing runs")
    plot.add_argument("--out", default="learning_curve.png")
    plot.add_argument("--metric", default="eval/return")

    bench = sub.add_parser("bench", add_help=False,
                           help="sample-efficiency study (python -m mopac_core bench tasks --help)")
    bench.add_argument("args", nargs=argparse.REMAINDER)

    args = parser.parse_args(argv)
    if args.command == "bench":
        from mopac_core.bench import main as bench_main

        return bench_main(args.args)
    if args.command == "plot":
        from mopac_core.plot import plot_runs

        print(plot_runs(args.runs, args.out, args.metric))
        return 0

    from mopac_core.trainer import TrainConfig, Trainer

    if args.resume:
        steps = args.steps if "--steps" in (argv or sys.argv) else None
        trainer = Trainer.resume(args.resume, steps)
    else:
        out = args.out or f"runs/{args.env}/{args.algo}/seed{args.seed}"
        cfg = TrainConfig(env=args.env, algo=args.algo, steps=args.steps, seed=args.seed,
                          out=out, eval_episodes=args.eval_episodes, threads=args.threads)
        agent_cfg = preset(args.env, args.algo)
        for assignment in args.set:
            try:
                apply_override(agent_cfg, assignment)
            except KeyError as err:
                raise SystemExit(f"--set {err.args[0]}") from None
        trainer = Trainer(cfg, agent_cfg)
    print(f"training {trainer.cfg.algo} on {trainer.cfg.env} for {trainer.cfg.steps} steps "
          f"-> {trainer.out}", flush=True)
    trainer.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
