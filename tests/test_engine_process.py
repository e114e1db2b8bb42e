"""run_program, shared by the Yade and command engines: bounded output, no hang, nothing left running."""

import sys
import time
from pathlib import Path

from bondcal.core.parameters import defaults
from bondcal.engines.command import CommandEngine
from bondcal.engines.process import OUTPUT_TAIL_BYTES, run_program


def _py(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def _state(pid: int) -> str:
    """'' when the process is gone, else its /proc state letter (Z: dead, not yet reaped)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return ""
    return next(ln.split()[1] for ln in text.splitlines() if ln.startswith("State:"))


def test_output_is_not_held_in_memory_only_its_tail(tmp_path):
    # 3 MiB on stdout (a chatty solver prints gigabytes): all of it was read into memory
    code = "import sys\nfor i in range(3 * 1024): sys.stdout.write('%1023d\\n' % i)\nprint('last line')"
    done = run_program(_py(code), tmp_path, {}, 60)
    assert done.returncode == 0
    assert len(done.stdout) <= OUTPUT_TAIL_BYTES
    assert done.stdout.endswith(b"last line\n")


def test_a_child_holding_the_output_open_does_not_keep_the_run_waiting(tmp_path):
    # the program exits at once; its child sleeps with stdout/stderr inherited: this waited until
    # the timeout and gave 'timed out' for a run that had finished
    code = "import subprocess, sys; subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])"
    t0 = time.perf_counter()
    done = run_program(_py(code), tmp_path, {}, 20)
    assert not done.timed_out and done.returncode == 0
    assert time.perf_counter() - t0 < 10


def test_what_the_program_left_running_is_killed_when_it_exits(tmp_path):
    pid_file = tmp_path / "child.pid"
    child = f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(60)"
    code = ("import subprocess, sys, time, os\n"
            f"subprocess.Popen([sys.executable, '-c', {child!r}], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
            f"while not os.path.exists({str(pid_file)!r}): time.sleep(0.01)")
    run_program(_py(code), tmp_path, {}, 20)
    pid = int(pid_file.read_text())
    for _ in range(50):
        if _state(pid) in ("", "Z"):
            break
        time.sleep(0.1)
    assert _state(pid) in ("", "Z"), "the detached child is still running"


def test_a_program_killed_by_a_signal_says_which(tmp_path):
    prog = tmp_path / "segv.py"
    prog.write_text("import os, signal, sys\nos.kill(os.getpid(), signal.SIGSEGV)\n")
    r, = CommandEngine(command=[sys.executable, str(prog), "{result_json}"]).evaluate(
        defaults(), [{"bond.radius": 2e-4}])
    assert r.status == "failed" and r.message.startswith("killed by signal SIGSEGV")  # was 'exit status -11'


def test_an_interrupt_stops_parallel_runs_at_once(tmp_path):
    """Ctrl-C with jobs = 2: the worker threads waited for their programs (up to timeout_s), and
    bondcal with them; the programs are now killed and no further one starts."""
    import os
    import signal
    import subprocess

    sleeper = tmp_path / "sleeper.py"
    sleeper.write_text(f"import os, time\nopen(os.path.join({str(tmp_path)!r}, 'pid.%d' % os.getpid()), 'w').close()\n"
                       "time.sleep(60)\n")
    code = ("import signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from bondcal.core.parameters import defaults\nfrom bondcal.engines.command import CommandEngine\n"
            f"eng = CommandEngine(command=[sys.executable, {str(sleeper)!r}, '{{result_json}}'], jobs=2, timeout_s=120)\n"
            "try:\n    eng.evaluate(defaults(), [{'bond.radius': (2 + i / 10) * 1e-4} for i in range(4)])\n"
            "except KeyboardInterrupt:\n    print('interrupted', flush=True)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env={**os.environ})
    try:
        for _ in range(300):  # both programs started
            if len(list(tmp_path.glob("pid.*"))) == 2:
                break
            time.sleep(0.1)
        t0 = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert out.strip() == b"interrupted" and time.perf_counter() - t0 < 10
    pids = [int(p.name.split(".")[1]) for p in tmp_path.glob("pid.*")]
    assert len(pids) == 2  # no third program started
    time.sleep(0.5)
    assert all(_state(pid) in ("", "Z") for pid in pids)


def test_a_program_printing_for_ever_fills_neither_memory_nor_disk(tmp_path):
    """`binary = "yes"`: its output was spooled to a temporary file, gigabytes per second of disk
    until the timeout; only the last MiB is kept now."""
    import os
    import shutil
    import tempfile
    import threading

    free = [shutil.disk_usage(tempfile.gettempdir()).free]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            free.append(shutil.disk_usage(tempfile.gettempdir()).free)
            time.sleep(0.05)

    sampler = threading.Thread(target=sample)
    sampler.start()
    try:
        done = run_program(["yes", "bond overflow"], tmp_path, dict(os.environ), 2.0)
    finally:
        stop.set()
        sampler.join()
    assert done.timed_out and len(done.stdout) <= OUTPUT_TAIL_BYTES
    assert done.stdout.endswith(b"bond overflow\n") or b"bond overflow" in done.stdout[-100:]
    assert free[0] - min(free) < 200 * 2**20  # bytes of disk taken while it ran


def test_a_child_in_a_session_of_its_own_holding_the_output_is_killed_and_nothing_is_left(tmp_path):
    """A child that calls setsid escapes the kill of the program's session; holding stdout/stderr,
    it kept bondcal waiting 5 s per pipe, left two reader threads and the pipes open, and ran on."""
    import os
    import threading

    pid_file = tmp_path / "escaped.pid"
    code = ("import os, time\n"
            "if os.fork() == 0:\n"
            f"    os.setsid(); open({str(pid_file)!r} + '.tmp', 'w').write(str(os.getpid()))\n"
            f"    os.rename({str(pid_file)!r} + '.tmp', {str(pid_file)!r}); time.sleep(60); os._exit(0)\n"
            f"while not os.path.exists({str(pid_file)!r}): time.sleep(0.01)\n"
            "print('done', flush=True)\n")
    threads, fds = threading.active_count(), len(os.listdir("/proc/self/fd"))
    t0 = time.perf_counter()
    done = run_program(_py(code), tmp_path, dict(os.environ), 30)
    assert done.returncode == 0 and done.stdout == b"done\n"
    assert time.perf_counter() - t0 < 5  # was 10 s (5 s per pipe)
    assert threading.active_count() == threads and len(os.listdir("/proc/self/fd")) == fds
    pid = int(pid_file.read_text())
    for _ in range(50):
        if _state(pid) in ("", "Z"):
            break
        time.sleep(0.1)
    assert _state(pid) in ("", "Z"), "the child in its own session is still running"
