"""Process supervision for ``bringup``: children, prefixed output, ordered stop.

``bringup`` is a plain script, not a ROS node: it starts every node of the
graph as a child process (its own process group, so a signal reaches the
node and anything it forks), prefixes each child's output with its name,
watches them, and stops them in a fixed order (controller first, then the
bridge, which zeroes the wheels, the simulated robot last), with SIGTERM and
then SIGKILL after a grace period. Every child also gets SIGTERM from the
kernel if bringup dies without stopping them (SIGKILL, a crash): see
:mod:`ellipse_nav.parent_death`.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence, TextIO

import yaml

from ellipse_nav import parent_death
from ellipse_nav.resources import config_path


def load_config(node_name: str) -> dict[str, Any]:
    """Return the ``ros__parameters`` of ``config/<node_name>.yaml``.

    A missing file is reported on stderr and gives ``{}`` (the node's
    defaults, which equal the shipped config).

    Raises
    ------
    ValueError
        If the file does not map ``<node_name>: ros__parameters:``.
    """
    path = config_path(f'{node_name}.yaml')
    if not path.is_file():
        print(f'[bringup] warning: {path} is missing: {node_name} runs on its code defaults',
              file=sys.stderr)
        return {}
    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream) or {}
    try:
        params = data[node_name]['ros__parameters']
    except (KeyError, TypeError):
        raise ValueError(f'{path}: expected "{node_name}: ros__parameters:" at the top') from None
    return dict(params or {})


def qualified_name(ns: str, node_name: str) -> str:
    """Return the fully qualified node name, e.g. ``/k3_1/navigation_controller``."""
    ns = normalise_ns(ns)
    return f'{ns}/{node_name}' if ns != '/' else f'/{node_name}'


def normalise_ns(ns: str | None) -> str:
    """Return ``ns`` as an absolute ROS namespace (``''`` -> ``'/'``, ``k3`` -> ``'/k3'``)."""
    ns = (ns or '').strip().strip('/')
    return '/' + ns if ns else '/'


def write_params_file(directory: Path, ns: str, node_name: str,
                      overrides: dict[str, Any]) -> Path:
    """Write the parameters of one child, keyed by its fully qualified name.

    A params file keyed ``navigation_controller:`` only matches the node in
    the root namespace, so ``bringup`` rewrites config/<node>.yaml under the
    node's fully qualified name, with the command-line overrides applied.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    params = load_config(node_name)
    params.update({name: _like(params.get(name), value) for name, value in overrides.items()})
    path = Path(directory) / f'{node_name}.yaml'
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump({qualified_name(ns, node_name): {'ros__parameters': params}}, stream)
    return path


def _like(default: Any, value: Any) -> Any:
    """``value`` as a float where the config's ``default`` is one and ``value`` an int.

    ``--param navigation_controller:goal_x=1`` reads as the integer 1, and a
    node refuses an integer for a double parameter at start-up (rclpy's
    InvalidParameterTypeException), so whole numbers given for double (or
    double-array) parameters are written as doubles. Anything else is kept.
    """
    def is_int(x):
        return isinstance(x, int) and not isinstance(x, bool)
    if isinstance(default, float) and is_int(value):
        return float(value)
    if isinstance(default, list) and default and all(isinstance(x, float) for x in default) \
            and isinstance(value, list):
        return [float(x) if is_int(x) else x for x in value]
    return value


@dataclass
class ChildSpec:
    """One child process of the graph.

    Attributes
    ----------
    name : str
        Node name, also the output prefix.
    executable : str
        One of the package's executables (:func:`find_executable`).
    params : dict
        Overrides of config/<name>.yaml.
    ready : callable, optional
        ``ready() -> bool``; bringup waits for it (with a deadline) before
        starting the next child, e.g. for the fake robot's pseudo-terminal.
    ready_timeout : float
        [s] deadline of ``ready``.
    """

    name: str
    executable: str
    params: dict[str, Any] = field(default_factory=dict)
    ready: Callable[[], bool] | None = None
    ready_timeout: float = 10.0


