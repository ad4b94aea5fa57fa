"""tools/gate_diagnosis.py: its table is its own results file's, for every plant and share
it names."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_gate_diagnosis_table_is_its_results_file():
    """tools/gate_diagnosis.py: results/residual-gate/diagnosis/results.md is its results
    file's, every plant and share it names is there, and the shares it reports are within
    the weights' range [0, 1]."""
    spec = importlib.util.spec_from_file_location("gate_diagnosis",
                                                  ROOT / "tools/gate_diagnosis.py")  # fmt: skip
    diag = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(diag)
    folder = ROOT / "results/residual-gate/diagnosis"
    data = json.loads((folder / "results.json").read_text())
    assert diag.markdown(data["weights"], data["shares"]) == (folder / "results.md").read_text()
    assert [r["plant"] for r in data["weights"]] == list(diag.PLANTS)
    assert [r["share_on"] for r in data["shares"]] == list(diag.SHARES)
    assert all(0.0 <= w <= 1.0 for r in data["weights"] for w in r["weight"])
