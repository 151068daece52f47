"""PX4 SITL instances: start one, find its flight log, stop it by its pid.

PX4 SITL with its built-in quadrotor simulator (SIH) is started by the ``run-sitl`` script
of a PX4 SITL installation (``run-sitl [-i INSTANCE] [-s SPEED] [-w WORKDIR] [-t
TIMEOUT_S]``, which prints ``KEY=VALUE`` lines ``PX4_PID``, ``PX4_WORKDIR``,
``MAVLINK_API`` once PX4 reports ready). The script is found, in this order, from

1. an explicit path (the problems' ``--set px4_sitl=PATH``),
2. the environment variable ``ILC_OPT_PX4_SITL`` (the script or its directory),
3. a ``run-sitl`` on the ``PATH``.

Every instance runs in its own session (``setsid``), so stopping it means signalling its
process group: :meth:`SitlInstance.stop` sends SIGTERM, waits, then SIGKILL, and is called
on every exit path (a context manager; ``atexit`` as the last resort). A process killed
outright runs neither, so each instance also has a watchdog (a shell loop started with
it) that stops PX4's process group within a second of the process that started it ending,
however it ends: no PX4 process outlives the run that started it. Instance ``i`` offsets
PX4's MAVLink ports by ``i`` (offboard/API link: PX4 sends to UDP ``14540 + i``), so
several instances fly side by side.
"""

from __future__ import annotations

import atexit
import fcntl
import os
import shutil
import signal
import subprocess
import tempfile
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path

from ....errors import IlcError, ValueRangeError

__all__ = ["SitlError", "SitlInstance", "find_run_sitl", "start_sitl", "px4_running",
           "SITL_HELP"]

#: how to get PX4 SITL, in every "not found" message
SITL_HELP = ("PX4 SITL with SIH is needed: give --set px4_sitl=/path/to/run-sitl or set "
             "ILC_OPT_PX4_SITL (a PX4 SITL build, px4_sitl_default with the sihsim_quadx "
             "airframe, and its run-sitl start script; see docs/px4.md)")


class SitlError(IlcError, RuntimeError):
    """PX4 SITL could not be started, or the vehicle refused or lost a flight."""


def find_run_sitl(path: str | os.PathLike[str] | None = None) -> Path:
    """The ``run-sitl`` script (see the module docstring for the search order).

    Raises
    ------
    SitlError
        If no executable script is found; the message says how to get one.
    """
    given = path or os.environ.get("ILC_OPT_PX4_SITL")
    if given:
        c = Path(given)
        script = c / "run-sitl" if c.is_dir() else c
        if script.is_file() and os.access(script, os.X_OK):
            return script
        where = str(c)
    else:
        found = shutil.which("run-sitl")
        if found:
            return Path(found)
        where = "the PATH"
    raise SitlError(f"PX4 SITL: no run-sitl script at {where}; {SITL_HELP}")


_LIVE: weakref.WeakSet[SitlInstance] = weakref.WeakSet()


@atexit.register
def _stop_all() -> None:  # pragma: no cover - runs at interpreter exit
    for inst in list(_LIVE):
        inst.stop()


