"""The residual's ablation rows: earlier stages' and designs' shipped policies, each on
the agent :mod:`drrl_core.controllers.residual` builds (registered after ``drrl``, in
``drrl eval --list``'s order)."""

from __future__ import annotations

from functools import partial

from drrl_core.controllers.registry import register
from drrl_core.controllers.residual import (
    BC_FILE,
    BC_SCALE_FILE,
    BC_SIZE_FILE,
    PAPER_FILE,
    SAC_FILE,
    policy_agent,
)

ROWS = (
    ("drrl-bc", BC_FILE, "ablation: the residual's supervised stage alone (the student of the "
     "privileged teacher, on its adaptive cancel)"),
    ("drrl-bc-size", BC_SIZE_FILE, "ablation: the previous supervised student, which outputs "
     "the friction's size (the plant action) instead of a multiple of the cancel's reading"),
    ("drrl-bc-scale", BC_SCALE_FILE, "ablation: the previous shipped student, a multiple of the "
     "adaptive cancel's friction reading, on the cancel it was trained with (one friction "
     "column, read on all seven joints)"),
    ("drrl-sac", SAC_FILE, "ablation: the residual's SAC stage from a zero correction on the "
     "disturbance-estimate cancel (the mismatch design's SAC run)"),
    ("drrl-paper", PAPER_FILE, "the paper's configuration: the LSTM estimator, the nominal law "
     "and a SAC residual torque (Eq. 5) with no hand-written cancel, SAC posed as the "
     "known-answer case, trained on the randomised plants"),
)  # fmt: skip
"""(name, policy file, description) of each row."""

for _name, _file, _what in ROWS:
    register(_name, _what, weights=("estimator.pt", _file))(partial(policy_agent, _name, _file))
