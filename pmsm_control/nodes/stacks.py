"""``kill -USR1 <pid>``: every thread's Python stack to the node's stderr.

A node that stops answering (a service call, a topic) while its process lives is
stuck somewhere: in a lock, in a call into rmw, in a loop. faulthandler writes the
stacks from its C signal handler, without the GIL, so it answers even when a thread
holds the GIL or waits forever inside a C call (the frame that made the call shows).
The node goes on running afterwards. The soak sends it to a process that stops
answering and names the log (docs/soak.md).
"""
from __future__ import annotations

import faulthandler
import signal
import sys

DUMP_SIGNAL = signal.SIGUSR1


def dump_stacks_on_signal() -> None:
    """Install the SIGUSR1 handler (once per process; a second call replaces it)."""
    faulthandler.register(DUMP_SIGNAL, file=sys.stderr, all_threads=True, chain=False)