def find_executable(name: str) -> str:
    """Return the path of one of the package's executables, a sibling of the running one.

    Looked for next to the running script first (``sys.argv[0]``: a colcon
    install's ``lib/ellipse_nav/``, where ``ros2 run`` starts bringup and
    which is on no PATH, or a venv's ``bin/``), then next to the Python
    interpreter (``python -m ellipse_nav.bringup`` in a venv), then on PATH.

    Raises
    ------
    FileNotFoundError
        If none of those holds an executable ``name``; the message lists where.
    """
    script = Path(os.path.abspath(sys.argv[0])) if sys.argv and sys.argv[0] else None
    places = []
    if script is not None and script.is_file():
        places += [script.parent, script.resolve().parent]    # a link to it: where it is
    places.append(Path(sys.executable).parent)
    places += [Path(d) for d in os.environ.get('PATH', '').split(os.pathsep) if d]
    for directory in places:
        candidate = directory / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    where = f'next to {script}, ' if script is not None and script.is_file() else ''
    raise FileNotFoundError(f'executable {name!r} not found {where}next to {sys.executable} '
                            f'nor on PATH')


def write_line(out: TextIO, lock: threading.Lock, text: str) -> None:
    """Write one line to ``out`` under ``lock``; a closed or hung-up terminal drops it.

    After SIGHUP the terminal may be gone (``EIO``): bringup must still stop
    its children, and keep draining their output so that none blocks on a
    full pipe.
    """
    with lock:
        try:
            out.write(text + '\n')
            out.flush()
        except (OSError, ValueError):
            pass


