"""The soak's report form (a short real run) and its memory bookkeeping."""

import os

import pytest

from app.devtools.soak import SoakCfg, growth_after_mb, run_soak, tree_rss_mb


def test_rss_of_this_process_tree_is_counted():
    assert 20 < tree_rss_mb(os.getpid()) < 20_000
    assert tree_rss_mb(2**22 + 12345) == 0.0  # no such process


def test_growth_counts_only_after_the_first_minute():
    s = [{"t_s": 0, "rss_mb": 100}, {"t_s": 30, "rss_mb": 400}, {"t_s": 60, "rss_mb": 410},
         {"t_s": 90, "rss_mb": 430}, {"t_s": 120, "rss_mb": 420}]  # fmt: skip
    assert growth_after_mb(s) == 20.0
    assert growth_after_mb(s[:2]) == 0.0


def test_a_short_soak_reports_memory_resets_and_errors():
    r = run_soak(SoakCfg(minutes=0.15, clients=3, streams=1, config_period_s=0.5,
                         drag_period_s=0.2, sample_s=1.5))  # fmt: skip
    assert r["server_tracebacks"] == 0 and r["client_error_count"] == 0, r["client_errors"]
    assert set(r["status"]) == {"2xx"}, r["status"]
    assert len(r["samples"]) >= 4
    assert all(s["rss_mb"] > 50 for s in r["samples"])  # the API and the simulation process
    assert r["rtf_mean"] is not None and r["rtf_mean"] > 0  # a figure, not a target here
    assert r["stream_messages"] > 0
    # Every reset is counted per controller with its reason (pd, in the churn, diverges by
    # design; whether a predictor does under drags is the soak's finding, not asserted here).
    assert sum(r["resets"].values()) >= len(r["reset_events"])
    assert all(e["controller"] and e["reason"] for e in r["reset_events"])
    # ``ok`` is the acceptance: memory, tracebacks, 5xx and resets other than pd's.
    want = (r["rss_growth_after_1min_mb"] <= 50 and r["server_tracebacks"] == 0
            and "5xx" not in r["status"] and set(r["resets"]) <= {"pd"})  # fmt: skip
    assert r["ok"] == want


def test_soak_sizes_are_bounded():
    with pytest.raises(ValueError, match="minutes"):
        SoakCfg(minutes=1000)
