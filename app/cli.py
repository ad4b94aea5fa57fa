"""``drrl``: the command line (eval, bench; serve and training commands as they land).

Every long run shows a progress bar on stderr; bad flags exit with status 2 and a message
naming the problem.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _eval_parser(sub) -> None:
    p = sub.add_parser("eval", help="run the benchmark grid and write results.json/.md + plots")
    p.add_argument(
        "--controller",
        nargs="+",
        default=["pd", "oracle-ahead", "extrapolate"],
        metavar="NAME",
        help="registered controller names (see --list)",
    )
    p.add_argument("--list", action="store_true", help="print the registered controllers")
    p.add_argument(
        "--delay",
        nargs="+",
        default=["paper-low", "paper-high", "paper-var"],
        metavar="SPEC",
        help="paper-low, paper-high, paper-var, none, constant:D, "
        "uniform:LO:HI, normal:MEAN:STD, trace:PATH (ms)",
    )
    p.add_argument(
        "--trajectory",
        default="lissajous",
        help="lissajous, figure8, circle:RADIUS_M:HZ or csv:PATH",
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--duration", type=float, default=50.0, help="trial length in s")
    p.add_argument("--receiver", choices=["resample", "newest"], default="resample")
    p.add_argument("--follower-predictor", choices=["model", "none"], default="model")
    p.add_argument("--action-delay", type=float, default=50.0, metavar="MS")
    p.add_argument("--obs-delay", type=float, default=50.0, metavar="MS")
    p.add_argument(
        "--loss",
        type=float,
        default=0.0,
        metavar="P",
        help="packet loss probability of the state channel",
    )
    p.add_argument(
        "--natural-freq",
        type=float,
        default=30.0,
        metavar="RAD_S",
        help="gains of the nominal law: Kp = w^2, Kd = 2w (default 30 rad/s)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="network fault, repeatable: outage:T:D, burst:T:D:P, spike:P:MS",
    )
    p.add_argument("--out", type=Path, default=Path("results"), metavar="DIR")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cmd_eval)


def _bench_parser(sub) -> None:
    p = sub.add_parser("bench", help="time the control step by part on one thread")
    p.add_argument("--controller", default="pd", metavar="NAME")
    p.add_argument("--steps", type=int, default=2500)
    p.add_argument("--warmup", type=int, default=250)
    p.add_argument("--json", type=Path, default=None, metavar="FILE")
    p.add_argument(
        "--serve",
        action="store_true",
        help="run the playground with one headless browser connected and report the "
        "real-time factor of every registered controller",
    )
    p.add_argument(
        "--duration", type=float, default=5.0, metavar="S", help="--serve: seconds per controller"
    )
    p.set_defaults(func=_cmd_bench)


def _serve_parser(sub) -> None:
    p = sub.add_parser("serve", help="the browser playground: FastAPI + viser, live")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback)")
    p.add_argument("--port", type=int, default=8000, help="web page and API port")
    p.add_argument("--viser-port", type=int, default=8080, help="3D view port")
    p.add_argument(
        "--token",
        default=None,
        help="required (>= 8 characters) to bind beyond "
        "loopback; every mutating API call must then send it as a Bearer token",
    )
    p.add_argument("--controller", default=None, metavar="NAME", help="initial controller")
    p.add_argument("--delay", default=None, metavar="SPEC", help="initial state delay spec")
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args, parser) -> int:
    from app.live import LiveCfg
    from app.server import ServeCfg, serve

    try:
        cfg = ServeCfg(host=args.host, port=args.port, viser_port=args.viser_port,
                       token=args.token)  # fmt: skip
        patch = {k: v for k, v in (("controller", args.controller), ("delay", args.delay)) if v}
        live = LiveCfg().patched(patch)
    except ValueError as e:
        parser.error(str(e))
    return serve(cfg, live)


def _train_estimator_parser(sub) -> None:
    p = sub.add_parser("train-estimator", help="train the LSTM leader-state estimator")
    p.add_argument("--preset", choices=["cpu", "paper"], default="cpu",
                   help="cpu: fits an hour on 2 cores (default); paper: Table 1 sizes")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("runs/estimator"), metavar="DIR")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--updates", type=int, default=None, help="override the preset's updates")
    p.add_argument("--max-wall-min", type=float, default=None, metavar="MIN")
    p.add_argument("--resume", action="store_true", help="continue from DIR/last.pt")
    p.add_argument("--ship", action="store_true",
                   help="copy the best weights to drrl_core/weights/ when done")  # fmt: skip
    p.set_defaults(func=_cmd_train_estimator)


def _trainer(module: str):
    """A subcommand that hands its arguments to ``module.cli_train``; a bad setting or a
    missing file exits with status 2 and the message."""

    def run(args, parser) -> int:
        import importlib

        try:
            return importlib.import_module(module).cli_train(args)
        except (ValueError, FileNotFoundError) as e:
            parser.error(str(e))

    return run


_cmd_train_estimator = _trainer("drrl_core.estimator_training")


def _train_residual_parser(sub) -> None:
    p = sub.add_parser("train-residual", help="train DR-RL's residual SAC policy (Sec. 3.2)")
    p.add_argument("--preset", choices=["cpu", "paper"], default="cpu",
                   help="cpu: fits the CPU budget here (default); paper: Table 1")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("runs/residual"), metavar="DIR")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=None, help="override the preset's budget")
    p.add_argument(
        "--max-wall-min",
        type=float,
        default=None,
        metavar="MIN",
        help="stop early (keeping the best policy) after this many minutes",
    )
    p.add_argument("--bound-nm", type=float, default=None, metavar="NM",
                   help="residual torque bound on joints 1-6 (default 1 Nm)")  # fmt: skip
    p.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.zip")
    p.add_argument("--ship", action="store_true",
                   help="copy the best policy to drrl_core/weights/ when done")  # fmt: skip
    p.set_defaults(func=_cmd_train_residual)


def _cmd_train_residual(args, parser) -> int:
    from dataclasses import replace

    from drrl_core.residual import ResidualCfg
    from drrl_core.residual_training import ResidualTrainCfg, ship, train

    try:
        cfg = ResidualTrainCfg.from_preset(args.preset, seed=args.seed)
        if args.steps is not None:
            cfg = replace(cfg, sac=replace(cfg.sac, total_steps=args.steps))
        if args.max_wall_min is not None:
            cfg = replace(cfg, sac=replace(cfg.sac, max_wall_s=60.0 * args.max_wall_min))
        if args.bound_nm is not None:
            cfg = replace(cfg, residual=ResidualCfg(bound_nm=(args.bound_nm,) * 6))
        summary = train(cfg, args.out, resume=args.resume)
    except (ValueError, FileNotFoundError) as e:
        parser.error(str(e))
    print(json.dumps(summary, indent=1))
    if args.ship:
        print(f"shipped {ship(args.out)}", file=sys.stderr)
    return 0


def _train_pmdc_parser(sub) -> None:
    p = sub.add_parser("train-pmdc", help="train the PMDC baseline: SBSP predictor, then SAC gains")
    p.add_argument("--out", type=Path, default=Path("runs/pmdc"), metavar="DIR")
    p.add_argument("--seed", type=int, default=10)
    p.add_argument("--steps", type=int, default=None, help="SAC environment steps (budget)")
    p.add_argument("--sbsp-updates", type=int, default=None, help="predictor fit updates")
    p.add_argument("--max-wall-min", type=float, default=None, metavar="MIN",
                   help="stop SAC (keeping the best policy) after this long")  # fmt: skip
    p.add_argument("--resume", action="store_true",
                   help="reuse DIR/pmdc_sbsp.pt, continue SAC from DIR/checkpoint.zip")  # fmt: skip
    p.add_argument("--ship", action="store_true",
                   help="copy predictor and best policy to drrl_core/weights/")  # fmt: skip
    p.set_defaults(func=_cmd_train_pmdc)


_cmd_train_pmdc = _trainer("drrl_core.pmdc_training")


def _loadtest_parser(sub) -> None:
    p = sub.add_parser("loadtest", help="the playground under load (loopback only), see README",
                       add_help=False)  # fmt: skip
    p.set_defaults(func=_cmd_loadtest)


def _cmd_loadtest(args, parser) -> int:
    from app.loadtest import main as loadtest_main

    return loadtest_main(args.rest)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drrl", description="DR-RL teleoperation under stochastic delays"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _eval_parser(sub)
    _bench_parser(sub)
    _serve_parser(sub)
    _train_estimator_parser(sub)
    _train_residual_parser(sub)
    _train_pmdc_parser(sub)
    _loadtest_parser(sub)
    return parser


def _cmd_eval(args, parser) -> int:
    from drrl_core.controllers import controller_names, get_spec

    if args.list:
        for name in controller_names():
            spec = get_spec(name)
            tag = " [privileged: reads the true leader]" if spec.privileged else ""
            print(f"{name:14s} {spec.description}{tag}")
        return 0
    from tqdm import tqdm

    from drrl_core.evaluate import EvalCfg, results_markdown, run_eval, write_results
    from drrl_core.plots import write_plots

    try:
        cfg = EvalCfg(
            controllers=tuple(args.controller),
            delays=tuple(args.delay),
            trajectory=args.trajectory,
            seeds=tuple(args.seeds),
            duration_s=args.duration,
            receiver=args.receiver,
            follower_predictor=args.follower_predictor,
            obs_delay_ms=args.obs_delay,
            action_delay_ms=args.action_delay,
            loss=args.loss,
            natural_freq_rad_s=args.natural_freq,
            faults=tuple(args.fault),
        )
        # Refuse a bad trajectory before any run starts.
        from drrl_core import references

        references.parse_trajectory(cfg.trajectory, cfg.seeds[0])
    except ValueError as e:
        parser.error(str(e))
    total = len(cfg.controllers) * len(cfg.delays) * len(cfg.seeds)
    bar = tqdm(total=total, desc="drrl eval", unit="run", file=sys.stderr)

    def on_trial(run):
        bar.set_postfix_str(f"{run['controller']} {run['delay']} s{run['seed']}")
        bar.update()

    try:
        results, traces = run_eval(cfg, on_trial)
    except ValueError as e:  # an unreachable reference, found while solving the IK
        bar.close()
        parser.error(str(e))
    bar.close()
    write_results(results, args.out)
    if not args.no_plots:
        write_plots(traces, cfg.delays, cfg.controllers, 0.004, args.out)
    print(results_markdown(results))
    print(f"wrote {args.out / 'results.json'}, {args.out / 'results.md'}", file=sys.stderr)
    return 0


def _cmd_bench(args, parser) -> int:
    if args.serve:
        return _cmd_bench_serve(args, parser)
    from drrl_core.bench import run_bench
    from drrl_core.controllers import get_spec

    try:
        get_spec(args.controller)
        if args.steps < 1 or args.warmup < 0:
            raise ValueError(
                f"--steps must be >= 1 and --warmup >= 0 ({args.steps}, {args.warmup})"
            )
    except ValueError as e:
        parser.error(str(e))
    out = run_bench(args.controller, args.steps, args.warmup)
    text = json.dumps(out, indent=1)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    print(text)
    return 0


def _cmd_bench_serve(args, parser) -> int:
    from app.bench_serve import run_serve_bench

    if not (0 < args.duration <= 600):
        parser.error(f"--duration must be in (0, 600] s, got {args.duration}")
    out = run_serve_bench(duration_s=args.duration)
    text = json.dumps(out, indent=1)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if rest and args.command != "loadtest":
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    args.rest = rest
    return args.func(args, parser)


if __name__ == "__main__":
    raise SystemExit(main())
