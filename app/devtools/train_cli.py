"""The training commands of ``drrl`` (train-estimator, train-residual, train-pmdc) and the
flags they share with ``drrl eval``: where the pieces run (local processes or Ray), the run's
folder, seed and wall stop. Each turns its flags into the typed configs of
``drrl_core.training``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

PLANT_HELP = ("the simulated follower (the agent's model stays nominal): nominal, sim2real, "
              "sim2real-hard, payload:KG, mass:SCALE, friction:SCALE, damping:SCALE, "
              "torque-noise:NM, sensor-noise:RAD, torque-lag:MS, tilt:DEG[:AZIMUTH_DEG], "
              "links:FRAC:SEED, joint-friction:FRAC:SEED, gaz-friction[:SCALE], "
              "ripple:NM:PER_RAD, pickup:KG:T_S, random:KIND:LO:HI, joined by +")  # fmt: skip


def add_scale_flags(p, what: str) -> None:
    """Where the independent pieces of a command run: local processes or a Ray cluster."""
    from drrl_core.parallel import default_workers

    p.add_argument("--workers", type=int, default=default_workers(), metavar="N",
                   help=f"local processes for the {what} (default: the cores here; 1: "
                   "one after another in this process)")  # fmt: skip
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help=f"run the {what} as Ray tasks: on a local Ray instance, or on the "
                   "cluster at ADDRESS (ray://HOST:PORT or auto); needs the ray extra")  # fmt: skip


def check_scale(args, parser) -> None:
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if args.ray is not None:
        import importlib.util

        from drrl_core.parallel import RAY_INSTALL_HINT

        if importlib.util.find_spec("ray") is None:
            parser.error(f"--ray needs Ray, which is not installed. {RAY_INSTALL_HINT}")


def add_run_flags(p, what: str, out: str, seed: int | None, checkpoint: str) -> None:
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
    add_scale_flags(p, "seeds")


def add_device_flag(p) -> None:
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                   help="where torch trains: auto picks a GPU when torch sees one, else "
                   "the CPU (default auto)")  # fmt: skip


def train_estimator_parser(sub) -> None:
    p = sub.add_parser("train-estimator", help="train the LSTM leader-state estimator")
    p.add_argument("--preset", choices=["cpu", "paper"], default="cpu",
                   help="cpu: fits an hour on 2 cores (default); paper: Table 1 sizes")  # fmt: skip
    p.add_argument("--updates", type=int, default=None, help="override the preset's updates")
    p.add_argument("--read-weight", type=float, default=None, metavar="W",
                   help="share of the loss on the rollout steps deployment reads, in [0, 1] "
                   "(default 0: uniform over the rollout)")  # fmt: skip
    p.add_argument("--val-edge", action="store_true",
                   help="validate on the evaluation curve's speed too (a fourth reference) "
                   "and keep the best checkpoint by the mean over every reference")  # fmt: skip
    p.add_argument("--val-edge-draws", type=int, default=None, metavar="N",
                   help="with --val-edge: N draws of the fast reference (default 1)")  # fmt: skip
    p.add_argument("--kalman-inputs", action="store_true",
                   help="the network also reads the Kalman filter's acceleration at the "
                   "anchor (a new network: not a fine-tune of the shipped one)")  # fmt: skip
    p.add_argument("--bank-drag", type=int, default=None, metavar="N",
                   help="N paths of a hand dragging the gizmo in the IK bank (default 0: "
                   "the shipped weights' bank)")  # fmt: skip
    p.add_argument("--init", type=Path, default=None, metavar="WEIGHTS",
                   help="fine-tune from this estimator weights file (same network shape; "
                   "its normaliser is kept)")  # fmt: skip
    p.add_argument("--lr", type=float, default=None, help="override the preset's learning rate")
    p.add_argument("--teacher-decay", type=float, default=None, metavar="F",
                   help="per-update factor of the teacher-forcing probability (a fine-tune: "
                   "small, to roll out freely at once)")  # fmt: skip
    add_device_flag(p)
    add_run_flags(p, "weights", "runs/estimator", None, "last.pt")
    p.set_defaults(func=cmd_train_estimator)


def train_residual_parser(sub) -> None:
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
    p.add_argument("--student", choices=["scale", "room", "gate", "gate-memory"], default="scale",
                   help="bc: scale, a multiple of the adaptive cancel's friction reading on "
                   "the mismatch plants (default); room, a torque on the cancel, trained "
                   "also on tilted bases, perturbed links, ripple and per-joint friction; "
                   "gate, per joint the share of the step from the adaptive cancel to the "
                   "gated one, on the room's family; gate-memory, that gate observing also "
                   "the step's mean size over 2 s")  # fmt: skip
    p.add_argument("--student-net", choices=["mlp", "per-joint"], default=None,
                   help="bc: the student's network: mlp, one dense net (default); per-joint, "
                   "one net shared by the joints, each reading its own features and every "
                   "joint's gate weight (needs --student gate or gate-memory)")  # fmt: skip
    p.add_argument("--warmup-steps", type=int, default=None, metavar="N",
                   help="control steps of each episode under the agent's own law before "
                   "the policy acts (default 500, 2 s)")  # fmt: skip
    p.add_argument("--init", type=Path, default=None, metavar="POLICY",
                   help="sac: fine-tune from this policy file (a bc stage's student): "
                   "critic burn-in, fixed exploration, a trust region toward it")  # fmt: skip
    p.add_argument("--bound-nm", type=float, default=None, metavar="NM",
                   help="residual torque bound on joints 1-6 (default: the design's)")  # fmt: skip
    p.add_argument("--plant", default=None, metavar="SPEC",
                   help=PLANT_HELP + " (per episode; specs joined by ' | ' are "
                   "alternatives, one drawn per episode; default: the design's)")  # fmt: skip
    p.add_argument("--actor-lr", type=float, default=None, metavar="LR",
                   help="sac: the actor's own learning rate (default: the preset's, or the "
                   "known-answer case's 3e-6)")  # fmt: skip
    p.add_argument("--explore-std", type=float, default=None, metavar="FRAC",
                   help="sac: the actor's exploration, a standard deviation as a fraction of "
                   "the bound (default: the preset's; the known-answer case's 0.2)")  # fmt: skip
    p.add_argument("--warmup-from-policy", action=argparse.BooleanOptionalAction, default=None,
                   help="sac: act with the policy before the first update instead of uniform "
                   "actions over the bound (default: the preset's)")  # fmt: skip
    p.add_argument("--critic-zero-init", action=argparse.BooleanOptionalAction, default=None,
                   help="sac: start the critics with zero weights on the action, so that "
                   "their action gradient starts at 0 (default: the preset's; the "
                   "known-answer case's is on)")  # fmt: skip
    p.add_argument("--reward-shift", type=int, default=None, metavar="N",
                   help="sac: store each transition with the state's reward N environment "
                   "steps (decisions) later, when its torque has acted (default: the "
                   "preset's; the known-answer case's 4)")  # fmt: skip
    p.add_argument("--freeze-obs-norm", type=int, default=None, metavar="N",
                   help="sac: stop updating the observation's running normalisation after N "
                   "environment steps (default: the preset's; never)")  # fmt: skip
    p.add_argument("--gradient-steps", type=int, default=None, metavar="N",
                   help="sac: critic and actor updates per environment step (default: the "
                   "preset's; 1)")  # fmt: skip
    p.add_argument("--paper-row", action="store_true",
                   help="instead: drrl-paper, the paper's configuration (no cancel) with SAC "
                   "posed as the known-answer case, on the randomised plants; --ship copies "
                   "it to drrl_core/weights/residual_paper.pt")  # fmt: skip
    p.add_argument("--action-cost", type=float, default=None, metavar="LAMBDA",
                   help="known-answer, paper-row: the reward's cost of the correction, "
                   "-LAMBDA mean(a^2) of its fraction of the bound (default: the mismatch "
                   "reward's 0.5)")  # fmt: skip
    p.add_argument("--observe-mismatch", action=argparse.BooleanOptionalAction, default=None,
                   help="paper-row: also observe the follower-side predictor's innovation "
                   "and disturbance estimate (default: on; --no-observe-mismatch: the "
                   "paper's observation alone)")  # fmt: skip
    p.add_argument("--known-answer", choices=["payload"], default=None, metavar="CASE",
                   help="instead: the known-answer benchmark of SAC (payload: a 1 kg payload, "
                   "no cancel; scored against the exact J^T m g on held-out episodes); with "
                   "--seeds, DIR gets the seeds' table and learning-curve figure")  # fmt: skip
    add_device_flag(p)
    add_run_flags(p, "policy", "runs/residual", 0, "checkpoint.zip")
    p.set_defaults(func=cmd_train_residual)


def train_pmdc_parser(sub) -> None:
    p = sub.add_parser("train-pmdc", help="train the PMDC baseline: SBSP predictor, then SAC gains")
    p.add_argument("--steps", type=int, default=None, help="SAC environment steps (budget)")
    p.add_argument("--sbsp-updates", type=int, default=None, help="predictor fit updates")
    p.add_argument("--plant", default=None, metavar="SPEC", help=PLANT_HELP + " (per episode)")
    add_run_flags(p, "predictor and policy", "runs/pmdc", 10, "checkpoint.zip")
    p.set_defaults(func=cmd_train_pmdc)


def training(args, parser, module, cfg, train_one) -> int:
    """One run (``train_one()``) or, with ``--seeds``, a sweep of ``module.TRAINER`` over
    them; prints the summary and, with ``--ship``, copies the (best seed's) result into the
    package. A bad setting or a missing file exits with status 2 and the message."""
    from drrl_core.training import sweep

    run_dir = args.out
    try:
        if args.seeds:
            if args.resume:
                raise ValueError("--resume takes one run: --out DIR/seedS --seed S --resume")
            check_scale(args, parser)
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


def cmd_train_estimator(args, parser) -> int:
    from tqdm import tqdm

    from drrl_core.training import estimator, run

    over = {k: v for k, v in (("seed", args.seed), ("updates", args.updates),
                              ("device", args.device), ("read_weight", args.read_weight),
                              ("max_wall_min", args.max_wall_min),
                              ("val_edge", args.val_edge or None), ("lr", args.lr),
                              ("val_edge_draws", args.val_edge_draws),
                              ("teacher_decay", args.teacher_decay),
                              ("bank_drag", args.bank_drag),
                              ("init", None if args.init is None else str(args.init)))
            if v is not None}  # fmt: skip
    if args.val_edge_draws is not None and not args.val_edge:
        parser.error("--val-edge-draws needs --val-edge")
    if args.init is not None and args.ray is not None:
        parser.error("--init reads a file on this machine, which Ray tasks are not sent: "
                     "fine-tune with local --workers")  # fmt: skip
    try:
        cfg = run.pick_preset(estimator.PRESETS, args.preset, **over)
        if args.kalman_inputs:
            cfg = replace(cfg, net=replace(cfg.net, kalman_inputs=True))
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

    return training(args, parser, estimator, cfg, train)


def hidden_sizes(policy_file: Path) -> tuple[int, ...]:
    """The hidden layer sizes of a policy file (from the ``layers`` of its ``.json``)."""
    meta_file = policy_file.with_suffix(".json")
    try:
        layers = json.loads(meta_file.read_text())["layers"]
        return tuple(int(rows) for rows, _ in layers[:-1])
    except (OSError, KeyError, TypeError, ValueError) as e:
        raise ValueError(f"--init: {meta_file} does not name the policy's layers ({e})") from None


def cmd_known_answer(args, parser) -> int:
    """``drrl train-residual --known-answer CASE``: one seed, or ``--seeds`` and their report."""
    from dataclasses import replace

    from drrl_core.training import known_answer

    given = [f for f, v in (("--init", args.init), ("--stage", args.stage), ("--ship", args.ship),
                            ("--bound-nm", args.bound_nm), ("--plant", args.plant),
                            ("--rounds", args.rounds),
                            ("--observe-mismatch", args.observe_mismatch is not None))
             if v]  # fmt: skip
    if given:
        parser.error(f"--known-answer fixes its own set-up: drop {', '.join(given)}")
    try:
        cfg = known_answer.KnownAnswerCfg(case=args.known_answer)
        cfg = _with_action_cost(cfg, args.action_cost)
        sac = replace(cfg.sac, seed=args.seed, device=args.device)
        cfg = replace(cfg, sac=_sac_budget(sac, args))
    except ValueError as e:
        parser.error(str(e))
    rc = training(args, parser, known_answer, cfg,
                  lambda: known_answer.train(cfg, args.out, resume=args.resume))  # fmt: skip
    if args.seeds:
        from drrl_core.training.known_answer_report import report

        res = report([args.out / f"seed{s}" for s in args.seeds], args.out)
        print(f"{res['seeds_meeting_target']} of {len(args.seeds)} seeds closed at least "
              f"{100 * res['target_gap_closed']:.0f} % of the gap: {args.out}/results.md",
              file=sys.stderr)  # fmt: skip
    return rc


def cmd_paper_row(args, parser) -> int:
    """``drrl train-residual --paper-row``: drrl-paper's SAC run (one seed, or ``--seeds``)."""
    from dataclasses import replace

    from drrl_core.training import paper_row

    given = [f for f, v in (("--init", args.init), ("--stage", args.stage),
                            ("--bound-nm", args.bound_nm), ("--rounds", args.rounds),
                            ("--known-answer", args.known_answer)) if v]  # fmt: skip
    if given:
        parser.error(f"--paper-row fixes its own set-up: drop {', '.join(given)}")
    try:
        cfg = _with_action_cost(paper_row.PaperRowCfg(), args.action_cost)
        if args.plant is not None:
            cfg = replace(cfg, plants=args.plant)
        if args.observe_mismatch is not None:
            observe = args.observe_mismatch
            cfg = replace(cfg, residual=replace(cfg.residual, observe_mismatch=observe))
        sac = replace(cfg.sac, seed=args.seed, device=args.device)
        cfg = replace(cfg, sac=_sac_budget(sac, args))
    except ValueError as e:
        parser.error(str(e))
    return training(args, parser, paper_row, cfg,
                    lambda: paper_row.train(cfg, args.out, resume=args.resume))  # fmt: skip


def cmd_train_residual(args, parser) -> int:
    from dataclasses import replace

    from drrl_core.training import residual

    if args.paper_row:
        return cmd_paper_row(args, parser)
    if args.known_answer is not None:
        return cmd_known_answer(args, parser)
    if args.observe_mismatch is not None:
        parser.error("--observe-mismatch is for --paper-row (the mismatch design observes it)")
    if args.action_cost is not None:
        parser.error("--action-cost is for --known-answer and --paper-row")

    try:
        init = None
        if args.init is not None:
            if not args.init.is_file():
                raise ValueError(f"--init: no policy file at {args.init}")
            init = str(args.init)
        cfg = residual.ResidualTrainCfg.from_preset(
            args.preset, seed=args.seed, design=args.design, stage=args.stage,
            student=args.student, init_policy=init,
        )  # fmt: skip
        sup = replace(cfg.supervised, device=args.device)
        if args.rounds is not None:
            sup = replace(sup, rounds=args.rounds)
        if args.student_net is not None:
            sup = replace(sup, net=args.student_net)
        if args.max_wall_min is not None:
            sup = replace(sup, max_wall_s=60.0 * args.max_wall_min)
        cfg = replace(cfg, supervised=sup)
        sac = replace(cfg.sac, device=args.device)
        if init is not None:
            sac = replace(sac, net_arch=hidden_sizes(args.init))  # the actor is the student
        cfg = replace(cfg, sac=_sac_budget(sac, args))
        if args.bound_nm is not None:
            cfg = replace(cfg, residual=replace(cfg.residual, bound_nm=(args.bound_nm,) * 6))
        if args.plant is not None:
            cfg = replace(cfg, episode=replace(cfg.episode, plant=args.plant))
        if args.warmup_steps is not None:
            if args.warmup_steps < 0:
                raise ValueError(f"--warmup-steps must be >= 0, got {args.warmup_steps}")
            cfg = replace(cfg, episode=replace(cfg.episode, warmup_steps=args.warmup_steps))
    except ValueError as e:
        parser.error(str(e))
    return training(args, parser, residual, cfg,
                     lambda: residual.train(cfg, args.out, resume=args.resume))  # fmt: skip


def _with_action_cost(cfg, action_cost: float | None):
    """``cfg`` (a known-answer or paper-row config) with its reward's cost of the action."""
    from dataclasses import replace

    if action_cost is None:
        return cfg
    if not (math.isfinite(action_cost) and action_cost >= 0):
        raise ValueError(f"--action-cost must be a finite number >= 0, got {action_cost}")
    return replace(cfg, reward=replace(cfg.reward, lambda_a=action_cost))


def _sac_budget(sac, args):
    """A SAC config with the budget flags (``--steps``, ``--max-wall-min``) applied."""
    from dataclasses import replace

    if args.steps is not None:
        sac = replace(sac, total_steps=args.steps)
    if getattr(args, "actor_lr", None) is not None:
        sac = replace(sac, actor_lr=args.actor_lr)
    if getattr(args, "explore_std", None) is not None:
        if not 0 < args.explore_std <= 1:
            raise ValueError(f"--explore-std must be in (0, 1], got {args.explore_std}")
        sac = replace(sac, residual_start_log_std=math.log(args.explore_std))
    if getattr(args, "warmup_from_policy", None) is not None:
        sac = replace(sac, warmup_from_policy=args.warmup_from_policy)
    if getattr(args, "critic_zero_init", None) is not None:
        sac = replace(sac, critic_action_zero_init=args.critic_zero_init)
    if getattr(args, "reward_shift", None) is not None:
        sac = replace(sac, reward_shift_steps=args.reward_shift)
    if getattr(args, "freeze_obs_norm", None) is not None:
        sac = replace(sac, normalize_freeze_steps=args.freeze_obs_norm)
    if getattr(args, "gradient_steps", None) is not None:
        sac = replace(sac, gradient_steps=args.gradient_steps)
    if args.max_wall_min is not None:
        sac = replace(sac, max_wall_s=60.0 * args.max_wall_min)
    return sac


def cmd_train_pmdc(args, parser) -> int:
    from dataclasses import replace

    from drrl_core.training import pmdc

    try:
        sac = _sac_budget(pmdc.PRESETS["cpu"], args)
        sbsp = pmdc.SBSPTrainCfg(
            **({} if args.sbsp_updates is None else {"updates": args.sbsp_updates})
        )
        cfg = pmdc.PMDCTrainCfg.make(seed=args.seed, sac=sac, sbsp=sbsp)
        if args.plant is not None:
            cfg = replace(cfg, episode=replace(cfg.episode, plant=args.plant))
    except ValueError as e:
        parser.error(str(e))
    return training(args, parser, pmdc, cfg,
                     lambda: pmdc.train_pmdc(cfg, args.out, resume=args.resume))  # fmt: skip
