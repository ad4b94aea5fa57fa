"""Forward kinematics of one Panda's tool-centre point, for readers of joint states.

The loop knows where the leader's and follower's TCPs are; a joint configuration that is only
believed (the delayed sample the agent holds, its estimator's prediction) has no TCP until
someone computes it. This is that computation, on a model of its own so that it never
disturbs a simulation.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from drrl_core import panda


class TcpKinematics:
    """``tcp_m(q)``: the TCP position (m, base frame) of the Panda at joint positions ``q``."""

    def __init__(self):
        self.model = panda.arm_model(panda.PandaCfg(visual_meshes=False), actuated=False)
        self.data = mujoco.MjData(self.model)
        self._site = self.model.site(panda.TCP_SITE).id
        # One MjData shared by callers: the lock keeps one thread's q from another's result.
        self._lock = threading.Lock()

    def tcp_m(self, q: np.ndarray) -> np.ndarray:
        with self._lock:
            self.data.qpos[:] = q
            mujoco.mj_kinematics(self.model, self.data)
            return self.data.site_xpos[self._site].copy()
