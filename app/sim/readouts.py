"""The runner's readings: the state, the statistics, the charts, the network and the belief.

A mixin of :class:`~app.sim.runner.LiveRunner`: each reading copies what it needs under the
step's lock (so it never sees half a step) and computes the rest outside it where it can.
"""

from __future__ import annotations

import numpy as np

from app.sim import network
from app.sim.history import Snapshot


class Readouts:
    """What the API and the view read from the runner."""

    def belief(self) -> dict:
        """What the agent believes now: the joints of its sample and estimate and the
        estimator's rollout (:mod:`app.sim.belief`), computed here, on demand (the view's rate)."""
        from app.sim.belief import rollout_tcp

        with self._lock:
            snap = self._latest
            sample = snap.record.sample
            r = rollout_tcp(self.loop.controller, sample, self.period_s, self.fk)
        return {
            "sample_q": np.asarray(sample.q).tolist(),
            "estimate_q": None if snap.estimate_q is None else snap.estimate_q.tolist(),
            "rollout_ee_m": None if r is None else r["tcp_m"].tolist(),
            "rollout_kind": None if r is None else r["kind"],
            "anchor_step": None if r is None else r["anchor_step"],
            "target_step": None if r is None else r["target_step"],
        }

    def snapshot(self) -> Snapshot:
        with self._lock:
            drag = self.cfg.leader_mode == "drag"
            target = self.recorder.replayed_target()  # in a replay, not the generator's
            if target is None:
                target = self.target.goal_m.copy() if drag else self.target.position_m
            recording, replay = self.recorder.status(self.paused)
            return self._latest.live(
                target_m=target,
                recording=recording,
                replay=replay,
                paused=self.paused,
                realtime_factor=0.0 if self.paused else float(self.realtime_factor),
                divergences=self.resets.total,
                last_divergence=self.resets.last,
                run_divergences=self.resets.run,
                compare=None if self._latest.compare is None else {
                    **self._latest.compare, "divergences": self.compare_resets.run},
            )  # fmt: skip

    def chart_data(self, max_points: int = 500):
        """(t s, error m, sample age ms, compare error m, fault) over the stats window,
        thinned to ``max_points`` (:meth:`History.chart`)."""
        with self._lock:
            return self.history.chart(max_points)

    def residual_chart_data(self, max_points: int = 500):
        """(t s, cancel Nm, learned Nm) per joint over the stats window
        (:meth:`History.residual_chart`): the view's residual time series."""
        with self._lock:
            return self.history.residual_chart(max_points)

    def network(self) -> dict:
        """The delay itself (:mod:`app.sim.network`): the held samples' ages over the stats
        window beside the configured delay, and the last 2 s of packets."""
        with self._lock:
            spec, period = self.cfg.loop.delay, self.period_s
            hist = network.age_histogram(self.history.ages_steps(), spec, period)
            packets = network.timeline(*self.history.packets(network.TIMELINE_S),
                                       now_s=self._latest.t_s, period_s=period)  # fmt: skip
            receiver, loss = self.cfg.loop.receiver, self.cfg.loop.loss
        return {"delay": spec.text, "configured": network.spec_text(spec), "receiver": receiver,
                "loss": loss, "window_s": network.TIMELINE_S, "histogram": hist,
                "packets": packets}  # fmt: skip

    def metrics(self) -> dict:
        """Mean / P95 / max error and sample age over the last 10 s, step cost, resets."""
        with self._lock:
            stats = self.history.stats()
            return {
                **stats,
                "realtime_factor": 0.0 if self.paused else float(self.realtime_factor),
                "controller": self.cfg.controller,
                "sim_speed": self.cfg.sim_speed,
                "paused": self.paused,
                "steps": self.total_steps,
                "t": self.t_s,
                # a replay's own clock (the readout shows it, not the loop's since its start)
                "replay_t_s": None
                if (rp := self.recorder.replay) is None
                else rp.i * rp.rec.period_s,
                "divergences": self.resets.total,
                "last_divergence": self.resets.last,
                "run_divergences": self.resets.run,
                "divergences_by_controller": dict(self.resets.by_controller),
                "injected_faults": [dict(f) for f in self.injected_faults],
                "compare": self.cfg.compare,
                "compare_divergences": self.compare_resets.total,
                "run_compare_divergences": self.compare_resets.run,
                "last_compare_divergence": self.compare_resets.last,
            }
