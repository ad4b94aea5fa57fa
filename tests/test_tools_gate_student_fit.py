"""tools/gate_student_fit.py: its table is its own results file's, and what the docs say of
it (the shared net fits the wrist's label off the plants that move it) holds there."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("gate_student_fit",
                                                  ROOT / "tools/gate_student_fit.py")  # fmt: skip
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_student_fit_table_is_its_results_file():
    fit = _tool()
    folder = ROOT / "results/residual-gate/student-fit"
    data = json.loads((folder / "results.json").read_text())
    assert fit.markdown(data["rows"]) == (folder / "results.md").read_text()
    assert [r["student"] for r in data["rows"]] == list(fit.STUDENTS)
    rows = {r["student"]: r for r in data["rows"]}
    # docs/residual.md: the dense net and the unscaled shared one leave most of
    # links:0.2:1's label, the shared one with the step scaled a quarter; on a plant the
    # cancel spans each is above 1.
    links = {k: r["links:0.2:1"] for k, r in rows.items()}
    assert min(links["mlp"], links["per-joint, unscaled"]) > 0.5 > 0.3 > links["per-joint"]
    assert all(r["payload:1.0"] > 1.0 for r in rows.values())


def test_the_relative_error_is_zero_for_the_label_and_one_for_no_share():
    import numpy as np
    import torch

    fit = _tool()
    rng = np.random.default_rng(0)
    d = {"obs": rng.normal(size=(40, 18)).astype(np.float32),
         "gain": rng.normal(size=(40, 6)).astype(np.float32)}  # fmt: skip
    zero = torch.nn.Linear(18, 6)
    torch.nn.init.zeros_(zero.weight)
    torch.nn.init.zeros_(zero.bias)
    d["label"] = 0.5 * d["gain"]
    assert abs(fit.relative_error(zero, d) - 1.0) < 1e-6
    half = torch.nn.Linear(18, 6)
    torch.nn.init.zeros_(half.weight)
    torch.nn.init.constant_(half.bias, float(np.arctanh(0.5)))
    assert fit.relative_error(half, d) < 1e-10
