"""The load test in reduced size (issue 7): a real server in a child process, pollers,
WebSocket readers and a config changer on loopback. Its speed figure is reported, not
asserted (speed targets live in the benchmark); errors are asserted."""

import numpy as np
import pytest

from app.devtools.loadtest import LoadCfg, latency_summary, run_loadtest

LATENCY_KEYS = {"n", "p50_ms", "p99_ms", "max_ms"}


def test_reduced_load_has_no_error_no_traceback_and_reports_figures():
    r = run_loadtest(LoadCfg(clients=10, streams=2, duration_s=6.0, unloaded_s=2.0, spectators=2))
    assert set(r["status"]) == {"2xx"}, r["status"]  # every request succeeded
    assert r["server_tracebacks"] == 0
    assert r["client_error_count"] == 0, r["client_errors"]
    assert r["stream_messages"] > 0
    for k in ("rtf_unloaded", "rtf_loaded", "rtf_ratio"):
        assert r[k] > 0
    assert r["rtf_ratio"] == pytest.approx(r["rtf_loaded"] / r["rtf_unloaded"])
    state, config = r["state_latency"], r["config_latency"]
    assert set(state) == set(config) == LATENCY_KEYS
    assert state["n"] > 50 and config["n"] > 5  # config changes every 0.1 s for 6 s
    # Two watching pages: the view's frames throughout, the header's poll, no change taken.
    spec = r["spectators"]
    assert spec["n"] == 2 and spec["change_refused"] is True
    assert spec["view_frames_per_s"]["min"] > 0 and spec["state_latency"]["n"] > 10
    assert r["targets"]["spectator_change_refused"] is True
    # Each answered request is counted once in the status and once in its latency record.
    assert r["status"]["2xx"] == state["n"] + config["n"] + spec["state_latency"]["n"]
    for lat in (state, config):
        assert 0 < lat["p50_ms"] <= lat["max_ms"] < 5000  # under the request timeout
    # ``ok`` is the verdict on the targets too: never true with one of them missed.
    assert r["healthy"] is True
    assert r["ok"] is all(r["targets"].values())


def test_latency_figures_match_the_raw_samples():
    rng = np.random.default_rng(0)
    samples_s = list(rng.exponential(0.01, 1001))
    ms = sorted(1000.0 * x for x in samples_s)
    got = latency_summary(samples_s)
    assert got["n"] == 1001
    assert got["p50_ms"] == pytest.approx(ms[500])  # the median of 1001 samples
    assert got["p99_ms"] == pytest.approx(ms[990])  # rank 0.99 * 1000, no interpolation
    assert got["max_ms"] == pytest.approx(ms[-1])
    assert latency_summary([]) == {"n": 0}


def test_load_sizes_are_bounded():
    with pytest.raises(ValueError, match="clients"):
        LoadCfg(clients=10_000)
    with pytest.raises(ValueError, match="duration"):
        LoadCfg(duration_s=10_000)
    with pytest.raises(ValueError, match="spectators must be in"):
        LoadCfg(spectators=51)
