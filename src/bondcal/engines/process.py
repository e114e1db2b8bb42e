"""The shared base of engines that run one external program per point (Yade, command template).

:class:`SubprocessEngine` owns what those engines have in common:

* **the packing**: the built-in engine's granule for the run's parameters
  (:func:`bondcal.dem.compression.granule_for`, one per-process cache keyed like the built-in
  engine's), made in the calling thread before any program starts;
* **the pool**: ``parallel`` programs at a time (threads that wait on processes), results in
  point order;
* **the work folder**: a fresh one per run (``work_root``, default the system temporary folder),
  removed afterwards unless ``keep_workdirs``, when its path is in the diagnostics;
* **the program**: started without a shell in its own session with stdin closed, its output
  read through by two threads that keep the last MiB of each, killed with everything it started
  past its timeout, and whatever it left running killed when it exits, a child in a session of
  its own that holds the output open too (:func:`run_program`);
  the tail of its stderr is kept for messages (:func:`stderr_tail`).

A subclass implements :meth:`SubprocessEngine.run_in` (write the inputs, run, read the result)
and :meth:`SubprocessEngine.settings_key`.
"""

from __future__ import annotations

import os
import select
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import BondcalError, ConfigError, EngineError, check_number
from ..core.model import Model, as_model
from ..core.results import RunResult, point_hash

#: Characters of a program's stderr kept in a failed run's message.
STDERR_TAIL_CHARS = 400


def stderr_tail(err: bytes | None) -> str:
    """``"; stderr: ..."``: the last five non-blank lines of a program's output, or ""."""
    lines = [ln.strip() for ln in (err or b"").decode("utf-8", "replace").splitlines() if ln.strip()]
    text = " | ".join(lines[-5:])
    if not text:
        return ""
    return f"; stderr: ...{text[-STDERR_TAIL_CHARS:]}" if len(text) > STDERR_TAIL_CHARS else f"; stderr: {text}"


#: Bytes of each of a program's stdout and stderr kept (the end): a program that prints
#: gigabytes is read through, never held in memory or written to disk.
OUTPUT_TAIL_BYTES = 1 << 20


@dataclass
class Completed:
    """What :func:`run_program` saw: the exit status (None after a timeout) and the output's tails."""

    returncode: int | None
    stdout: bytes
    stderr: bytes

    @property
    def timed_out(self) -> bool:
        return self.returncode is None

    def status_text(self) -> str:
        """``"exit status 3"``, or ``"killed by signal SIGSEGV"`` for a negative status."""
        if self.returncode is not None and self.returncode < 0:
            try:
                return f"killed by signal {signal.Signals(-self.returncode).name}"
            except ValueError:
                return f"killed by signal {-self.returncode}"
        return f"exit status {self.returncode}"


class _Tail(threading.Thread):
    """Reads a pipe to its end, keeping only its last :data:`OUTPUT_TAIL_BYTES` (bounded in memory
    and on disk: ``binary = "yes"`` prints for ever); stops early when told to (:func:`_finish`)."""

    def __init__(self, fd: int) -> None:
        super().__init__(daemon=True)
        self.fd = fd
        self.buf = bytearray()
        self.stop = threading.Event()

    def run(self) -> None:
        poller = select.poll()  # not select.select: a descriptor above 1023 is refused there
        poller.register(self.fd, select.POLLIN)
        try:
            while True:
                if not poller.poll(100):  # nothing to read for 0.1 s
                    if self.stop.is_set():
                        return
                    continue
                chunk = os.read(self.fd, 1 << 16)
                if not chunk:
                    return
                self.buf += chunk
                if len(self.buf) > 2 * OUTPUT_TAIL_BYTES:
                    del self.buf[:-OUTPUT_TAIL_BYTES]
        except OSError:
            pass

    def tail(self) -> bytes:
        return bytes(self.buf[-OUTPUT_TAIL_BYTES:])


def _pipe_holders(fds: Sequence[int]) -> set[int]:
    """The processes besides bondcal that hold one of the pipes of ``fds`` open (Linux ``/proc``;
    empty where there is none, or for a process of another user)."""
    links = {f"pipe:[{os.fstat(fd).st_ino}]" for fd in fds}
    try:
        pids = [int(p) for p in os.listdir("/proc") if p.isdigit() and int(p) != os.getpid()]
    except OSError:
        return set()
    out = set()
    for pid in pids:
        try:
            if any(os.readlink(f"/proc/{pid}/fd/{fd}") in links for fd in os.listdir(f"/proc/{pid}/fd")):
                out.add(pid)
        except OSError:  # gone, or not ours
            continue
    return out


