"""The dragging hand (drrl_core.hand): the tables' dragged path is its seed-0 draw, and a
training draw moves, rests, trembles in band and stays in the target's workspace."""

from pathlib import Path

import numpy as np

from drrl_core import hand
from drrl_core.operator import clamp_target
from drrl_core.references import from_csv
from drrl_core.timing import CONTROL_PERIOD_S

DRAGGED_CSV = Path(__file__).resolve().parents[1] / "results/references/operator-drag.csv"


def test_the_tables_dragged_path_is_the_seed_0_draw():
    t, x = hand.dragged_target(np.random.default_rng([0, 0x0DAC]), 60.0)
    ref = from_csv(DRAGGED_CSV)
    rows = np.loadtxt(DRAGGED_CSV, delimiter=",", skiprows=1)
    assert rows.shape == (len(t), 4) and ref.params["rows"] == len(t)
    np.testing.assert_allclose(rows[:, 0], t, atol=5e-4)  # written to 3 decimals
    np.testing.assert_allclose(rows[:, 1:], x, atol=5e-7)  # and 6


def test_a_training_draw_moves_rests_and_trembles_inside_the_workspace():
    rng = np.random.default_rng(5)
    ref = hand.random_drag(rng, duration_s=30.0)
    t = np.arange(int(30.0 / CONTROL_PERIOD_S)) * CONTROL_PERIOD_S
    x = ref.position_m(t)
    assert ref.ramp_s == 0.0 and np.allclose(x[0], x[1], atol=1e-4)  # starts at rest
    np.testing.assert_allclose(np.array([clamp_target(p) for p in x[::50]]), x[::50])
    # Half-second windows: the tremor alone spans under 12 mm (1-3 mm on each axis).
    w = x[: len(x) // 125 * 125].reshape(-1, 125, 3)
    spans = np.linalg.norm(w.max(axis=1) - w.min(axis=1), axis=1)
    assert spans.max() > 0.05  # it moves
    assert np.mean(spans < 0.012) > 0.1  # and rests
    # The tremor: the target's spectrum above 5 Hz peaks at 8-12 Hz.
    spec = np.abs(np.fft.rfft(x[:, 0] - x[:, 0].mean()))
    f = np.fft.rfftfreq(len(x), CONTROL_PERIOD_S)
    band = f > 5.0
    assert 8.0 <= f[band][np.argmax(spec[band])] <= 12.0


def test_draws_differ_by_seed():
    a = hand.random_drag(np.random.default_rng(1)).position_m(np.array([5.0, 10.0]))
    b = hand.random_drag(np.random.default_rng(2)).position_m(np.array([5.0, 10.0]))
    assert not np.allclose(a, b)
