"""Independent runs spread over local processes or a Ray cluster, with retries.

Every run of a sweep (an evaluation trial, a training seed) is a :class:`Task`: a picklable,
module-level function and its arguments. :func:`run_tasks` runs them

- inline, one after another (``workers=1``: the serial path, nothing forked);
- in up to ``workers`` forked processes, one process per task, so that a worker that dies
  (killed, out of memory, a segfault in a native library) is known by the task it held: that
  task is retried ``retries`` times in a fresh process, then reported as failed while the
  others go on. A Python exception inside a task is deterministic: it is reported at once,
  not retried. Forking shares what the parent already holds (solved IK paths, loaded weights)
  without copying it;
- as Ray tasks (``ray=ADDRESS`` or ``ray=""`` for a local instance), each holding everything it
  needs in its arguments (no shared file system assumed), retried by Ray when its worker dies.

Results come back through ``on_done`` as each task ends, and in task order from the call.
Ctrl-C stops every worker and returns nothing more; what finished was already handed over.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from typing import Any

from drrl_core.threads import limit_threads

RAY_INSTALL_HINT = 'Ray is an optional extra: pip install -e ".[ray]"'


@dataclass
class Task:
    """One independent run: ``fn(*args)``, named by ``key`` in reports."""

    key: str
    fn: Callable[..., Any]
    args: tuple = ()


@dataclass
class Outcome:
    """What came of a task: its value, or why it failed."""

    key: str
    value: Any = None
    error: str = ""
    attempts: int = 1

    @property
    def ok(self) -> bool:
        return not self.error


@dataclass
class _Running:
    index: int
    proc: Any
    conn: Any
    attempts: int


@dataclass
class _Pool:
    tasks: Sequence[Task]
    workers: int
    retries: int
    on_done: Callable[[Outcome], None]
    outcomes: dict[int, Outcome] = field(default_factory=dict)

    def run(self) -> None:
        ctx = mp.get_context("fork")
        queue = [(i, 1) for i in range(len(self.tasks))]
        queue.reverse()  # pop() from the end keeps task order
        running: list[_Running] = []
        try:
            while queue or running:
                while queue and len(running) < self.workers:
                    i, attempt = queue.pop()
                    parent, child = ctx.Pipe(duplex=False)
                    p = ctx.Process(target=_child, args=(self.tasks[i], child), daemon=True)
                    p.start()
                    child.close()
                    running.append(_Running(i, p, parent, attempt))
                ready = wait([r.conn for r in running] + [r.proc.sentinel for r in running])
                for r in [r for r in running if r.conn in ready or r.proc.sentinel in ready]:
                    msg = _receive(r.conn)
                    r.proc.join()
                    r.conn.close()
                    running.remove(r)
                    key = self.tasks[r.index].key
                    if msg is not None:
                        status, payload = msg
                        value, err = (payload, "") if status == "ok" else (None, payload)
                        self._done(r.index, Outcome(key, value, err, r.attempts))
                    elif r.attempts <= self.retries:
                        queue.append((r.index, r.attempts + 1))
                    else:
                        code = r.proc.exitcode
                        why = f"worker died (exit code {code}) on each of {r.attempts} tries"
                        self._done(r.index, Outcome(key, None, why, r.attempts))
        finally:
            for r in running:  # Ctrl-C or an error here: no worker outlives the call
                r.proc.kill()
                r.proc.join()
                r.conn.close()

    def _done(self, index: int, outcome: Outcome) -> None:
        self.outcomes[index] = outcome
        self.on_done(outcome)


def _child(task: Task, conn) -> None:
    limit_threads()  # one core a worker
    try:
        msg = ("ok", task.fn(*task.args))
    except BaseException:  # noqa: BLE001  (reported to the parent, never silently lost)
        msg = ("error", traceback.format_exc(limit=8).strip().splitlines()[-1])
    try:
        conn.send(msg)
    finally:
        conn.close()
    os._exit(0)  # skip the parent's atexit handlers and buffers (a forked copy)


def _receive(conn):
    try:
        return conn.recv() if conn.poll() else None
    except (EOFError, OSError):
        return None


def _ray_entry(fn: Callable[..., Any], args: tuple) -> Any:
    return fn(*args)


def _run_ray(tasks: Sequence[Task], address: str, retries: int,
             on_done: Callable[[Outcome], None]) -> list[Outcome]:  # fmt: skip
    try:
        import ray
    except ImportError:
        raise RuntimeError(f"--ray needs Ray, which is not installed. {RAY_INSTALL_HINT}") from None
    if not ray.is_initialized():
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=retries)(_ray_entry)
    refs = {remote.remote(t.fn, t.args): i for i, t in enumerate(tasks)}
    outcomes: dict[int, Outcome] = {}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        i = refs[done[0]]
        try:
            out = Outcome(tasks[i].key, ray.get(done[0]))
        except ray.exceptions.RayTaskError as e:  # an exception in the task: not retried
            out = Outcome(tasks[i].key, None, str(e.cause if e.cause else e).splitlines()[-1])
        except ray.exceptions.RayError as e:  # the worker died, after Ray's retries
            out = Outcome(tasks[i].key, None, f"worker died: {type(e).__name__}", retries + 1)
        outcomes[i] = out
        on_done(out)
    return [outcomes[i] for i in range(len(tasks))]


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_tasks(
    tasks: Sequence[Task],
    workers: int = 1,
    ray: str | None = None,
    retries: int = 1,
    on_done: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Run ``tasks``; outcomes in task order (see the module docstring)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    on_done = on_done or (lambda o: None)
    if ray is not None:
        return _run_ray(tasks, ray, retries, on_done)
    if workers == 1 or len(tasks) <= 1:
        # One thread, as a pool's worker has: BLAS threads only spin on the loop's 7 x 7
        # matrices (a run beside a busy core took 4-20x its time with them).
        limit_threads()
        outcomes = []
        for t in tasks:
            try:
                out = Outcome(t.key, t.fn(*t.args))
            except Exception as e:  # noqa: BLE001  (as the pool reports it)
                out = Outcome(t.key, None, f"{type(e).__name__}: {e}")
            outcomes.append(out)
            on_done(out)
        return outcomes
    pool = _Pool(tasks, workers, retries, on_done)
    pool.run()
    return [pool.outcomes[i] for i in range(len(tasks))]