@dataclass(eq=False)
class SitlInstance:
    """A running PX4 SITL instance (from :func:`start_sitl`).

    Attributes
    ----------
    pid : PX4's process id (the leader of its own process group).
    workdir : PX4's working directory; its flight logs lie in ``workdir/log/DATE/*.ulg``.
    api_port : the UDP port PX4's offboard/API link sends to (listen on it).
    instance, speed : the instance index and the simulated-time speed-up.
    """

    pid: int
    workdir: Path
    api_port: int
    instance: int = 0
    speed: float = 1.0
    stopped: bool = field(default=False, init=False)
    _slot: int | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        _LIVE.add(self)

    @property
    def url(self) -> str:
        """The pymavlink connection string of the offboard/API link."""
        return f"udpin:127.0.0.1:{self.api_port}"

    def alive(self) -> bool:
        """Whether PX4's process still runs."""
        if self.stopped:
            return False
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # pragma: no cover - someone else's process
            return True
        return True

    def flight_logs(self) -> list[Path]:
        """The ULog files PX4 wrote so far, oldest first."""
        return sorted((self.workdir / "log").glob("*/*.ulg"), key=lambda p: p.stat().st_mtime)

    def output_tail(self, lines: int = 5) -> str:
        """The last lines PX4 printed (its console), for error messages."""
        out = self.workdir / "px4.out"
        try:
            text = out.read_text(encoding="utf-8", errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])

    def stop(self, timeout: float = 5.0) -> None:
        """Stop PX4: SIGTERM to its process group, SIGKILL after ``timeout`` seconds."""
        if self.stopped:
            return
        self.stopped = True
        _LIVE.discard(self)
        try:
            self._signal(timeout)
        finally:
            _release(self._slot)
            self._slot = None

    def _signal(self, timeout: float) -> None:
        for sig, wait in ((signal.SIGTERM, timeout), (signal.SIGKILL, 2.0)):
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                break
            except PermissionError:  # pragma: no cover - not our group: the process only
                try:
                    os.kill(self.pid, sig)
                except ProcessLookupError:
                    break
            end = time.monotonic() + wait
            while time.monotonic() < end:
                try:
                    done, _ = os.waitpid(self.pid, os.WNOHANG)
                except ChildProcessError:  # not our child (run-sitl started it)
                    done = 0
                    try:
                        os.kill(self.pid, 0)
                    except ProcessLookupError:
                        done = self.pid
                if done:
                    return
                time.sleep(0.05)

    def __enter__(self) -> SitlInstance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


_WATCHDOG = ("while kill -0 {parent} 2>/dev/null && kill -0 {px4} 2>/dev/null; do sleep 0.5; "
             "done; kill -TERM -{px4} 2>/dev/null; sleep 2; kill -KILL -{px4} 2>/dev/null; "
             "exit 0")


def _watchdog(px4: int) -> None:
    """Stop PX4's process group ``px4`` when this process ends, however it ends (a shell
    loop in its own session; it exits when PX4 does)."""
    subprocess.Popen(["/bin/sh", "-c", _WATCHDOG.format(parent=os.getpid(), px4=px4)],
                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)


def _alias_dir(script: Path) -> Path:
    """A directory of PX4's command aliases (``px4-param``, ``px4-commander``, ...) as
    links to the ``px4`` binary, first on the PATH of PX4's start script.

    PX4's start script calls its modules through these aliases, which an installation
    keeps as symbolic links to ``bin/px4``; an installation copied without links holds
    them as plain text files that cannot run ("px4-param: Permission denied", and PX4
    exits). The links made here are private to this user and process, and removed when
    the process ends.
    """
    binary = script.parent / "bin" / "px4"
    target = Path(tempfile.gettempdir()) / f"ilc-opt-px4-aliases-{os.getuid()}-{os.getpid()}"
    if not target.is_dir():
        target.mkdir(mode=0o700, exist_ok=True)
        atexit.register(shutil.rmtree, target, True)
        for alias in (script.parent / "bin").glob("px4-*"):
            if alias.suffix == ".sh":
                continue
            link = target / alias.name
            if not link.is_symlink():
                link.symlink_to(binary)
    return target


#: instances :func:`start_sitl` picks from when none is given
AUTO_INSTANCES = range(0, 32)


