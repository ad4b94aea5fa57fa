"""Network faults injected into the running loop (``POST /api/faults``, the Faults tab).

A mixin of :class:`~app.sim.runner.LiveRunner`: the methods are the runner's own (``Runner``
and ``SimClient``'s forwarders name them on it); a replay applies recorded faults through the
same ``_inject`` and ``_clear_faults``, so that they happen as they did.
"""

from __future__ import annotations

from dataclasses import replace

from drrl_core.faults import parse_fault


class FaultInjection:
    """Faults on the state channel of the runner's loop, until it is rebuilt."""

    def inject_fault(self, spec: str) -> dict:
        """A network fault now: ``outage:T:D`` and ``burst:T:D:P`` start T s from now, a
        ``spike:P:MS`` holds until cleared (the specs of ``drrl eval --fault``). It lasts
        until the loop is rebuilt (a reset, or a change other than the network's delay, loss
        and receiver: ``LiveCfg.needs_new_loop``). Raises ``ValueError``."""
        self._refuse_in_replay("faults")
        return self._inject(spec)

    def _inject(self, spec: str) -> dict:
        fault = parse_fault(spec)
        with self._lock:
            loop_now_s = self.loop.step_index * self.period_s
            if fault.kind != "spike":
                fault = replace(fault, start_s=loop_now_s + fault.start_s)
            self.loop.channel.faults.add(fault)
            offset = self.t_s - loop_now_s  # loop time -> the playground's clock
            window = fault.window_s
            shown = None if window is None else [w + offset for w in window]
            event = {"spec": spec, "kind": fault.kind, "window_s": shown}
            self.injected_faults.append(event)
            self.recorder.event("fault", spec=spec)
        return event

    def clear_faults(self) -> None:
        """Drop every injected fault (a configured one stays)."""
        self._refuse_in_replay("faults")
        self._clear_faults()

    def _clear_faults(self) -> None:
        with self._lock:
            self.loop.channel.faults.clear_added()
            self.injected_faults.clear()
            self.recorder.event("clear_faults")
