"""``drrl``: the command line: eval, bench, serve, the three training commands, loadtest.

Every subcommand turns its flags into the typed configs of ``drrl_core`` here (nothing in
``drrl_core`` reads argparse or prints).

Every long run shows a progress bar on stderr; bad flags exit with status 2 and a message
naming the problem.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from drrl_core.channel import PAPER_DELAYS, RECEIVERS
from drrl_core.loop import FOLLOWER_PREDICTORS

PLANT_HELP = ("the simulated follower (the agent's model stays nominal): nominal, sim2real, "
              "payload:KG, mass:SCALE, friction:SCALE, damping:SCALE, torque-noise:NM, "
              "sensor-noise:RAD, torque-lag:MS, random:KIND:LO:HI, joined by +")  # fmt: skip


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
        default=list(PAPER_DELAYS),
        metavar="SPEC",
        help="paper-low, paper-high, paper-var, none, constant:D, "
        "uniform:LO:HI, normal:MEAN:STD, trace:PATH (ms)",
    )
    p.add_argument(
        "--trajectory",
        default="lissajous",
        help="lissajous, figure8, jumps, circle:RADIUS_M:HZ, rest:X:Y:Z or csv:PATH",
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--duration", type=float, default=50.0, help="trial length in s")
    p.add_argument("--receiver", choices=RECEIVERS, default="resample")
    p.add_argument("--follower-predictor", choices=FOLLOWER_PREDICTORS, default="model")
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
    p.add_argument("--plant", nargs="+", default=["nominal"], metavar="SPEC", help=PLANT_HELP)
    p.add_argument("--out", type=Path, default=Path("results"), metavar="DIR")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    _add_scale_flags(p, "runs")
    p.set_defaults(func=_cmd_eval)


def _bench_parser(sub) -> None:
    p = sub.add_parser("bench", help="time the control step by part on one thread")
    p.add_argument("--controller", default="pd", metavar="NAME")
    p.add_argument("--steps", type=int, default=2500)
    p.add_argument("--warmup", type=int, default=250)
    p.add_argument("--json", type=Path, default=None, metavar="FILE")
    p.add_argument("--plant", default="nominal", metavar="SPEC", help=PLANT_HELP)
    p.add_argument(
        "--serve",
        action="store_true",
        help="run the playground with one headless browser connected and report the "
        "real-time factor of every registered controller",
    )
    p.add_argument(
        "--duration", type=float, default=5.0, metavar="S", help="--serve: seconds per controller"
    )
    p.add_argument("--window", type=float, default=5.0, metavar="S",
                   help="--serve: the real-time factor is also reported per window of S "
                   "seconds (the worst one is the target)")  # fmt: skip
    p.add_argument("--compare", default=None, metavar="NAME",
                   help="--serve: run an A/B compare follower with this controller beside "
                   "each one")  # fmt: skip
    p.add_argument("--belief", action="store_true",
                   help="--serve: draw the belief arms and the estimator's rollout")  # fmt: skip
    p.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                   help="--serve: only these controllers (default: every registered)")  # fmt: skip
    p.set_defaults(func=_cmd_bench)


def _serve_parser(sub) -> None:
    p = sub.add_parser("serve", help="the browser playground: FastAPI + viser, live")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback)")
    p.add_argument("--port", type=int, default=8000, help="web page and API port")
    p.add_argument("--viser-port", type=int, default=8080,
                   help="viser's port, on 127.0.0.1 only; the page reaches the view through "
                   "the API's port under /viser/")  # fmt: skip
    p.add_argument(
        "--token",
        default=None,
        help="required (>= 8 characters) to bind beyond loopback; every mutating API call "
        "must then send it as a Bearer token, and the 3D view asks for it once (/login)",
    )
    p.add_argument("--controller", default=None, metavar="NAME", help="initial controller")
    p.add_argument("--delay", default=None, metavar="SPEC", help="initial state delay spec")
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args, parser) -> int:
    from app.sim.config import LiveCfg
    from app.web.server import ServeCfg, serve

    try:
        cfg = ServeCfg(host=args.host, port=args.port, viser_port=args.viser_port,
                       token=args.token)  # fmt: skip
        patch = {k: v for k, v in (("controller", args.controller), ("delay", args.delay)) if v}
        live = LiveCfg().patched(patch)
    except ValueError as e:
        parser.error(str(e))
    return serve(cfg, live)


def _add_scale_flags(p, what: str) -> None:
    """Where the independent pieces of a command run: local processes or a Ray cluster."""
    from drrl_core.parallel import default_workers

    p.add_argument("--workers", type=int, default=default_workers(), metavar="N",
                   help=f"local processes for the {what} (default: the cores here; 1: "
                   "one after another in this process)")  # fmt: skip
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help=f"run the {what} as Ray tasks: on a local Ray instance, or on the "
                   "cluster at ADDRESS (ray://HOST:PORT or auto); needs the ray extra")  # fmt: skip


def _check_scale(args, parser) -> None:
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if args.ray is not None:
        import importlib.util

        from drrl_core.parallel import RAY_INSTALL_HINT

        if importlib.util.find_spec("ray") is None:
            parser.error(f"--ray needs Ray, which is not installed. {RAY_INSTALL_HINT}")


def _add_run_flags(p, what: str, out: str, seed: int | None, checkpoint: str) -> None:
    """The flags every training command shares: its folder, seed, wall stop, resume, ship."""
    p.add_argument("--out", type=Path, default=Path(out), metavar="DIR")
    p.add_argument("--seed", type=int, default=seed, help="seed of the whole run")
    p.add_argument("--max-wall-min", type=float, default=None, metavar="MIN",
                   help=f"stop early (keeping the best {what}) after MIN minutes")  # fmt: skip
    p.add_argument("--resume", action="store_true", help=f"continue from DIR/{checkpoint}")
    p.add_argument("--ship", action="store_true",
                   help=f"copy the best {what} to drrl_core/weights/ when done")  # fmt: skip
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="a sweep: one run per seed in DIR/seedS, in parallel (--workers, "
                   "--ray); --ship ships the seed with the best validation")  # fmt: skip
    _add_scale_flags(p, "seeds")


def _add_device_flag(p) -> None:
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                   help="where torch trains: auto picks a GPU when torch sees one, else "
                   "the CPU (default auto)")  # fmt: skip


def _train_estimator_parser(sub) -> None:
    p = sub.add_parser("train-estimator", help="train the LSTM leader-state estimator")
    p.add_argument("--preset", choices=["cpu", "paper"], default="cpu",
                   help="cpu: fits an hour on 2 cores (default); paper: Table 1 sizes")  # fmt: skip
    p.add_argument("--updates", type=int, default=None, help="override the preset's updates")
    _add_device_flag(p)
    _add_run_flags(p, "weights", "runs/estimator", None, "last.pt")
    p.set_defaults(func=_cmd_train_estimator)


def _train_residual_parser(sub) -> None:
    p = sub.add_parser("train-residual", help="train DR-RL's residual SAC policy (Sec. 3.2)")
    p.add_argument("--preset", choices=["cpu", "paper"], default="cpu",
                   help="cpu: fits the CPU budget here (default); paper: Table 1")  # fmt: skip
    p.add_argument("--steps", type=int, default=None, help="override the preset's budget")
    p.add_argument("--design", choices=["mismatch", "paper"], default="mismatch",
                   help="mismatch: observes the predictor's innovation, shifted and "
                   "normalised reward, randomised plants (default); paper: Sec. 3.2 as "
                   "first shipped")  # fmt: skip
    p.add_argument("--stage", choices=["bc", "sac"], default=None,
                   help="bc: a student regresses the privileged teacher, DAgger rounds "
                   "(the mismatch design's default); sac: SAC from a zero correction (the "
                   "paper design's)")  # fmt: skip
    p.add_argument(
        "--rounds", type=int, default=None, metavar="N", help="bc: DAgger rounds (default 8)"
    )
    p.add_argument("--init", type=Path, default=None, metavar="POLICY",
                   help="sac: fine-tune from this policy file (a bc stage's student): "
                   "critic burn-in, fixed exploration, a trust region toward it")  # fmt: skip
    p.add_argument("--bound-nm", type=float, default=None, metavar="NM",
                   help="residual torque bound on joints 1-6 (default: the design's)")  # fmt: skip
    p.add_argument("--plant", default=None, metavar="SPEC",
                   help=PLANT_HELP + " (per episode; default: the design's)")  # fmt: skip
    _add_device_flag(p)
    _add_run_flags(p, "policy", "runs/residual", 0, "checkpoint.zip")
    p.set_defaults(func=_cmd_train_residual)


def _train_pmdc_parser(sub) -> None:
    p = sub.add_parser("train-pmdc", help="train the PMDC baseline: SBSP predictor, then SAC gains")
    p.add_argument("--steps", type=int, default=None, help="SAC environment steps (budget)")
    p.add_argument("--sbsp-updates", type=int, default=None, help="predictor fit updates")
    p.add_argument("--plant", default=None, metavar="SPEC", help=PLANT_HELP + " (per episode)")
    _add_run_flags(p, "predictor and policy", "runs/pmdc", 10, "checkpoint.zip")
    p.set_defaults(func=_cmd_train_pmdc)


def _training(args, parser, module, cfg, train_one) -> int:
    """One run (``train_one()``) or, with ``--seeds``, a sweep of ``module.TRAINER`` over
    them; prints the summary and, with ``--ship``, copies the (best seed's) result into the
    package. A bad setting or a missing file exits with status 2 and the message."""
    from drrl_core.training import sweep

    run_dir = args.out
    try:
        if args.seeds:
            if args.resume:
                raise ValueError("--resume takes one run: --out DIR/seedS --seed S --resume")
            _check_scale(args, parser)
            summary = sweep.train_seeds(module.TRAINER, cfg, args.seeds, args.out,
                                        args.workers, args.ray)  # fmt: skip
            if summary["best_seed"] is None:
                raise ValueError(f"every seed failed: {json.dumps(summary['seeds'])}")
            run_dir = args.out / f"seed{summary['best_seed']}"
        else:
            summary = train_one()
    except (ValueError, FileNotFoundError) as e:
        parser.error(str(e))
    print(json.dumps(summary, indent=1))
    if args.ship:
        shipped = module.ship(run_dir)
        for path in shipped if isinstance(shipped, list) else [shipped]:
            print(f"shipped {path}", file=sys.stderr)
    return 0


def _cmd_train_estimator(args, parser) -> int:
    from tqdm import tqdm

    from drrl_core.training import estimator, run

    over = {k: v for k, v in (("seed", args.seed), ("updates", args.updates),
                              ("device", args.device),
                              ("max_wall_min", args.max_wall_min)) if v is not None}  # fmt: skip
    try:
        cfg = run.pick_preset(estimator.PRESETS, args.preset, **over)
    except ValueError as e:
        parser.error(str(e))

    def train():
        bar = tqdm(total=cfg.updates, desc="train-estimator", unit="upd", file=sys.stderr)
        if args.resume and (args.out / "last.pt").is_file():
            import torch

            bar.update(torch.load(args.out / "last.pt", weights_only=False)["update"])
        try:
            return estimator.train(cfg, args.out, resume=args.resume, log=bar.write, bar=bar)
        finally:
            bar.close()

    return _training(args, parser, estimator, cfg, train)


def _hidden_sizes(policy_file: Path) -> tuple[int, ...]:
    """The hidden layer sizes of a policy file (from the ``layers`` of its ``.json``)."""
    meta_file = policy_file.with_suffix(".json")
    try:
        layers = json.loads(meta_file.read_text())["layers"]
        return tuple(int(rows) for rows, _ in layers[:-1])
    except (OSError, KeyError, TypeError, ValueError) as e:
        raise ValueError(f"--init: {meta_file} does not name the policy's layers ({e})") from None


def _cmd_train_residual(args, parser) -> int:
    from dataclasses import replace

    from drrl_core.training import residual

    try:
        init = None
        if args.init is not None:
            if not args.init.is_file():
                raise ValueError(f"--init: no policy file at {args.init}")
            init = str(args.init)
        cfg = residual.ResidualTrainCfg.from_preset(
            args.preset, seed=args.seed, design=args.design, stage=args.stage, init_policy=init
        )
        sup = replace(cfg.supervised, device=args.device)
        if args.rounds is not None:
            sup = replace(sup, rounds=args.rounds)
        if args.max_wall_min is not None:
            sup = replace(sup, max_wall_s=60.0 * args.max_wall_min)
        cfg = replace(cfg, supervised=sup)
        sac = replace(cfg.sac, device=args.device)
        if init is not None:
            sac = replace(sac, net_arch=_hidden_sizes(args.init))  # the actor is the student
        if args.steps is not None:
            sac = replace(sac, total_steps=args.steps)
        if args.max_wall_min is not None:
            sac = replace(sac, max_wall_s=60.0 * args.max_wall_min)
        cfg = replace(cfg, sac=sac)
        if args.bound_nm is not None:
            cfg = replace(cfg, residual=replace(cfg.residual, bound_nm=(args.bound_nm,) * 6))
        if args.plant is not None:
            cfg = replace(cfg, episode=replace(cfg.episode, plant=args.plant))
    except ValueError as e:
        parser.error(str(e))
    return _training(args, parser, residual, cfg,
                     lambda: residual.train(cfg, args.out, resume=args.resume))  # fmt: skip


def _cmd_train_pmdc(args, parser) -> int:
    from dataclasses import replace

    from drrl_core.training import pmdc

    try:
        sac = pmdc.PRESETS["cpu"]
        if args.steps is not None:
            sac = replace(sac, total_steps=args.steps)
        if args.max_wall_min is not None:
            sac = replace(sac, max_wall_s=60.0 * args.max_wall_min)
        sbsp = pmdc.SBSPTrainCfg(
            **({} if args.sbsp_updates is None else {"updates": args.sbsp_updates})
        )
        cfg = pmdc.PMDCTrainCfg.make(seed=args.seed, sac=sac, sbsp=sbsp)
        if args.plant is not None:
            cfg = replace(cfg, episode=replace(cfg.episode, plant=args.plant))
    except ValueError as e:
        parser.error(str(e))
    return _training(args, parser, pmdc, cfg,
                     lambda: pmdc.train_pmdc(cfg, args.out, resume=args.resume))  # fmt: skip


def _loadtest_parser(sub) -> None:
    p = sub.add_parser("loadtest", help="the playground under load (loopback only), see README",
                       add_help=False)  # fmt: skip
    p.set_defaults(func=_cmd_loadtest)


def _cmd_loadtest(args, parser) -> int:
    from app.devtools.loadtest import main as loadtest_main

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
    from drrl_core.loop import LoopCfg
    from drrl_core.plots import write_plots

    try:
        loop = LoopCfg(
            receiver=args.receiver,
            follower_predictor=args.follower_predictor,
            obs_delay_ms=args.obs_delay,
            action_delay_ms=args.action_delay,
            loss=args.loss,
            natural_freq_rad_s=args.natural_freq,
            faults=tuple(args.fault),
        )
        cfg = EvalCfg(
            controllers=tuple(args.controller),
            delays=tuple(args.delay),
            trajectory=args.trajectory,
            seeds=tuple(args.seeds),
            duration_s=args.duration,
            loop=loop,
            plants=tuple(args.plant),
        )
        cfg.check()  # before any run starts
    except ValueError as e:
        parser.error(str(e))
    _check_scale(args, parser)
    total = len(cfg.controllers) * len(cfg.delays) * len(cfg.seeds)
    bar = tqdm(total=total, desc="drrl eval", unit="run", file=sys.stderr)

    def on_trial(run):
        bar.set_postfix_str(f"{run['controller']} {run['delay']} s{run['seed']}")
        bar.update()

    try:
        out = run_eval(cfg, on_trial, workers=args.workers, ray=args.ray, out_dir=args.out)
    except ValueError as e:  # an unreachable reference, found while solving the IK
        bar.close()
        parser.error(str(e))
    except KeyboardInterrupt:
        bar.close()
        print(
            f"\ninterrupted: every worker stopped; the {bar.n} finished runs are kept in "
            f"{args.out / '.runs'} and the same command finishes the rest",
            file=sys.stderr,
        )
        return 130
    bar.close()
    results, traces = out.results, out.traces
    if out.skipped:
        print(f"skipped {out.skipped} of {total} runs already in {args.out}", file=sys.stderr)
    for f in out.failed:
        print(f"FAILED {f['controller']} {f['delay']} seed {f['seed']} after {f['attempts']} "
              f"tries: {f['error']}", file=sys.stderr)  # fmt: skip
    write_results(results, args.out)
    if not args.no_plots:
        delays = [d.text for d in cfg.delays]
        write_plots(traces, delays, cfg.controllers, cfg.loop.period_s, args.out)
    print(results_markdown(results))
    print(f"wrote {args.out / 'results.json'}, {args.out / 'results.md'}", file=sys.stderr)
    return 1 if out.failed else 0


def _emit_json(obj: dict, path: Path | None) -> int:
    """Print ``obj`` as JSON, and write it to ``path`` too when one is given."""
    text = json.dumps(obj, indent=1)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
    print(text)
    return 0


def _cmd_bench(args, parser) -> int:
    if args.serve:
        return _cmd_bench_serve(args, parser)
    from drrl_core.bench import run_bench
    from drrl_core.controllers import get_spec
    from drrl_core.plants import parse_plant

    try:
        get_spec(args.controller)
        parse_plant(args.plant)
        if args.steps < 1 or args.warmup < 0:
            raise ValueError(
                f"--steps must be >= 1 and --warmup >= 0 ({args.steps}, {args.warmup})"
            )
    except ValueError as e:
        parser.error(str(e))
    out = run_bench(args.controller, args.steps, args.warmup, plant=args.plant)
    return _emit_json(out, args.json)


def _cmd_bench_serve(args, parser) -> int:
    from app.devtools.bench_serve import run_serve_bench

    if not (0 < args.duration <= 600):
        parser.error(f"--duration must be in (0, 600] s, got {args.duration}")
    if not (0 < args.window <= 600):
        parser.error(f"--window must be in (0, 600] s, got {args.window}")
    try:
        if args.controllers:
            from drrl_core.controllers import get_spec

            for name in args.controllers:
                get_spec(name)  # an unknown name exits 2 before the server starts
        out = run_serve_bench(duration_s=args.duration, compare=args.compare,
                              belief=args.belief, window_s=args.window,
                              controllers=tuple(args.controllers or ()) or None)  # fmt: skip
    except ValueError as e:
        parser.error(str(e))
    return _emit_json(out, args.json)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if rest and args.command != "loadtest":
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    args.rest = rest
    return args.func(args, parser)


if __name__ == "__main__":
    raise SystemExit(main())