def _finish(readers: list[_Tail]) -> list[bytes]:
    """The tails of the readers, once the program's session is killed; then their pipes are closed.

    A process the program started in a session of its own (``setsid``) outlives the session's
    kill; holding the output open, it kept a reader (and bondcal, 5 s per pipe) waiting, and ran
    on after the study. It is killed when the pipes are still open a second after the program
    ended: the processes holding them are found in ``/proc``. Whatever still holds them then (on a
    system without ``/proc``) is left writing into closed pipes.
    """
    deadline = time.monotonic() + 1.0
    for r in readers:
        r.join(timeout=max(0.0, deadline - time.monotonic()))
    if any(r.is_alive() for r in readers):
        for pid in _pipe_holders([r.fd for r in readers]):
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for r in readers:
            r.join(timeout=2.0)
    for r in readers:
        r.stop.set()
        r.join()
        os.close(r.fd)
    return [r.tail() for r in readers]


def _kill_group(proc: subprocess.Popen) -> None:
    """Kill the program's session: what it started and left running goes with it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def relative_path(value: Any) -> bool:
    """Whether an option is a relative path (text, not empty, not absolute)."""
    return isinstance(value, str) and bool(value) and not Path(value).is_absolute()


def program_in_folder(program: Any, folder: str | os.PathLike) -> Any:
    """A program given by a relative path (``./dem.sh``, ``tools/yade``) taken from ``folder`` (a
    study's), absolute; a name without a folder (looked for on PATH) or anything else as it is."""
    if relative_path(program) and os.sep in program:
        return str(Path(folder, program).absolute())
    return program


def check_flag(value: Any, name: str, owner: str) -> bool:
    """A true/false option, or a one-line ConfigError: ``bool("false")`` is True, so a quoted
    ``bonded = "false"`` ran bonded granules."""
    if isinstance(value, bool):
        return value
    raise ConfigError(f"The '{name}' option of {owner} must be true or false (without quotes). Got {value!r} instead.")


class Running:
    """The programs one ``evaluate`` call has running, so that an interrupt of the calling thread
    (Ctrl-C, SIGTERM) kills them all at once: the worker threads waited for their programs to end
    by themselves (up to ``timeout_s``), and bondcal with them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopped = False

    def start(self, *args, **kwargs) -> subprocess.Popen:
        with self._lock:
            if self.stopped:  # interrupted: start no further run
                raise KeyboardInterrupt
            proc = subprocess.Popen(*args, **kwargs)
            self._procs.add(proc)
            return proc

    def done(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(proc)

    def kill_all(self) -> None:
        with self._lock:
            self.stopped = True
            for proc in self._procs:
                _kill_group(proc)


def run_program(argv: Sequence[str], cwd: str | os.PathLike, env: Mapping[str, str], timeout_s: float,
                running: Running | None = None) -> Completed:
    """Run ``argv`` without a shell in its own session, stdin closed, the tails of its output kept.

    The run ends when the program exits (a child it left running, holding its output open, does
    not keep bondcal waiting) or past ``timeout_s``; either way everything still running in its
    session is killed, and so is a process that still holds its output (:func:`_finish`).

    Raises
    ------
    FileNotFoundError, PermissionError
        The program cannot be started (the caller names it).
    """
    running = running or Running()
    (out_r, out_w), (err_r, err_w) = os.pipe(), os.pipe()
    try:
        proc = running.start(list(argv), cwd=cwd, stdout=out_w, stderr=err_w, stdin=subprocess.DEVNULL,
                             env=dict(env), start_new_session=True)
    except BaseException:
        for fd in (out_r, out_w, err_r, err_w):
            os.close(fd)
        raise
    os.close(out_w)
    os.close(err_w)
    readers = [_Tail(out_r), _Tail(err_r)]
    for r in readers:
        r.start()
    try:
        code = proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        code = None
    finally:  # also on Ctrl-C: the program, and what it started, do not outlive bondcal
        running.done(proc)
        _kill_group(proc)
        proc.wait()
        out, err = _finish(readers)
    return Completed(code, out, err)


class SubprocessEngine:
    """Base of the engines that run one program per point (see the module docstring).

    Parameters
    ----------
    owner : str
        The engine in messages ("the Yade engine").
    timeout_s : float
        Wall-clock limit per run (s).
    keep_workdirs : bool
        Keep each run's folder.
    work_root : path, optional
        Where run folders are made (default: the system temporary folder); a relative
        path is taken from the study folder in a study (from the current folder otherwise).
    parallel : int
        Programs run at the same time.
    """

    name = "subprocess"
    version = "1"
    simulates = True
    OPTIONS: tuple[str, ...] = ()
    #: Prefix of a run's work folder (the point's hash is added when ``workdir_with_key``).
    workdir_prefix = "run-"
    workdir_with_key = False
    #: Whether runs need the packing (made before the pool starts).
    uses_packing = True
    #: The programs of the current ``evaluate`` call (give it to :func:`run_program`).
    running: Running | None = None

    def __init__(self, *, owner: str, timeout_s: float, keep_workdirs: bool,
                 work_root: str | os.PathLike | None, parallel: int) -> None:
        self.owner = owner
        self.timeout_s = float(check_number(timeout_s, "timeout_s", owner, lo=0, unit="s"))
        self.keep_workdirs = check_flag(keep_workdirs, "keep_workdirs", owner)
        if work_root is not None and not isinstance(work_root, (str, os.PathLike)):  # was a TypeError traceback
            raise ConfigError(f"The 'work_root' option of {owner} must be a folder path. Got {work_root!r} instead.")
        # absolute: the run's paths reach a program whose current directory is the run's folder
        self.work_root = Path(work_root).absolute() if work_root else None
        self._root_made = False  # whether work_root was made (or found) by a run: then never its folders again
        self.parallel = int(parallel)

    @classmethod
    def in_folder(cls, options: Mapping[str, Any], folder: str | os.PathLike) -> dict[str, Any]:
        """``options`` with a relative ``work_root`` taken from ``folder`` (a study's:
        :meth:`bondcal.study.config.StudyConfig.engine_run_options`); the rest as given."""
        out = dict(options)
        if relative_path(out.get("work_root")):
            out["work_root"] = str((Path(folder) / out["work_root"]).absolute())
        return out

    # --- what a subclass implements -----------------------------------------------------------
    def run_in(self, workdir: Path, point: dict[str, Any], params: Model, diag: dict[str, Any]) -> RunResult:
        """Run one point in its fresh ``workdir``; ``diag`` holds the diagnostics so far (add to it)."""
        raise NotImplementedError

    def base_diagnostics(self, point: dict[str, Any], params: Model) -> dict[str, Any]:
        """Diagnostics every run of this engine carries."""
        return {"engine": self.name, "engine_version": self.version}

    # --- shared ----------------------------------------------------------------------------------
    def packing(self, params: Mapping[str, Any]):
        """The run's packing: the built-in engine's spheres for these parameters (cached per process)."""
        from ..dem.compression import granule_for

        return granule_for(as_model(params, f"{self.owner}'s model")).packing

    def evaluate(self, model: Mapping[str, Any], points: list[dict[str, Any]]) -> list[RunResult]:
        """Run the program once per point (``parallel`` at a time); one RunResult per point, in order."""
        model = as_model(model, "the base model")
        runs = [self._params(model, p) for p in points]
        if self.uses_packing:  # packings first, in this thread (the generator is numba, not thread-bound)
            for params in runs:
                if isinstance(params, Model):
                    self.packing(params)
        self.running = Running()  # what run_in passes to run_program
        if self.parallel == 1 or len(points) < 2:
            return [self._run_one(p, params) for p, params in zip(points, runs)]
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=min(self.parallel, len(points)))
        try:
            return list(pool.map(self._run_one, points, runs))
        except BaseException:  # Ctrl-C: kill the running programs, start no other
            self.running.kill_all()
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def _params(self, model: Model, point: dict[str, Any]) -> Model | str:
        """The run's validated parameters, or the one-line reason a point value is refused."""
        try:
            return model.with_point(point)
        except BondcalError as exc:
            return str(exc)

    def _workdir(self, point: dict[str, Any]) -> Path:
        """A fresh run folder under ``work_root`` (made again if it was removed meanwhile, but not the
        folders it was in: a study folder moved during the run was made again at its old place), or an
        EngineError naming it: a read-only, full or impossible place concerns every run (it was an
        OSError line that named a path but not the option)."""
        prefix = f"{self.workdir_prefix}{point_hash(point)}-" if self.workdir_with_key else self.workdir_prefix
        made = self._root_made
        try:
            if self.work_root:  # its folders only the first time: a study moved meanwhile is not made again
                self.work_root.mkdir(parents=not made, exist_ok=True)
                self._root_made = True
            return Path(tempfile.mkdtemp(prefix=prefix, dir=self.work_root))
        except OSError as exc:
            if made and isinstance(exc, FileNotFoundError):
                raise EngineError(f"{self.owner[0].upper()}{self.owner[1:]}'s work_root {str(self.work_root)!r} is "
                                  f"gone with the folder it was in ({str(self.work_root.parent)!r}, moved or deleted "
                                  f"while the runs were going on); nothing is made at its old place.") from None
            where = f"its work_root {str(self.work_root)!r}" if self.work_root else \
                f"the temporary folder {tempfile.gettempdir()!r} (TMPDIR)"
            raise EngineError(f"{self.owner[0].upper()}{self.owner[1:]} cannot make a run folder in {where} "
                              f"({exc.strerror or exc}); set work_root to a folder it can write to.") from None

    def _run_one(self, point: dict[str, Any], params: Model | str) -> RunResult:
        t0 = time.perf_counter()
        if isinstance(params, str):
            return RunResult(point=dict(point), status="failed", message=params,
                             diagnostics={"engine": self.name, "engine_version": self.version, "wall_s": 0.0})
        diag = self.base_diagnostics(point, params)
        workdir = self._workdir(point)
        try:
            res = self.run_in(workdir, point, params, diag)
        finally:
            if self.keep_workdirs:
                diag["workdir"] = str(workdir)
            else:
                shutil.rmtree(workdir, ignore_errors=True)
        # bondcal's own entries win: the store's engine, engine_version and packing_hash columns
        # come from them, and a program's {"engine": "builtin"} relabelled its runs
        res.diagnostics = {**res.diagnostics, **diag, "wall_s": time.perf_counter() - t0}
        return res
