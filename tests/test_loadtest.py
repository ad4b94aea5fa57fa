"""The load test in reduced size (issue 7): a real server in a child process, pollers,
WebSocket readers and a config changer on loopback. Its speed figure is reported, not
asserted (speed targets live in the benchmark); errors are asserted."""

import pytest

from app.loadtest import LoadCfg, run_loadtest


def test_reduced_load_has_no_5xx_no_traceback_and_reports_figures():
    r = run_loadtest(LoadCfg(clients=10, streams=2, duration_s=6.0, unloaded_s=2.0))
    assert r["status"].get("5xx", 0) == 0
    assert r["status"].get("2xx", 0) > 50
    assert r["server_tracebacks"] == 0
    assert r["client_error_count"] == 0, r["client_errors"]
    assert r["stream_messages"] > 0
    for k in ("rtf_unloaded", "rtf_loaded", "rtf_ratio"):
        assert r[k] > 0
    assert r["state_latency"]["p50_ms"] <= r["state_latency"]["p99_ms"]


def test_load_sizes_are_bounded():
    with pytest.raises(ValueError, match="clients"):
        LoadCfg(clients=10_000)
    with pytest.raises(ValueError, match="duration"):
        LoadCfg(duration_s=10_000)
