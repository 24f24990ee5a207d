"""Run a command that gets SIGTERM when its parent dies: ``python -I -S parent_death.py PID CMD...``.

``bringup`` starts every node through this file (see :func:`wrap`). Between
its own start and ``execv`` of the node it asks Linux for a parent-death
signal, ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, which ``execv`` keeps: if
bringup dies, even by SIGKILL, the kernel sends the node SIGTERM and the node
takes its normal shutdown path (the bridge stops the wheels). If bringup died
before the ``prctl``, this process already has another parent than ``PID``:
it exits at once instead of starting the node.

Doing it here and not in ``subprocess``'s ``preexec_fn`` keeps Python code out
of the forked child of the multi-threaded bringup, where ``preexec_fn`` can
deadlock. Only the standard library is used (it runs with ``-I -S``).

The signal is sent when the *thread* that forked the child exits, so the
children must be started from a thread that lives as long as bringup (its
main thread).
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1
EXIT_PARENT_GONE = 128 + int(signal.SIGTERM)
"""Exit code when the parent was gone before the node could start (as if killed by SIGTERM)."""


def wrap(command: list[str], parent: int | None = None) -> list[str]:
    """Return ``command`` run through this file, bound to ``parent`` (default: this process).

    Parameters
    ----------
    command : list of str
        The executable (a path) and its arguments.
    parent : int, optional
        The pid whose death stops the command.
    """
    pid = os.getpid() if parent is None else parent
    return [sys.executable, '-I', '-S', os.path.abspath(__file__), str(pid), *command]


def set_parent_death_signal(signum: int) -> bool:
    """Ask the kernel to send ``signum`` to this process when its parent dies.

    Returns
    -------
    bool
        False where it is not available. Only Linux has ``PR_SET_PDEATHSIG``;
        elsewhere this is a no-op and a node outlives a SIGKILLed bringup
        (a SIGTERM, SIGINT, SIGHUP or SIGQUIT still stops it through bringup).
    """
    if not sys.platform.startswith('linux'):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def main(argv: list[str]) -> int:
    """Set the parent-death signal, check the parent, exec ``argv[1:]``; return only on failure."""
    if len(argv) < 2 or not argv[0].isdigit():
        print('usage: parent_death.py PID COMMAND [ARG...]', file=sys.stderr)
        return 2
    set_parent_death_signal(signal.SIGTERM)
    if os.getppid() != int(argv[0]):          # the parent died before the prctl
        return EXIT_PARENT_GONE
    os.execv(argv[1], argv[1:])
    return 127                                 # not reached: execv raises on failure


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