class Child:
    """A running child: its process, and threads copying its output with a prefix.

    The process runs through :mod:`ellipse_nav.parent_death`, so it gets
    SIGTERM when the thread that created it exits: create children from a
    thread that lives as long as bringup (its main thread).
    """

    def __init__(self, spec: ChildSpec, command: list[str], out: TextIO,
                 lock: threading.Lock, prefix: str) -> None:
        self.spec = spec
        self.name = spec.name
        self._out = out
        self._lock = lock
        self._prefix = prefix
        self.process = subprocess.Popen(
            parent_death.wrap(command), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, process_group=0, env=os.environ.copy())
        self._threads = [threading.Thread(target=self._copy, args=(s,), daemon=True)
                         for s in (self.process.stdout, self.process.stderr)]
        for thread in self._threads:
            thread.start()

    @property
    def pid(self) -> int:
        """Process id (also the process group id)."""
        return self.process.pid

    def _copy(self, stream) -> None:
        for raw in iter(stream.readline, b''):
            line = raw.decode('utf-8', errors='replace').rstrip('\n')
            write_line(self._out, self._lock, f'{self._prefix} {line}')
        stream.close()

    def poll(self) -> int | None:
        """Return the exit code, or None while running."""
        return self.process.poll()

    def signal(self, signum: int) -> None:
        """Send ``signum`` to the child's process group (ignored if gone)."""
        try:
            os.killpg(self.process.pid, signum)
        except (ProcessLookupError, PermissionError):
            pass

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the exit; return True if it exited."""
        try:
            self.process.wait(timeout=max(0.0, timeout))
            return True
        except subprocess.TimeoutExpired:
            return False

    def join_output(self, timeout: float = 1.0) -> None:
        """Wait for the output threads to drain (after the exit)."""
        for thread in self._threads:
            thread.join(timeout)


class StartupInterrupted(RuntimeError):
    """A stop was requested (a signal) while bringup was starting the children."""


class ChildDied(RuntimeError):
    """A child exited while bringup waited for one to be ready.

    Attributes
    ----------
    name : str
        The child that died.
    code : int
        Its Popen return code (negative: the signal).
    """

    def __init__(self, name: str, code: int) -> None:
        super().__init__(f'{name} died during start-up ({describe_exit(code)})')
        self.name, self.code = name, code


def describe_exit(code: int) -> str:
    """Return 'exit code 3' or 'signal SIGKILL' for a Popen return code."""
    if code < 0:
        try:
            return f'signal {signal.Signals(-code).name}'
        except ValueError:
            return f'signal {-code}'
    return f'exit code {code}'


class Supervisor:
    """Starts children in order, watches them, stops them in a given order.

    Parameters
    ----------
    ns : str
        Namespace of every child (``/`` for none).
    stop_order : sequence of sequences of str
        Stop stages: node names stopped together; a stage starts when the
        previous one has exited. Children not listed are stopped just before
        the last stage.
    grace : float
        [s] between SIGTERM and SIGKILL for one child.
    total_budget : float
        [s] the whole stop may take; past it the rest get SIGKILL at once.
    out : text stream
        Where the prefixed output goes.
    """

    def __init__(self, ns: str, stop_order: Sequence[Sequence[str]], grace: float = 1.5,
                 total_budget: float = 4.0, out: TextIO | None = None) -> None:
        self.ns = normalise_ns(ns)
        self.stop_order = list(stop_order)
        self.grace = grace
        self.total_budget = total_budget
        self.out = out if out is not None else sys.stdout
        self.lock = threading.Lock()
        self.children: list[Child] = []
        self._tmp = tempfile.TemporaryDirectory(prefix='ellipse_nav_bringup_')
        self.culprit: tuple[str, int] | None = None

    def log(self, text: str) -> None:
        """Print a line prefixed ``[bringup]``."""
        write_line(self.out, self.lock, f'[bringup] {text}')

    def command(self, spec: ChildSpec) -> list[str]:
        """Return the command line of a child."""
        params = write_params_file(Path(self._tmp.name), self.ns, spec.name, spec.params)
        cmd = [find_executable(spec.executable), '--ros-args', '--params-file', str(params)]
        if self.ns != '/':
            cmd += ['-r', f'__ns:={self.ns}']
        return cmd

    def start(self, spec: ChildSpec, should_abort: Callable[[], bool]) -> Child:
        """Start one child and wait until it is ready.

        Raises
        ------
        StartupInterrupted
            If ``should_abort()`` is true before the start or during the wait.
        ChildDied
            If a child exits while bringup waits.
        RuntimeError
            If ``ready`` times out.
        """
        if should_abort():
            raise StartupInterrupted(f'interrupted before starting {spec.name}')
        prefix = f'[{spec.name}]' if self.ns == '/' else f'[{self.ns.strip("/")}/{spec.name}]'
        child = Child(spec, self.command(spec), self.out, self.lock, prefix)
        self.children.append(child)
        self.log(f'started {spec.name} (pid {child.pid})')
        if spec.ready is None:
            return child
        deadline = time.monotonic() + spec.ready_timeout
        while not spec.ready():
            dead = self.first_dead()
            if dead is not None:
                raise ChildDied(*dead)
            if should_abort():
                raise StartupInterrupted(f'interrupted while waiting for {spec.name}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'{spec.name} not ready after {spec.ready_timeout:.1f} s')
            child.wait(0.05)
        return child

    def first_dead(self) -> tuple[str, int] | None:
        """Return ``(name, code)`` of the first child found exited, else None."""
        for child in self.children:
            code = child.poll()
            if code is not None:
                if self.culprit is None:
                    self.culprit = (child.name, code)
                return child.name, code
        return None

    def wait_any(self, timeout: float) -> None:
        """Block up to ``timeout`` [s] on the first child's process state."""
        if self.children:
            self.children[0].wait(timeout)
        else:
            time.sleep(timeout)

    def _stages(self) -> list[list[Child]]:
        """Children grouped by stop stage; a stage is stopped only after the previous one."""
        by_name = {c.name: c for c in self.children}
        stages = [[by_name[n] for n in stage if n in by_name] for stage in self.stop_order]
        listed = {c.name for stage in stages for c in stage}
        rest = [c for c in reversed(self.children) if c.name not in listed]
        if rest:
            stages.insert(len(stages) - 1 if len(stages) > 1 else len(stages), rest)
        return [stage for stage in stages if stage]

    def stop(self) -> None:
        """Stop every child stage by stage: SIGTERM, wait ``grace``, SIGKILL; then clean up.

        Each stage gets at most ``grace`` and the whole stop at most
        ``total_budget``; a child still running then is killed (SIGKILL)."""
        end = time.monotonic() + self.total_budget
        stages = self._stages()
        for index, stage in enumerate(stages):
            running = [c for c in stage if c.poll() is None]
            for child in running:
                child.signal(signal.SIGTERM)
            # Later stages must keep some of the budget.
            left = max(0.0, end - time.monotonic())
            stage_deadline = time.monotonic() + min(self.grace, left / (len(stages) - index))
            for child in running:
                if child.wait(stage_deadline - time.monotonic()):
                    self.log(f'stopped {child.name} ({describe_exit(child.poll())})')
                else:
                    self.log(f'{child.name} did not stop in time after SIGTERM: SIGKILL')
                    child.signal(signal.SIGKILL)
                    child.wait(1.0)
        for child in self.children:
            child.signal(signal.SIGKILL)  # anything left in a child's process group
            child.join_output()
        self._tmp.cleanup()
