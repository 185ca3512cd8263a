"""A node never outlives the process that started it (the stack, ``ros2 launch``): ROS-free.

A supervisor killed with SIGKILL (or its whole process group, or a closed terminal) cannot
stop its children; before this they ran on, the robot hopping, the bag growing, until each
was sent SIGINT by hand (issue 22). The supervisor puts its pid in the children's environment
(:data:`ENV`); :func:`watch_supervisor`, called by every node as it starts
(robbit_common.params.init), asks the kernel for SIGTERM when that parent goes
(``prctl(PR_SET_PDEATHSIG)``, Linux), and checks that the parent is still the supervisor (it
may have died before the request). SIGTERM is every node's ordinary stop: the drivers zero the
current and release the brake, the recorder finishes the bag, all exit within a second or two.

Only children started by a supervisor that asks for it are tied to it: a node run by hand from
a shell keeps running when that shell's parent goes (``nohup`` works as ever).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal

ENV = 'ROBBIT_SUPERVISOR_PID'
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_WATCHED: list[int] = []  # the supervisor this process is tied to (watch_supervisor)


def supervised_env(pid: int | None = None) -> dict[str, str]:
    """The environment entry that ties a child to the process ``pid`` (default: this one)."""
    return {ENV: str(os.getpid() if pid is None else pid)}


def _prctl_pdeathsig(signum: int) -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    except OSError:
        return False
    return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0


def watch_supervisor(environ=None, signum: int = signal.SIGTERM) -> int | None:
    """Tie this process to the supervisor named in ``environ`` (os.environ): ``signum`` when
    the parent dies. Returns the supervisor's pid, None when the process is not supervised or
    the platform cannot do it. If the supervisor is already gone, ``signum`` comes at once."""
    environ = os.environ if environ is None else environ
    # ours only: a process this one starts is not the supervisor's child
    text = environ.pop(ENV, '')
    if not text.strip().isdigit():
        return None
    supervisor = int(text)
    if not _prctl_pdeathsig(signum):
        return None
    _WATCHED[:] = [supervisor]
    if os.getppid() != supervisor:
        # it died between our fork and the request (we were re-parented): stop now
        os.kill(os.getpid(), signum)
    return supervisor


def supervisor_gone() -> bool:
    """True when this process was tied to a supervisor that has died: whoever would have read
    its last report (the stack's monitor lives in the stack) is gone, so waiting for it to be
    acknowledged only delays the stop."""
    return bool(_WATCHED) and os.getppid() != _WATCHED[0]
