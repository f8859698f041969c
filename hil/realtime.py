"""A process fit for real time: the scheduler's real-time class, memory locked as touched, no
collector.

Measured on this project's 2-core VM with two CPU-bound processes beside it (load ≈ 3): a
0.7 ms sleep wakes a median 89 µs late, p99 223 µs, max 11.5 ms under the default scheduler
(CFS time-slices the core away), but 22 / 68 / 336 µs under SCHED_FIFO; a udp_multicast
round trip between two processes p99 4.1 ms (CFS) against 0.28 ms (FIFO). The stalls that
latched faults in real-time runs were the scheduler's: a real-time run wants `--rt-priority`.
With it the loops sleep instead of spinning (a spinning FIFO task starves the core). A loop
enters it only when its node is ready (warmed up, memory settled): a node's start-up under
FIFO (loading its compiled code, faulting in its memory) would hold a CPU from the running
nodes of a LEG it rejoins.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os

from lvvactl.errors import ConfigError

MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4


def enter_realtime(priority: int) -> list[str]:
    """SCHED_FIFO at `priority` (1..99), memory locked (no page faults in the loop), and the
    cyclic collector off (the loops allocate no cycles; reference counting frees all).
    Returns what was done; ConfigError when the scheduler refuses (root or CAP_SYS_NICE)."""
    done = []
    # lock memory first, at normal priority. Locked as it is touched (MCL_ONFAULT, Linux
    # 4.4): what the node touched by now (its warm-up ran the loop's paths) stays resident,
    # nothing it never touches is brought in. Locking every mapping at once made a plant
    # node 532 MB resident (llvmlite's whole library, OpenBLAS's thread buffers: a plant
    # touches 126-180 MB) and, under SCHED_FIFO, held a CPU from every lower-priority
    # real-time task for a good part of a second while it faulted them in (issue 24)
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
        done.append("memory locked as touched")
    elif libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:  # a kernel before MCL_ONFAULT
        done.append("memory locked")
    else:
        done.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        raise ConfigError("--rt-priority", f"SCHED_FIFO {priority} refused ({exc}); it needs "
                          "root or CAP_SYS_NICE (or run without --rt-priority)") from None
    done.insert(0, f"SCHED_FIFO priority {priority}")
    gc.disable()
    done.append("cyclic GC off")
    return done


def leave_realtime() -> None:
    """Back to the default scheduler, then unlock: a node's end (freeing its locked memory)
    under FIFO would hold a CPU from the nodes still running for tens of ms."""
    try:
        if is_realtime():
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            libc.munlockall()
    except OSError:
        pass


def check_realtime(priority: int) -> None:
    """ConfigError now if SCHED_FIFO at `priority` will be refused (tried, then undone)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError) as exc:
        raise ConfigError("--rt-priority", f"SCHED_FIFO {priority} refused ({exc}); it needs "
                          "root or CAP_SYS_NICE (or run without --rt-priority)") from None


def is_realtime() -> bool:
    try:
        return os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
    except (OSError, AttributeError):
        return False
