import os
import signal

import pytest

from drrl_core import parallel
from drrl_core.parallel import Task, run_tasks


def square(x):
    return x * x


def die_once(marker: str, x):
    """Kill this worker the first time (as an OOM kill would), then work."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def always_die():
    os.kill(os.getpid(), signal.SIGKILL)


def raises():
    raise ValueError("bad reference")


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_outcomes_come_back_in_task_order(workers):
    seen = []
    out = run_tasks([Task(str(i), square, (i,)) for i in range(7)], workers=workers,
                    on_done=lambda o: seen.append(o.key))  # fmt: skip
    assert [o.value for o in out] == [i * i for i in range(7)]
    assert sorted(seen) == sorted(str(i) for i in range(7))


def test_a_killed_worker_is_retried_once_then_reported(tmp_path):
    marker = str(tmp_path / "died")
    tasks = [Task("a", square, (3,)), Task("flaky", die_once, (marker, 5)),
             Task("dead", always_die), Task("b", square, (4,))]  # fmt: skip
    out = run_tasks(tasks, workers=2, retries=1)
    assert [o.key for o in out] == ["a", "flaky", "dead", "b"]
    assert out[0].value == 9 and out[3].value == 16
    assert out[1].ok and out[1].value == 5 and out[1].attempts == 2
    assert not out[2].ok and "worker died" in out[2].error and out[2].attempts == 2


def test_an_exception_is_reported_not_retried():
    for workers in (1, 2):
        out = run_tasks([Task("x", raises), Task("y", square, (2,))], workers=workers)
        assert "ValueError: bad reference" in out[0].error and out[0].attempts == 1
        assert out[1].value == 4


def test_no_worker_outlives_an_interrupt(tmp_path):
    def stop(outcome):
        raise KeyboardInterrupt

    tasks = [Task(str(i), square, (i,)) for i in range(4)]
    with pytest.raises(KeyboardInterrupt):
        run_tasks(tasks, workers=2, on_done=stop)
    import multiprocessing as mp

    assert not mp.active_children()


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="workers"):
        run_tasks([], workers=0)
    with pytest.raises(ValueError, match="retries"):
        run_tasks([], retries=-1)


def test_missing_ray_names_the_extra(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_ray(name, *a, **kw):
        if name == "ray":
            raise ImportError("no ray")
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(RuntimeError, match=r'pip install -e "\.\[ray\]"'):
        parallel.run_tasks([Task("x", square, (1,))], ray="")
