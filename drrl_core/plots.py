"""Figures in the paper's spirit: error over time, the delay pattern, 3D paths (Fig. 3)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LEADER_COLOUR = "tab:red"
FOLLOWER_COLOUR = "tab:blue"


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _first_seed(traces: dict) -> int:
    return min(seed for (_, _, seed) in traces)


def error_over_time(traces: dict, delays, controllers, out: Path) -> Path:
    """One panel per delay setting, one line per controller (first seed)."""
    seed = _first_seed(traces)
    fig, axes = plt.subplots(len(delays), 1, figsize=(9, 2.6 * len(delays)), squeeze=False)
    for ax, delay in zip(axes[:, 0], delays, strict=False):
        for ctrl in controllers:
            tr = traces.get((ctrl, delay, seed))
            if tr is not None:
                ax.plot(tr.t_s, tr.error_m, lw=0.8, label=ctrl)
        ax.set_yscale("log")
        ax.set_ylim(bottom=1e-4)  # the first steps start from zero error
        ax.set_ylabel("||x_l - x_f|| (m)")
        ax.set_title(f"{delay}, seed {seed}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=7, ncol=4, loc="upper right")
    return _save(fig, out / "error_over_time.png")


def delay_pattern(traces: dict, delays, period_s: float, out: Path, window_s: float = 2.0):
    """Age of the held leader sample against its send time (the paper's delay figure).

    The channel depends only on the seed, so any controller's trial shows it; the longest one
    is used (a diverged trial stops early), over its last ``window_s`` seconds."""
    seed = _first_seed(traces)
    fig, axes = plt.subplots(1, len(delays), figsize=(4 * len(delays), 3), squeeze=False)
    for ax, delay in zip(axes[0], delays, strict=False):
        trials = [t for (_, d, s), t in traces.items() if d == delay and s == seed]
        if not trials:
            continue
        tr = max(trials, key=lambda t: len(t.t_s))
        sel = (tr.sent_step >= 0) & (tr.t_s >= tr.t_s[-1] - window_s)
        ax.scatter(
            tr.sent_step[sel] * period_s, tr.age_steps[sel] * period_s * 1000, s=2, alpha=0.5
        )
        ax.set_xlabel("sent at (s)")
        ax.set_ylabel("age when held (ms)")
        ax.set_title(delay, fontsize=9)
        ax.grid(alpha=0.3)
    return _save(fig, out / "delay_pattern.png")


def paths_3d(traces: dict, delay: str, controllers, out: Path, window_s: float = 10.0):
    """Leader (red) and follower (blue) TCP paths per controller, as the paper's Fig. 3."""
    seed = _first_seed(traces)
    ctrls = [c for c in controllers if (c, delay, seed) in traces]
    fig = plt.figure(figsize=(3.6 * max(len(ctrls), 1), 3.6))
    for i, ctrl in enumerate(ctrls):
        tr = traces[(ctrl, delay, seed)]
        sel = (tr.t_s > 2.0) & (tr.t_s < 2.0 + window_s)
        if not sel.any():
            sel = slice(None)
        ax = fig.add_subplot(1, len(ctrls), i + 1, projection="3d")
        lx, fx = tr.leader_x_m[sel], tr.follower_x_m[sel]
        ax.plot(*lx.T, color=LEADER_COLOUR, lw=1.0, label="leader")
        fx = np.where(np.abs(fx) < 5, fx, np.nan)  # a diverged follower stays on the page
        ax.plot(*fx.T, color=FOLLOWER_COLOUR, lw=0.8, label="follower")
        ax.set_title(f"{ctrl} ({delay})", fontsize=9)
        ax.tick_params(labelsize=6)
        if i == 0:
            ax.legend(fontsize=7)
    return _save(fig, out / "paths_3d.png")


def write_plots(traces: dict, delays, controllers, period_s: float, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [
        error_over_time(traces, delays, controllers, out),
        delay_pattern(traces, delays, period_s, out),
        paths_3d(traces, delays[0], controllers, out),
    ]
