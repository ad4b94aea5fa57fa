import pytest

from drrl_core.controllers import weights


def test_loads_once_per_key_and_override_wins():
    calls = []

    def load():
        calls.append(1)
        return object()

    a = weights.cached("test-kind", "k1", load)
    assert weights.cached("test-kind", "k1", load) is a and len(calls) == 1
    assert weights.cached("test-kind", "k2", load) is not a and len(calls) == 2
    sentinel = object()
    with weights.override("test-kind", sentinel):
        assert weights.cached("test-kind", "k1", load) is sentinel
    assert weights.cached("test-kind", "k1", load) is a  # restored after the block


def test_a_failing_load_is_not_cached():
    state = {"n": 0}

    def load():
        state["n"] += 1
        if state["n"] == 1:
            raise OSError("weights file x.pt is corrupt")
        return "ok"

    with pytest.raises(OSError, match="x.pt"):
        weights.cached("test-flaky", "k", load)
    assert weights.cached("test-flaky", "k", load) == "ok"


def test_shipped_files_exist():
    for f in (weights.ESTIMATOR_FILE, weights.RESIDUAL_POLICY_FILE, weights.PMDC_SBSP_FILE,
              weights.PMDC_POLICY_FILE):  # fmt: skip
        assert f.is_file() and f.with_suffix(".json").is_file(), f
