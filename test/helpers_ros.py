"""Shared helpers for tests that run real ROS processes.

- :func:`ros_env`: environment for one test module (its own ROS_DOMAIN_ID,
  discovery limited to localhost).
- :class:`NodeProcess`: start an executable in its own process group with
  its output in a log file; ``stop()`` sends SIGINT (or any signal), waits,
  then kills the group; use it from a fixture finalizer.
- :class:`Probe`: a node in a private rclpy Context spun in a background
  thread, with ``wait_for(predicate, timeout)`` and ``wait_matched(endpoint)``
  deadlines (never fixed sleeps for discovery).

Typical use::

    ENV = ros_env(21)

    @pytest.fixture(scope='module')
    def robot(tmp_path_factory):
        proc = NodeProcess(['fake_khepera', '--ros-args', '-p', 'seed:=1'], ENV,
                           tmp_path_factory.mktemp('logs'))
        yield proc
        proc.stop()
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[1]


def ros_env(domain_id: int, **extra: str) -> dict:
    """Return ``os.environ`` with ``ROS_DOMAIN_ID`` = ``domain_id``, localhost discovery."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
    env.update(extra)
    return env


class NodeProcess:
    """A node executable running in its own process group.

    Parameters
    ----------
    argv : sequence of str
        Executable (looked up next to the interpreter, i.e. in the venv's bin)
        and its arguments. If the console script is not installed there,
        ``python -m ellipse_nav.<executable>`` runs instead (from the source tree).
    env : dict
        From :func:`ros_env`.
    log_dir : pathlib.Path
        ``<executable>-<pid>.log`` is written here (stdout and stderr).
    """

    def __init__(self, argv: Sequence[str], env: dict, log_dir: Path):
        exe = BIN / argv[0]
        if exe.exists():
            cmd = [str(exe), *argv[1:]]
        else:
            cmd = [sys.executable, '-m', f'ellipse_nav.{argv[0]}', *argv[1:]]
        log_dir = Path(log_dir)
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f'{Path(argv[0]).name}-{time.monotonic_ns()}.log'
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True, cwd=REPO)

    @property
    def alive(self) -> bool:
        """True while the process runs."""
        return self.proc.poll() is None

    def log(self) -> str:
        """Everything the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def stop(self, sig: int = signal.SIGINT, timeout: float = 5.0) -> int | None:
        """Signal the process group, wait ``timeout`` s, then SIGKILL it; return the exit code."""
        if self.alive:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                pass
        if self.alive:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(5.0)
        self._log.close()
        return self.proc.returncode


def wait_until(predicate: Callable[[], bool], timeout: float, period: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` s pass; return its last value."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return bool(predicate())
        time.sleep(period)


class Spinner:
    """Spin ``executor`` in a daemon thread until ``context`` shuts down.

    rclpy re-raises a callback's exception from ``spin_once``; in a thread it
    would be lost (a node that crashed would look like one that ignored its
    input). The spinner stops at the first one, as the node's process would,
    and :meth:`join` raises it in the test.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        With the nodes to spin already added.
    context : rclpy.Context
        The executor's context.
    period : float
        ``spin_once`` timeout [s].
    """

    def __init__(self, executor, context, period: float = 0.02) -> None:
        self.error: BaseException | None = None
        self._executor = executor
        self._context = context
        self._period = period
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._context.ok() and not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=self._period)
            except Exception as exc:  # noqa: BLE001 - kept for raise_error()
                if self._context.ok():      # not a shutdown under it: a callback's own error
                    self.error = exc
                return

    def stop(self, timeout: float = 2.0) -> None:
        """Stop spinning and wait for the thread (before destroying the nodes)."""
        self._stop.set()
        self._thread.join(timeout)
        if self._thread.is_alive():       # a callback that blocks: take its context away
            self._context.try_shutdown()
            self._thread.join(timeout)
            assert not self._thread.is_alive(), f'the spin thread did not stop in {2 * timeout} s'

    def raise_error(self) -> None:
        """Raise what a callback raised, if one did."""
        if self.error is not None:
            raise AssertionError(f'a callback raised in the spin thread: {self.error!r}') \
                from self.error

    def join(self, timeout: float = 2.0) -> None:
        """Wait for the thread (after shutting the context down); raise a callback's error."""
        self._thread.join(timeout)
        self.raise_error()


