"""Worker processes that do not outlive the process that started them.

A pool's workers keep flying their cell when the parent is killed (``kill -9``, an OOM kill,
a closed terminal): nobody collects their results, yet they hold the CPUs for minutes. On
Linux, :func:`die_with_parent` as a pool initializer asks the kernel (``prctl`` with
``PR_SET_PDEATHSIG``) to send each worker ``SIGTERM`` the moment its parent exits. Elsewhere
it does nothing and workers end with their current task, as before.
"""

from __future__ import annotations

import os
import signal
import sys

PR_SET_PDEATHSIG = 1
"""``prctl`` option from ``<linux/prctl.h>``."""


def die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> bool:
    """Have the kernel send ``sig`` to this process when its parent exits (Linux).

    Args:
        parent_pid: the pid of the process that started this one (``os.getpid()`` there):
            if it is already gone when this runs, this process exits at once.
        sig: the signal to receive.

    Returns:
        True where the request was installed, False where the platform has no ``prctl``.
    """
    if not sys.platform.startswith("linux"):
        return False
    # prctl is reached through ctypes on Linux only
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        return False
    # the parent may have died between fork and prctl: no signal would then ever come
    if os.getppid() != parent_pid:
        os._exit(1)
    return True
