"""The divergences of one follower (the main one, or the compare follower of an A/B run):
each one resets that follower, and is counted since the server started (monotonic: monitors
count on it), since the loop was last built (a change or a reset) and by controller."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class DivergenceLog:
    total: int = 0
    run: int = 0
    """Since the loop was last built."""
    last: dict | None = None
    """The latest: simulated time, controller, reason, wall time."""
    by_controller: dict[str, int] = field(default_factory=dict)

    def count(self, t_s: float, controller: str, reason: str) -> None:
        self.total += 1
        self.run += 1
        self.by_controller[controller] = self.by_controller.get(controller, 0) + 1
        self.last = {"t": t_s, "controller": controller, "reason": reason,
                     "wall_time": time.time()}  # fmt: skip
