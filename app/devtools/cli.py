"""``drrl``: the command line: eval, bench, serve, loadtest, and the three training commands
(their parsers in :mod:`app.devtools.train_cli`).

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

from app.devtools.train_cli import (
    PLANT_HELP,
    add_scale_flags,
    check_scale,
    train_estimator_parser,
    train_pmdc_parser,
    train_residual_parser,
)
from drrl_core.channel import PAPER_DELAYS, RECEIVERS
from drrl_core.loop import FOLLOWER_PREDICTORS

WEIGHTS_HELP = (
    "load the learned parts from DIR instead of the shipped ones: a training run's --out "
    "folder (its best.pt, best_policy.pt or pmdc_*.pt), a sweep's (its best seed) or a folder "
    "of weights files named as drrl_core/weights/'s; the parts DIR holds replace the shipped "
    "ones, the rest stay shipped"
)
"""``--weights`` of ``drrl eval`` and ``drrl serve``."""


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
    p.add_argument("--weights", type=Path, default=None, metavar="DIR", help=WEIGHTS_HELP)
    add_scale_flags(p, "runs")
    p.set_defaults(func=_cmd_eval)


def _bench_parser(sub) -> None:
    p = sub.add_parser("bench", help="time the control step by part on one thread")
    p.add_argument("--controller", default="pd", metavar="NAME")
    p.add_argument("--steps", type=int, default=2500)
    p.add_argument("--warmup", type=int, default=250)
    p.add_argument("--json", type=Path, default=None, metavar="FILE")
    p.add_argument("--plant", default="nominal", metavar="SPEC", help=PLANT_HELP)
    p.add_argument("--against", default=None, metavar="NAME",
                   help="also time this controller, a step of each in turn, and report "
                   "the ratio of the two steps (total_ratio)")  # fmt: skip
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
    p.add_argument("--data-dir", type=Path, default=None, metavar="DIR",
                   help="where finished recordings are saved (DIR/recordings/) and loaded "
                   "again at the next start (default $XDG_DATA_HOME/drrl, else "
                   "~/.local/share/drrl)")  # fmt: skip
    p.add_argument("--weights", type=Path, default=None, metavar="DIR",
                   help=WEIGHTS_HELP + " (without --controller: starts on a controller that "
                   "loads them)")  # fmt: skip
    p.add_argument(
        "--no-data-dir",
        action="store_true",
        help="keep recordings in memory only (lost when the server stops)",
    )
    # Defaults from app.sim.recording (not imported here: it loads the simulation).
    p.add_argument("--max-recordings", type=int, default=None, metavar="N",
                   help="recordings kept, in memory and in the data folder; the oldest is "
                   "dropped beyond, with a log line (default 8)")  # fmt: skip
    p.add_argument("--max-recording-s", type=float, default=None, metavar="S",
                   help="a recording stops itself after S simulated seconds, and an upload may "
                   "be at most that long (default 60; about 132 kB of memory a "
                   "second)")  # fmt: skip
    p.set_defaults(func=_cmd_serve)


def _recording_settings(args):
    from app.sim.recording import MAX_RECORDING_S, RECORDINGS_KEPT
    from app.sim.recording_files import RecordingSettings, default_data_dir

    if args.no_data_dir and args.data_dir is not None:
        raise ValueError("give --data-dir or --no-data-dir, not both")
    data_dir = None if args.no_data_dir else (args.data_dir or default_data_dir())
    kept, max_s = args.max_recordings, args.max_recording_s
    return RecordingSettings(
        data_dir=data_dir,
        max_recordings=RECORDINGS_KEPT if kept is None else kept,
        max_recording_s=MAX_RECORDING_S if max_s is None else max_s,
    )


def _weight_set(args, parser, controllers: list[str] | None = None):
    """``--weights DIR`` read and checked (None without it): every controller of
    ``controllers`` (default: all) that loads one of its files is built on them, and a file
    that is missing or from another architecture exits 2 naming it."""
    if args.weights is None:
        return None, []
    from drrl_core.controllers import weights

    try:
        ws = weights.weight_set(args.weights)
        used = weights.check_set(ws, controllers)
    except ValueError as e:
        parser.error(str(e))
    if not used:
        every = weights.users(ws)
        parser.error(f"--weights {args.weights}: none of the controllers "
                     f"({', '.join(controllers or [])}) loads its files "
                     f"({', '.join(sorted(ws.files))}); these do: {', '.join(every)}")  # fmt: skip
    src = ", ".join(f"{n} <- {p}" for n, p in sorted(ws.files.items()))
    print(f"weights from {ws.dir} ({ws.what}): {src}; the rest shipped; used by "
          f"{', '.join(used)}", file=sys.stderr)  # fmt: skip
    return ws, used


def _cmd_serve(args, parser) -> int:
    from app.sim.config import LiveCfg
    from app.web.server import ServeCfg, serve

    ws, used = _weight_set(args, parser)
    try:
        cfg = ServeCfg(host=args.host, port=args.port, viser_port=args.viser_port,
                       token=args.token, recordings=_recording_settings(args),
                       weights=ws)  # fmt: skip
        controller = args.controller
        if controller is None and used:
            controller = "drrl" if "drrl" in used else used[0]
        patch = {k: v for k, v in (("controller", controller), ("delay", args.delay)) if v}
        live = LiveCfg().patched(patch)
    except ValueError as e:
        parser.error(str(e))
    return serve(cfg, live)


def _loadtest_parser(sub) -> None:
    p = sub.add_parser(
        "loadtest",
        add_help=False,
        help="the playground under load (loopback only; docs/robustness.md)",
    )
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
    train_estimator_parser(sub)
    train_residual_parser(sub)
    train_pmdc_parser(sub)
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
    from drrl_core.controllers import weights
    from drrl_core.evaluate import EvalCfg
    from drrl_core.loop import LoopCfg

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
    except ValueError as e:
        parser.error(str(e))
    ws, _ = _weight_set(args, parser, list(cfg.controllers))
    with weights.use_set(ws):  # every run, its identity and results.json's protocol
        return _run_eval(cfg, args, parser)


def _run_eval(cfg, args, parser) -> int:
    from tqdm import tqdm

    from drrl_core.evaluate import results_markdown, run_eval, write_results
    from drrl_core.plots import write_plots

    try:
        cfg.check()  # before any run starts (on --weights' files, with them)
    except ValueError as e:
        parser.error(str(e))
    check_scale(args, parser)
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
        if args.against is not None:
            get_spec(args.against)
        parse_plant(args.plant)
        if args.steps < 1 or args.warmup < 0:
            raise ValueError(
                f"--steps must be >= 1 and --warmup >= 0 ({args.steps}, {args.warmup})"
            )
    except ValueError as e:
        parser.error(str(e))
    out = run_bench(args.controller, args.steps, args.warmup, plant=args.plant,
                    against=args.against)  # fmt: skip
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
