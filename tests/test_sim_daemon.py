import threading
import time

from app.sim.daemon import DaemonLoop


def test_a_daemon_loop_starts_once_stops_and_restarts():
    runs = []

    def body(stop: threading.Event) -> None:
        runs.append(threading.current_thread())
        while not stop.is_set():
            stop.wait(0.01)

    loop = DaemonLoop(body, "test-loop")
    assert not loop.running
    loop.start()
    loop.start()  # already running: nothing new
    time.sleep(0.05)
    assert loop.running and len(runs) == 1
    assert runs[0].daemon and runs[0].name == "test-loop"
    loop.stop()
    loop.stop()
    assert not loop.running and not runs[0].is_alive()
    loop.start()
    time.sleep(0.05)
    assert loop.running and len(runs) == 2
    loop.stop()
