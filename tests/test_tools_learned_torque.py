"""tools/learned_torque.py: its statistics on a known answer, its table from its own results
file, and a short real run of a learned residual."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("learned_torque", ROOT / "tools/learned_torque.py")
tool = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tool)


def test_share_and_correlation_of_a_known_answer():
    """A learned torque half the teacher's on J1 and a constant offset on J2: share 0.5 and
    correlation 1 on J1; no correlation on J2 (the learned torque does not vary)."""
    rng = np.random.default_rng(0)
    teacher = rng.normal(size=(400, 6))
    learned = 0.5 * teacher
    learned[:, 1] = 2.0
    rows = tool.rows("p", [{"learned": learned, "teacher": teacher}])
    assert rows[0]["share"] == pytest.approx(0.5) and rows[0]["corr"] == pytest.approx(1.0)
    assert rows[1]["corr"] is None and rows[1]["learned_mean_nm"] == pytest.approx(2.0)
    assert rows[1]["learned_std_nm"] == pytest.approx(0.0)


def test_the_shipped_table_is_its_results_file():
    folder = ROOT / "results/paper-row/learned-torque"
    data = json.loads((folder / "results.json").read_text())
    assert tool.markdown(data["rows"]) == (folder / "results.md").read_text()


def test_a_short_run_reads_the_learned_part(tmp_path):
    """drrl-paper on a payload for 2 s: the learned torque is non-zero, and a controller with
    no learned part is refused by name."""
    out = tmp_path / "lt"
    assert tool.main(["drrl-paper", "--plant", "payload:1.0", "--seeds", "0", "--duration",
                      "2", "--workers", "1", "--out", str(out)]) == 0  # fmt: skip
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert len(rows) == 6 and max(abs(r["learned_mean_nm"]) for r in rows) > 0.5
    with pytest.raises(ValueError, match="drrl-nominal has no learned part"):
        tool.run("drrl-nominal", "nominal", 0, "paper-var", 1.5)
