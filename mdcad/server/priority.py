"""The daemon's scheduling priority (``pipeline.nice``).

A capture box often runs a game beside mdcad; on a loaded machine the scheduler shares the cores
between the game's busy threads and the daemon's stages alike, and a tracker step preempted by them
is what makes the stream's latency tail (``docs/reliability.md`` section 12). ``pipeline.nice`` is
the nice value the daemon runs at: set once at start, before any thread or camera process exists,
so that every stage thread and the simulated cameras' renderers (which run another
``RENDERER_CAMERA_NICE`` levels above the daemon, ``mdcad/sensors/simulated.py``) inherit it.

The priority is only ever raised: a daemon started at a higher priority than configured keeps it,
one started nicer than configured (``nice -n 10 mdcad run``) is raised to the configured value. A
system that refuses (no root, no ``CAP_SYS_NICE``, an ``RLIMIT_NICE`` that does not permit it; the
systemd unit's ``LimitNICE=-10`` permits it) leaves the daemon at its priority, with one INFO line.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger("mdcad.priority")

__all__ = ["apply_nice", "current_nice"]


def current_nice() -> int:
    """The calling thread's nice value (Linux: per thread, inherited by threads started later)."""
    return os.getpriority(os.PRIO_PROCESS, 0)


def apply_nice(target: int | None) -> tuple[int, str | None]:
    """Raise this process's priority to nice ``target`` (None: leave it). Returns ``(nice now,
    why it was not raised or None)``."""
    now = current_nice()
    if target is None or target >= now:
        return now, None
    try:
        os.setpriority(os.PRIO_PROCESS, 0, target)
    except OSError as exc:
        why = f"the system refused nice {target} ({exc.strerror or exc}); running at nice {now}"
        log.info("priority: %s", why)
        return now, why
    return current_nice(), None