class LogRecorder:
    """Stands in for a node's logger: keeps every ``(level, message)`` it is given.

    Install with ``node.get_logger = lambda: recorder`` (the node's own code
    looks the method up on each call).
    """

    def __init__(self) -> None:
        self.records: list[tuple[str, str]] = []

    def __getattr__(self, level):
        return lambda message, **_: self.records.append((level, str(message)))

    def logged(self, level: str, *words: str) -> bool:
        """Has a message of ``level`` with all of ``words`` been logged?"""
        return any(lv == level and all(w in m for w in words) for lv, m in list(self.records))

    def warned(self, *words: str) -> bool:
        """Has a warning with all of ``words`` been logged?"""
        return self.logged('warn', *words)


class Probe:
    """A test node in a private Context, spun in a daemon thread.

    Parameters
    ----------
    name : str
        Node name.
    domain_id : int
        ROS_DOMAIN_ID for this context (must match the processes under test).
    """

    def __init__(self, name: str, domain_id: int):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spinner = Spinner(self.executor, self.context, 0.05)

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``predicate()`` is true (callbacks run in the spin thread)."""
        return wait_until(predicate, timeout)

    def wait_matched(self, endpoint, timeout: float = 10.0) -> bool:
        """Wait until a publisher has a matched subscriber, or a subscription a publisher.

        Matched, not only discovered: an endpoint of incompatible QoS does not count.
        """
        if hasattr(endpoint, 'get_subscription_count'):
            return wait_until(lambda: endpoint.get_subscription_count() > 0, timeout)
        return wait_until(lambda: endpoint.get_publisher_count() > 0, timeout)

    def close(self) -> None:
        """Shut the context down, join the spin thread; raise what a callback raised.

        It may raise: call it after the rest of a clean-up (or in a ``finally``).
        """
        self.context.try_shutdown()
        self.spinner.join()


class CommandFeed:
    """Feeds a controller ``pose`` (fixed) and ``obstacles`` at 50 Hz; records ``cmd_vel``.

    Parameters
    ----------
    probe : Probe
        The node that publishes and listens (its spin thread runs the callbacks).
    pose : tuple of float
        ``(x, y, theta)`` sent every period [m, m, rad].
    """

    def __init__(self, probe: Probe, pose: tuple[float, float, float]) -> None:
        import numpy as np
        from geometry_msgs.msg import Twist
        from visualization_msgs.msg import MarkerArray

        from ellipse_nav import conversions, qos
        self.probe, self.pose = probe, pose
        self.lock = threading.Lock()
        self.cmds: list[tuple[float, float, float]] = []
        self.obstacles = np.zeros((0, 5))
        node = probe.node
        self.pose_pub = node.create_publisher(conversions.PoseStamped, 'pose', qos.SENSOR)
        self.obs_pub = node.create_publisher(MarkerArray, 'obstacles', qos.LATCHED)
        self.cmd_sub = node.create_subscription(Twist, 'cmd_vel', self._on_cmd, qos.COMMAND)
        node.create_timer(0.02, self._tick)

    def _on_cmd(self, msg) -> None:
        with self.lock:
            self.cmds.append((time.monotonic(), msg.linear.x, msg.angular.z))

    def _tick(self) -> None:
        from ellipse_nav import conversions
        stamp = self.probe.node.get_clock().now().to_msg()
        self.pose_pub.publish(conversions.array_to_pose_stamped(self.pose, 'world', stamp))
        self.obs_pub.publish(conversions.ellipses_to_marker_array(
            self.obstacles, list(range(len(self.obstacles))), 'map', 'world', stamp))

    def commands_after(self, t: float):
        """``(v, w)`` rows of the commands received after ``t`` (monotonic) [m/s, rad/s]."""
        import numpy as np
        with self.lock:
            return np.array([(v, w) for (tt, v, w) in self.cmds if tt > t]).reshape(-1, 2)
