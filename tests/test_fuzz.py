"""Property-based fuzzing of the playground API: no request makes it answer 5xx or stop
stepping (issue 7). Reduced size here; ``DRRL_FUZZ_EXAMPLES`` raises it."""

import math
import os
import time

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.sim.runner import LiveRunner
from app.web.server import create_app

EXAMPLES = int(os.environ.get("DRRL_FUZZ_EXAMPLES", "60"))
CONFIG_KEYS = ["controller", "state_delay_ms", "delay", "obs_delay_ms", "action_delay_ms",
               "loss", "receiver", "leader_mode", "speed", "follower_predictor",
               "natural_freq_rad_s", "faults", "bogus"]  # fmt: skip

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=40),
    st.sampled_from(["paper-low", "uniform:200:100", "trace:../../etc/passwd", "constant:-1",
                     "normal:1e308:1", "pd", "oracle-ahead", "resample", "drag", "nan",
                     "model", "none"]),
)  # fmt: skip
values = st.recursive(scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(
    st.text(max_size=8), c, max_size=3), max_leaves=6)  # fmt: skip
config_bodies = st.dictionaries(st.sampled_from(CONFIG_KEYS), values, max_size=4)
target_bodies = st.one_of(
    st.fixed_dictionaries(
        {"position": st.lists(st.floats(allow_nan=True), min_size=0, max_size=5)}
    ),  # fmt: skip
    values,
)


@pytest.fixture(scope="module")
def live():
    runner = LiveRunner()
    runner.start()
    with TestClient(create_app(runner, viser_port=18081)) as client:
        yield runner, client
    runner.stop()


def _json(x):
    # Starlette's client cannot send NaN in strict JSON: send such bodies as raw text.
    import json

    return json.dumps(x, allow_nan=True)


FUZZ = settings(max_examples=EXAMPLES, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])  # fmt: skip


@FUZZ
@given(body=config_bodies)
def test_config_never_5xx(live, body):
    _, client = live
    r = client.put("/api/config", content=_json(body), headers={"content-type": "application/json"})
    assert r.status_code in (200, 422), r.text


@FUZZ
@given(body=target_bodies)
def test_target_never_5xx(live, body):
    _, client = live
    r = client.post(
        "/api/target", content=_json(body), headers={"content-type": "application/json"}
    )
    assert r.status_code in (200, 422), r.text


@FUZZ
@given(path=st.sampled_from(["/api/pause", "/api/step", "/api/reset"]), body=values)
def test_other_mutations_never_5xx(live, path, body):
    _, client = live
    r = client.post(path, content=_json(body), headers={"content-type": "application/json"})
    assert r.status_code < 500, r.text


def test_still_stepping_after_the_fuzz(live):
    runner, client = live
    client.post("/api/pause", json={"paused": False})
    t0 = client.get("/api/state").json()["t"]
    time.sleep(0.5)
    s = client.get("/api/state").json()
    assert s["t"] > t0 and math.isfinite(s["error_m"])