def _lock_instance(i: int) -> int | None:
    """The descriptor of the lock of instance ``i`` (an ``flock`` on a file per index,
    released when the instance stops or the process ends), None if another holds it."""
    base = Path(tempfile.gettempdir()) / f"ilc-opt-px4-instances-{os.getuid()}"
    base.mkdir(mode=0o700, exist_ok=True)
    fd = os.open(base / f"{i}.lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def px4_running(instance: int) -> bool:
    """Whether a PX4 server runs as ``instance`` on this machine, started by anyone: PX4
    holds a POSIX record lock on ``/tmp/px4_lock-<instance>`` while it runs."""
    path = f"/tmp/px4_lock-{instance}"
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.lockf(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def _claim_instance(instance: int | None) -> tuple[int, int]:
    """``instance`` (or, for None, the lowest index neither a run of this user nor any
    other PX4 holds) and its lock, so parallel runs (sweep workers) fly side by side on
    their own ports."""
    if instance is not None:
        fd = _lock_instance(instance)
        if fd is None:
            raise SitlError(f"PX4 SITL instance {instance} is in use by another run of "
                            "this user (leave the instance unset to take a free one)")
        if px4_running(instance):
            _release(fd)
            raise SitlError(f"PX4 SITL instance {instance}: a PX4 already runs as that "
                            "instance (see /tmp/px4_lock-*); stop it or take a free one")
        return instance, fd
    for i in AUTO_INSTANCES:
        fd = _lock_instance(i)
        if fd is None:
            continue
        if px4_running(i):
            _release(fd)
            continue
        return i, fd
    raise SitlError(f"PX4 SITL: all {len(AUTO_INSTANCES)} instance slots are taken")


def _release(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)  # closing the descriptor releases the flock


def start_sitl(run_sitl: str | os.PathLike[str] | None = None, *,
               instance: int | None = None,
               speed: float = 4.0, workdir: str | os.PathLike[str] | None = None,
               timeout: float = 60.0) -> SitlInstance:
    """Start a fresh PX4 SITL instance with SIH and wait until PX4 reports ready.

    Parameters
    ----------
    run_sitl : the ``run-sitl`` script or its directory (default: :func:`find_run_sitl`).
    instance : instance index ``i >= 0`` (MAVLink ports offset by ``i``; refused while
        another run of this user holds it); None: the lowest index no other holds.
    speed : simulated time runs ``speed`` times faster than wall time (lockstep: the
        controllers see simulated time only, so it changes nothing but wall time).
    workdir : PX4's working directory (default: a new temporary directory).
    timeout : seconds to wait for PX4 to report ready.

    Raises
    ------
    SitlError
        If the script is missing, PX4 exits or is not ready in time (PX4's last console
        lines quoted).
    ValueRangeError
        If ``instance`` or ``speed`` is out of range.
    """
    if instance is not None and not (isinstance(instance, int) and 0 <= instance < 100):
        raise ValueRangeError(f"PX4 SITL instance {instance!r}: expected an integer 0..99")
    if not (speed > 0 and speed <= 50):
        raise ValueRangeError(f"PX4 SITL speed {speed!r}: expected 0 < speed <= 50")
    script = find_run_sitl(run_sitl)
    instance, slot = _claim_instance(instance)
    try:
        return _start(script, instance, speed, workdir, timeout, slot)
    except BaseException:
        _release(slot)
        raise


def _start(script: Path, instance: int, speed: float,
           workdir: str | os.PathLike[str] | None, timeout: float,
           slot: int) -> SitlInstance:
    cmd = [str(script), "-i", str(instance), "-s", f"{speed:g}", "-t", str(int(timeout))]
    if workdir is not None:
        Path(workdir).mkdir(parents=True, exist_ok=True)
        cmd += ["-w", str(Path(workdir).resolve())]
    env = {**os.environ, "PATH": f"{_alias_dir(script)}{os.pathsep}{os.environ.get('PATH', '')}"}
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout + 15,
                              stdin=subprocess.DEVNULL, env=env)
    except subprocess.TimeoutExpired as exc:
        raise SitlError(f"PX4 SITL ({script}): not ready after {timeout + 15:g} s") from exc
    values = dict(line.split("=", 1) for line in done.stdout.splitlines() if "=" in line)
    if "PX4_PID" in values:
        _watchdog(int(values["PX4_PID"]))
    if done.returncode != 0 or "PX4_PID" not in values:
        msg = (done.stderr or done.stdout).strip().replace("\n", " | ")
        if "PX4_PID" in values:  # pragma: no cover - started, then the script failed
            SitlInstance(int(values["PX4_PID"]), Path(values["PX4_WORKDIR"]), 0).stop()
        raise SitlError(f"PX4 SITL ({script}) did not start (exit {done.returncode}): {msg}")
    return SitlInstance(pid=int(values["PX4_PID"]), workdir=Path(values["PX4_WORKDIR"]),
                        api_port=int(values["MAVLINK_API"]), instance=instance,
                        speed=float(speed), _slot=slot)
