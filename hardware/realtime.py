"""Low-latency scheduling for the real-time threads (the control loop, the emulator's bus thread).

On Linux 6.6+ (the EEVDF scheduler) a ``SCHED_OTHER`` thread may ask for a shorter time slice
(``sched_setattr`` with ``sched_runtime``, 0.1-100 ms; no privilege needed). A shorter slice gives the
thread an earlier virtual deadline when it wakes, so it preempts CPU-bound neighbours sooner; it does
not raise its share of the CPU (nice is unchanged). On a loaded machine this is what keeps the
twin's bus answering inside the 8 ms cycle: measured on 2 shared cores at load ~7, the emulator thread
woke a median 1.4 ms (p90 6.7 ms) late from its reply deadline with the default slice.

:func:`request_short_slice` is best effort: it returns False (and changes nothing) where the kernel
or the platform does not offer it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform
import sys

_SYS_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274}


class _SchedAttr(ctypes.Structure):
    _fields_ = [("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32), ("sched_flags", ctypes.c_uint64),
                ("sched_nice", ctypes.c_int32), ("sched_priority", ctypes.c_uint32),
                ("sched_runtime", ctypes.c_uint64), ("sched_deadline", ctypes.c_uint64),
                ("sched_period", ctypes.c_uint64), ("sched_util_min", ctypes.c_uint32),
                ("sched_util_max", ctypes.c_uint32)]


def request_short_slice(slice_s: float = 0.0005) -> bool:
    """Ask the scheduler for a ``slice_s`` time slice for the calling thread (SCHED_OTHER, nice kept)."""
    number = _SYS_SCHED_SETATTR.get(platform.machine())
    if not sys.platform.startswith("linux") or number is None:
        return False
    try:
        import os

        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        attr = _SchedAttr()
        attr.size = ctypes.sizeof(attr)
        attr.sched_policy = 0  # SCHED_OTHER
        attr.sched_nice = os.getpriority(os.PRIO_PROCESS, 0)
        attr.sched_runtime = int(max(100e-6, min(0.1, slice_s)) * 1e9)
        return libc.syscall(number, 0, ctypes.byref(attr), 0) == 0
    except (OSError, AttributeError, ValueError):
        return False
