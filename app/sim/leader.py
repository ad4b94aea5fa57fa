"""The playground's leader: :class:`LiveLeader` with the derivatives of ``drrl eval``'s."""

from __future__ import annotations

from drrl_core.leader import LiveLeader


class PlaygroundLeader(LiveLeader):
    """:class:`LiveLeader` with the derivatives of ``drrl eval``'s leader: velocity and
    acceleration as central differences over the solved joints (``ik.solve_path``'s), one
    step more of look-ahead solved for them. A recorded run exported as a ``csv:``
    reference then gives ``drrl eval`` the very leader the playground had, and the same mean
    error to the digit; the backward differences of LiveLeader lag the velocity by half a
    step (0.1 to 1.5 mm of mean error on a 4 s recording)."""

    def advance(self, step: int) -> None:
        super().advance(step + 1)

    def state(self, step: int):
        k = self._known(step)
        if k + 1 > self._solved:  # not after advance(); kept for a caller that looks further
            return super().state(step)
        n, dt = self.n, self.period_s
        q, qn = self._q[k % n], self._q[(k + 1) % n]
        qp = q if k == 0 else self._q[(k - 1) % n]  # at rest before step 0, as solve_path
        return q.copy(), (qn - qp) / (2 * dt), (qn - 2 * q + qp) / dt**2
