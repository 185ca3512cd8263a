"""The stack's process supervisor: node processes started as `ros2 run` would, their logs,
their priority on the control path, and their stop in order (robbit_bringup.stack runs it).
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import signal
import subprocess
import threading
import time

from ament_index_python.packages import PackageNotFoundError, get_package_prefix

from robbit_bringup import graph

STOP_TIMEOUT = 10.0  # s of wall time a child gets to exit after SIGINT before SIGKILL
ECHO_PROBLEMS = 5  # warning/error lines of a child echoed to our stdout (all are in its log)


class StackError(RuntimeError):
    """A failure the stack reports in one line and exits non-zero for."""


def resolve_executable(package: str, executable: str) -> pathlib.Path:
    """The file `ros2 run package executable` starts: <prefix>/lib/<package>/<executable>."""
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as exc:
        raise StackError(
            f'package {package!r} not found in AMENT_PREFIX_PATH: source ros2_ws/activate.sh '
            '(or the workspace setup) first'
        ) from exc
    path = pathlib.Path(prefix, 'lib', package, executable)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise StackError(f'{package} has no executable {executable!r} (looked at {path})')
    return path


_PRIORITY_NOTED = []


def _threads(pid: int) -> list[int]:
    """The thread ids of process pid (just pid when /proc cannot tell)."""
    try:
        return sorted(int(t) for t in os.listdir(f'/proc/{pid}/task'))
    except OSError:
        return [pid]


def _each_thread(call, *args) -> None:
    """call(*args) for one thread; a thread that has ended meanwhile is no error."""
    with contextlib.suppress(ProcessLookupError):
        call(*args)


def _raise_priority(pid: int, name: str) -> str:
    """Real-time scheduling for a control-path child; returns what it got ('' = nothing).

    SCHED_FIFO at graph.CONTROL_RT_PRIORITY first: a woken control-path thread then runs at
    once instead of waiting for the time slice of a busy process (CFS, even at nice -10, let
    the sample -> servo command latency reach 6-8 ms p99 beside two CPU hogs; FIFO 0.7-1.1
    ms). The kernel's RT throttling (sched_rt_runtime_us) still leaves the rest of the host
    5 % of each second should a node spin. Without the right (CAP_SYS_NICE / rtprio limit)
    nice CONTROL_NICE, else normal priority, with one line saying so. Every thread of the
    running child is moved (the DDS threads too): the policy of a pid is its main thread's.
    The stack calls this once the run is going (graph.PRIORITY_AFTER), not at the start.
    """
    threads = _threads(pid)
    try:
        for tid in threads:
            _each_thread(os.sched_setscheduler, tid, os.SCHED_FIFO,
                         os.sched_param(graph.CONTROL_RT_PRIORITY))  # fmt: skip
        return f'SCHED_FIFO {graph.CONTROL_RT_PRIORITY}'
    except OSError as error:
        fifo_error = error.strerror
    try:
        for tid in threads:
            _each_thread(os.setpriority, os.PRIO_PROCESS, tid, graph.CONTROL_NICE)
        got = what = f'nice {graph.CONTROL_NICE}'
    except OSError as error:
        got, what = '', f'normal priority ({error.strerror})'
    if not _PRIORITY_NOTED:
        _PRIORITY_NOTED.append(name)
        print(
            f'stack: control-path nodes run at {what}, not SCHED_FIFO {graph.CONTROL_RT_PRIORITY} '
            f'({fifo_error}); allow real-time priority (limits.conf "rtprio", or CAP_SYS_NICE) '
            'for prompt brake commands on a busy host',
            flush=True,
        )
    return got


def place(pid: int, cpus) -> bool:
    """Every thread of process ``pid`` onto ``cpus`` (sched_setaffinity; threads it starts
    later inherit it); False when the kernel refused (the process keeps its CPUs)."""
    try:
        for tid in _threads(pid):
            _each_thread(os.sched_setaffinity, tid, cpus)
    except OSError:
        return False
    return True


class Child:
    """One node process; its output goes to a log file, warnings and errors to our stdout."""

    def __init__(
        self,
        spec: graph.NodeSpec,
        cmd: list[str],
        log_path: pathlib.Path,
        echo: bool,
        priority: bool = False,
    ):
        self.spec = spec
        self.log_path = log_path
        self.proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, 'PYTHONUNBUFFERED': '1'},
            start_new_session=True,  # our signals reach it only when we forward them
        )
        # raised later, once the run is going (raise_priority; graph.PRIORITY_AFTER)
        self.priority_wanted = priority and spec.name in graph.CONTROL_PATH
        self.scheduling = ''
        self.stepping_done = threading.Event()  # the sim logged its final line
        self.problems = 0  # warning/error/fatal lines seen in the output
        self.log_error = ''  # why the log could not be written (the output is still read)
        self._thread = threading.Thread(target=self._pump, args=(echo,), daemon=True)
        self._thread.start()
        print(f'stack: started {spec.name} (pid {self.proc.pid})', flush=True)

    def raise_priority(self) -> str:
        """Real-time scheduling for every thread of a control-path child (once)."""
        if self.priority_wanted and not self.scheduling and self.running():
            self.scheduling = _raise_priority(self.proc.pid, self.name) or 'normal'
        return self.scheduling

    def lower_priority(self) -> None:
        """Back to normal scheduling before the child is stopped: a process going away (DDS
        tearing its participant down) may run for a few hundred ms without blocking, and at
        SCHED_FIFO on the control path's CPU it held the other drivers off for 300 ms."""
        if self.scheduling.startswith('SCHED_FIFO') and self.running():
            for tid in _threads(self.proc.pid):
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            self.scheduling = 'normal (stopping)'

    def place(self, cpus) -> bool:
        """Every thread of the child onto ``cpus`` (graph.cpu_placement)."""
        return self.running() and place(self.proc.pid, cpus)

    def _pump(self, echo: bool):
        """Copy the child's output to its log, echo its problems; read to the end whatever
        happens to the log (a full disk, a read-only runs dir): a child whose pipe is no longer
        read blocks on its next line. The run's figures do not depend on the log (they come
        from the nodes' /diagnostics reports)."""
        log = self._open_log()
        for line in self.proc.stdout:
            if log is not None:
                try:
                    log.write(line)
                    log.flush()
                except OSError as error:
                    log = self._log_failed(log, error)
            text = line.decode(errors='replace').rstrip()
            if ': final: sim time' in text:
                self.stepping_done.set()
            problem = '[WARN]' in text or '[ERROR]' in text or '[FATAL]' in text
            if problem:
                self.problems += 1
            if echo or (problem and self.problems <= ECHO_PROBLEMS) or '[FATAL]' in text:
                print(f'[{self.spec.name}] {text}', flush=True)
            elif problem and self.problems == ECHO_PROBLEMS + 1:
                print(f'[{self.spec.name}] (further warnings and errors: {self.log_path})')
        if log is not None:
            with contextlib.suppress(OSError):
                log.close()

    def _open_log(self):
        try:
            return open(self.log_path, 'wb')
        except OSError as error:
            return self._log_failed(None, error)

    def _log_failed(self, log, error: OSError) -> None:
        """One line saying the log is lost from here on (and why); the run goes on."""
        self.log_error = f'{self.log_path}: {error.strerror or error}'
        print(
            f'stack: cannot write the log of {self.name} ({self.log_error}); its output is '
            'no longer logged, the run goes on',
            flush=True,
        )
        if log is not None:
            with contextlib.suppress(OSError):
                log.close()

    @property
    def name(self) -> str:
        return self.spec.name

    def running(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # again after interrupt(): harmless
            try:
                self.proc.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                print(f'stack: {self.name} did not exit within {STOP_TIMEOUT:.0f} s; killing it')
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._thread.join(5)
        return self.proc.returncode


def stop_in_order(children: list[Child], died: list[tuple[str, int]]) -> dict[str, int]:
    """Stop every child; returns name -> exit code and adds those that had already exited to
    ``died``. The sim first (nothing new is produced), the recorder last (it sees everything);
    device emulators after the drivers, which zero the current through them on exit."""
    order = sorted(
        children,
        key=lambda c: (
            c.name != 'sim_node',
            c.name == 'recorder',
            c.spec.executable.endswith('_emulator'),
        ),
    )
    codes = {}
    # The sim first, until it has stopped stepping (its final line; lockstep still needs the
    # drivers' answers until then), then the graph's nodes all together: one after the other,
    # the last would sit on the stopped clock and its wall-time watchdog would trip.
    was_running = {child.name: child.running() for child in order}
    for child in order:
        child.lower_priority()
    for child in order:
        if child.name == 'sim_node' and child.running():
            child.interrupt()
            end = time.monotonic() + STOP_TIMEOUT
            while child.running() and not child.stepping_done.wait(0.02):
                if time.monotonic() > end:
                    break
    for child in order:
        if child.name != 'recorder' and not child.spec.executable.endswith('_emulator'):
            child.interrupt()
    for child in order:
        codes[child.name] = child.stop()
        if not was_running[child.name] and child.name not in dict(died):
            died.append((child.name, codes[child.name]))
    return codes


def report_exits(children, died, codes, log_dir: pathlib.Path) -> dict[str, int]:
    """Print the children that logged many problems, died early or failed; returns the failed."""
    for child in children:
        if child.problems > ECHO_PROBLEMS:
            print(
                f'stack: {child.name} logged {child.problems} warnings/errors ({child.log_path})'
            )
    for name_, code in died:
        print(f'stack: {name_} exited early with code {code} (log: {log_dir / (name_ + ".log")})')
    failed = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)}
    for name_, code in failed.items():
        if name_ not in dict(died):
            print(f'stack: {name_} exited with code {code} (log: {log_dir / (name_ + ".log")})')
    return failed
