"""Performance of the navigation graph: step time, pose -> cmd_vel latency, control rate.

Run::

    python -m ellipse_nav.benchmark_graph [--obstacles 10 40 160] [--samples 400]

Prints, for each obstacle count,

- ``step``: the controller node's own step (inputs -> navigator ->
  ``cmd_vel`` and telemetry published), measured in this process on a
  ``NavigationControllerNode`` with ``perf_counter``, one step every
  control period (20 ms) as the node runs them; then ``back to back``: the
  same steps without a pause, on a warm CPU, which is not what the running
  node gets. The step's clock advances one control period a step both ways
  (R12's clock is the steps' intervals: the robot never moves, so it
  follows a plan from about the 100th step on, with its sub-target 0.4 m
  ahead often in attraction). A line under each (``by kind``) splits the
  samples by what the step did (avoidance or attraction, on an R12 plan or
  not);
- ``latency``: from publishing a ``pose`` here to receiving the ``cmd_vel``
  it causes from a ``navigation_controller`` running as its own process
  (ping-pong: one pose, wait for its command, next pose; both ends rclpy,
  so this is the real end-to-end DDS + Python cost), while a third process
  sends the obstacles at ``ellipse_estimator``'s rate (20 Hz) and a fourth
  the nine ``ir/<name>`` ranges (nothing seen, ``+inf``) at
  ``khepera_bridge``'s cycle rate (50 Hz, 450 messages a second), as in the
  running graph (``--no-ir``: no ranges);
- ``rate``: with poses at 30 Hz (the camera) the gaps between consecutive
  ``cmd_vel``: the controller must command at least every control period
  (50 Hz); a gap above 1.5 periods counts as a miss;
- ``plan``: one R12 plan (``planner.plan_paths``, from the start to the
  goal round the same obstacles), which the controller computes in a worker
  thread whenever the robot has made no progress for ``replan_after``. The
  benchmark's robot never moves, so such plans run during the ``latency``
  and ``rate`` samples (about one per ``replan_after``; ``--no-replan``:
  none);
- ``encode``, ``decode``: writing the obstacles (Marker objects and rclpy's
  serializer, or the raw writer the estimator uses) and reading them (rclpy's
  deserializer, or the raw reader of the controller and the selector;
  :mod:`ellipse_nav.cdr`);
- ``floor``: the same ping-pong with an echo node (``pose`` -> a zero
  ``cmd_vel`` at once, rclpy in another process) instead of the
  controller: what rclpy and DDS cost on this machine before any
  computation, the part of ``latency`` no controller code can remove.

With ``--pauses MS [MS ...]`` it prints instead the ``step`` lines for a
sleep of each of those milliseconds before every step (the same steps each
time): what idling between steps costs the next one on this machine.

With ``--rules`` it prints instead, without ROS, the time of
``navigator.navigation_step`` alone for each obstacle count and several
rule sets (defaults, R2 off, R5 off, both off, the paper's rules), every
step computed and with the node's ``ObstacleCache``.

Use a ROS_DOMAIN_ID nobody else uses (``--domain``). The processes talk
over the transports ``bringup`` gives its graph (UDP only unless
``FASTDDS_BUILTIN_TRANSPORTS`` is set; :func:`ellipse_nav.bringup.transport_environment`).
"""
from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import math
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

import numpy as np

START = np.array([0.3, 0.3, 0.785])

IR_WATCHED = 'back'
"""The one ``ir/<name>`` the client also reads, to know that the IR stream has started."""


def random_obstacles(n: int, seed: int = 0) -> np.ndarray:
    """``n`` random ellipses in a 3 m x 3 m arena, none within 0.35 m of the start."""
    rng = np.random.default_rng(seed)
    rows = []
    while len(rows) < n:
        a = rng.uniform(0.05, 0.2)
        e = [rng.uniform(0, 3), rng.uniform(0, 3), a, rng.uniform(0.03, a), rng.uniform(-np.pi, np.pi)]
        if np.hypot(e[0] - START[0], e[1] - START[1]) > a + 0.35 \
                and np.hypot(e[0] - 2.7, e[1] - 2.7) > a + 0.2:
            rows.append(e)
    return np.array(rows).reshape(-1, 5)


def percentiles(samples: list[float]) -> str:
    """'p50 .. p99 .. max ..' in milliseconds ('no samples' for none)."""
    if len(samples) == 0:
        return 'no samples'
    s = np.asarray(samples) * 1e3
    return (f'p50 {np.percentile(s, 50):.3f} ms  p99 {np.percentile(s, 99):.3f} ms  '
            f'max {s.max():.3f} ms  (n={len(s)})')


RULE_SETS = {
    'defaults': {},
    'R2 off (merge_conflicts: false)': {'merge_conflicts': False},
    'R5 off (true_clearance: false)': {'true_clearance': False},
    'R2 and R5 off': {'merge_conflicts': False, 'true_clearance': False},
    'paper rules (R1-R7, R10 off)': {'switch_direction': False, 'merge_conflicts': False,
                                     'handover': False, 'wall_direction': False,
                                     'true_clearance': False, 'slow_turns': False,
                                     'escape': False},
}
"""Rule sets ``--rules`` times (NavGains overrides; R9 stays on in all)."""


NEAR_TARGET = START[:2] + 0.1 * np.array([math.cos(START[2]), math.sin(START[2])])
"""A target 0.1 m ahead of the start: the way there is clear (attraction only)."""


ATTRACTION_CASE = 'defaults in attraction (nothing in the way)'
"""The ``--rules`` case of a robot heading for :data:`NEAR_TARGET`."""


def navigator_step_times(n_obstacles: int, samples: int, overrides: dict,
                         cached: bool, attraction: bool = False) -> list[float]:
    """Time of ``navigation_step`` alone on one robot moving past ``n_obstacles`` [s].

    The robot avoids an obstacle on its way to (2.7, 2.7), or with
    ``attraction`` heads for :data:`NEAR_TARGET` with nothing in the way.
    """
    from ellipse_nav.core import control, navigator
    gains = control.NavGains(**overrides)
    obstacles = random_obstacles(n_obstacles)[None]
    valid = np.ones(obstacles.shape[:2], dtype=bool)
    target = NEAR_TARGET[None] if attraction else np.array([[2.7, 2.7]])
    memory = navigator.NavMemory.empty(1)
    cache = navigator.ObstacleCache(obstacles, valid, gains) if cached else None
    times = []
    for i in range(samples + 20):                    # the first 20 warm up
        pose = (START + [0.001 * (i % 50), 0.0, 0.0])[None]
        tic = time.perf_counter()
        navigator.navigation_step(pose, target, obstacles, valid, gains, memory, cache,
                                  dt=0.02)
        times.append(time.perf_counter() - tic)
    return times[20:]


def print_rules(obstacle_counts: list[int], samples: int) -> None:
    """Print ``navigation_step`` times per rule set, computed and cached."""
    cases = [(name, overrides, False) for name, overrides in RULE_SETS.items()]
    cases.append((ATTRACTION_CASE, {}, True))
    for n in obstacle_counts:
        for name, overrides, attraction in cases:
            for cached in (False, True):
                label = 'with the obstacle cache' if cached else 'every step computed'
                times = navigator_step_times(n, samples, overrides, cached, attraction)
                print(f'navigation_step {n:4d} obstacles, {name}, {label}: '
                      f'{percentiles(times)}', flush=True)


def plan_times(n_obstacles: int, samples: int = 20) -> list[float]:
    """Time of one R12 plan (``planner.plan_paths``) round ``n_obstacles`` obstacles [s]."""
    from ellipse_nav.core import control, planner
    gains, options = control.NavGains(), planner.ReplanOptions()
    obstacles = random_obstacles(n_obstacles)[None]
    valid = np.ones(obstacles.shape[:2], dtype=bool)
    times = []
    for i in range(samples + 2):                     # the first 2 warm up
        start = (START[:2] + [0.001 * i, 0.0])[None]
        tic = time.perf_counter()
        planner.plan_paths(start, np.array([[2.7, 2.7]]), obstacles, valid, gains.robot_radius,
                           options)
        times.append(time.perf_counter() - tic)
    return times[2:]


def _next_tick(tick: float, period: float, now: float) -> float:
    """The first tick of the grid ``tick + k period`` (k >= 1) at or after ``now`` [s].

    Taken when a step starts, as an rcl timer takes its next call time: a
    step late by less than a period is followed by one step at once, and
    the ticks a later step missed are skipped, not caught up (a run of
    steps back to back would be timed on a warm CPU).
    """
    tick += period
    if tick < now:
        tick += math.ceil((now - tick) / period) * period
    return tick


def step_times(n_obstacles: int, samples: int, domain: int, replan: bool = True,
               period: float = 0.02, pause: float | None = None
               ) -> tuple[list[float], list[str]]:
    """Time of ``NavigationControllerNode.step`` with ``n_obstacles`` obstacles [s].

    The step's clock advances by ``period`` [s] a step whatever the pause,
    so every way runs the same steps (R12's clock and R10's are the steps'
    intervals). ``pause`` None: one step every ``period`` of real time, as
    the node's control loop runs them; else a sleep of ``pause`` [s] before
    each step (0: back to back, on a warm CPU). Unpaced, each step comes
    after R12's worker thread has made the grid it was asked for (untimed:
    back to back the steps hold the GIL, so the thread takes a second or
    more instead of the tens of milliseconds it takes between paced steps).

    Returns
    -------
    (times, kinds) : tuple of list
        Each step's time [s] and :func:`step_kind`, in step order.
    """
    import rclpy
    from ellipse_nav.navigation_controller import NavigationControllerNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, args=[])
    node = NavigationControllerNode(context=ctx, parameter_overrides=[
        rclpy.parameter.Parameter('replan', value=replan)])
    try:
        obstacles = random_obstacles(n_obstacles)
        node._inputs.obstacles = obstacles
        node._inputs.obstacle_keys = [('map', i) for i in range(len(obstacles))]
        out, kinds = [], []
        tick = clock = time.monotonic()
        for i in range(samples + 20):
            if pause is None:
                time.sleep(max(0.0, tick - time.monotonic()))
                tick = _next_tick(tick, period, time.monotonic())   # as rcl: at the call
            else:
                if node._job is not None:
                    concurrent.futures.wait([node._job[0]])
                if pause > 0.0:
                    time.sleep(pause)
            clock += period
            node._inputs.pose = START + [0.001 * (i % 50), 0.0, 0.0]
            node._inputs.pose_time = clock
            node._inputs.obstacles_time = clock
            t0 = time.perf_counter()
            node.step(clock)
            out.append(time.perf_counter() - t0)
            kinds.append(step_kind(node))
        return out[20:], kinds[20:]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def print_pauses(obstacle_counts: list[int], samples: int, domain: int, replan: bool,
                 pauses_ms: list[float]) -> None:
    """Print the step after each pause [ms] (the same steps each time: :func:`step_times`)."""
    period = 1.0 / control_rate()
    for n in obstacle_counts:
        for pause in pauses_ms:
            times, kinds = step_times(n, samples, domain, replan, period, pause=pause * 1e-3)
            print(f'step     {n:4d} obstacles, after a {pause:g} ms pause: '
                  f'{percentiles(times)}', flush=True)
            print(f'  by kind: {by_kind(times, kinds)}', flush=True)


def step_kind(node) -> str:
    """What the controller's last step did: ``'avoidance'`` or ``'attraction'``, and R12.

    ``', on an R12 plan'`` is added when the step steered to a sub-target
    of R12's path (the plan's carrot: the node's ``_replanner`` follows one).
    """
    mode = 'avoidance' if node._memory.avoiding[0] else 'attraction'
    rp = node._replanner
    return mode + (', on an R12 plan' if rp is not None and rp.following()[0] else '')


def by_kind(times: list[float], kinds: list[str]) -> str:
    """The p50 and the count of each kind's times: ``'kind p50 .. ms (n=..); ...'``."""
    parts = []
    for kind in sorted(set(kinds)):
        s = np.asarray([t for t, k in zip(times, kinds) if k == kind]) * 1e3
        parts.append(f'{kind} p50 {np.percentile(s, 50):.3f} ms (n={s.size})')
    return '; '.join(parts) if parts else 'no samples'


class _Client:
    """The benchmark's own node: publishes poses/obstacles, times cmd_vel."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped, Twist
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import Range
        from visualization_msgs.msg import MarkerArray
        from ellipse_nav import qos
        self.rclpy = rclpy
        self.domain = domain
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain, args=[])
        self.node = rclpy.create_node('benchmark_graph_client', context=self.ctx)
        self.pose_pub = self.node.create_publisher(PoseStamped, 'pose', qos.SENSOR)
        self.arrivals: list[float] = []
        self.event = threading.Event()
        self.cmd_sub = self.node.create_subscription(Twist, 'cmd_vel', self._on_cmd,
                                                     qos.COMMAND)
        self._obstacles_seen = -1
        self._watch_obstacles = False     # read obstacle messages (only until the stream is up)
        self.node.create_subscription(MarkerArray, 'obstacles', self._on_obstacles,
                                      qos.LATCHED, raw=True)
        self.ir_seen = False
        self._ir_sub = None
        self._range_type, self._sensor_qos = Range, qos.SENSOR
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shut down under us, or a callback's bug
                if not self.ctx.ok():
                    return
                traceback.print_exc()

    def cmd_publishers(self) -> int:
        """How many publishers of ``cmd_vel`` this client's subscription has matched."""
        return self.cmd_sub.get_publisher_count()

    def wait_for_obstacles(self, n_obstacles: int, timeout: float) -> bool:
        """Wait until an ``obstacles`` message holds ``n_obstacles`` obstacles.

        Messages are read only while this waits, so that the 20 Hz stream
        costs the client nothing during the measurements (a raw take).
        """
        self._obstacles_seen, self._watch_obstacles = -1, True
        try:
            return _wait(lambda: self._obstacles_seen == n_obstacles, timeout)
        finally:
            self._watch_obstacles = False

    def _on_obstacles(self, raw: bytes) -> None:
        if self._watch_obstacles:
            from ellipse_nav import conversions
            self._obstacles_seen = len(conversions.raw_marker_array_to_ellipses(raw)[1])

    def wait_for_ir(self, timeout: float) -> bool:
        """Wait for a range on ``ir/IR_WATCHED``: the IR stream has started.

        The subscription lives only while this waits, so that the stream
        costs the client nothing during the measurements.
        """
        self.ir_seen = False
        self._ir_sub = self.node.create_subscription(
            self._range_type, f'ir/{IR_WATCHED}', self._on_ir, self._sensor_qos, raw=True)
        try:
            return _wait(lambda: self.ir_seen, timeout)
        finally:
            self.node.destroy_subscription(self._ir_sub)
            self._ir_sub = None

    def _on_ir(self, _raw: bytes) -> None:
        self.ir_seen = True

    def _on_cmd(self, _msg) -> None:
        self.arrivals.append(time.perf_counter())
        self.event.set()

    def publish_pose(self, pose) -> float:
        from ellipse_nav import conversions
        msg = conversions.array_to_pose_stamped(pose, 'world', self.node.get_clock().now().to_msg())
        t = time.perf_counter()
        self.pose_pub.publish(msg)
        return t

    def close(self) -> None:
        self.ctx.try_shutdown()
        self.thread.join(2.0)


def _wait(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def ping_pong(client: _Client, samples: int) -> tuple[list[float], int]:
    """Latencies [s] of ``samples`` poses, each sent when the last one's command came back.

    Returns the latencies and how many pings got no command within 0.5 s.
    """
    latencies, lost = [], 0
    for i in range(samples):
        client.event.clear()
        n_before = len(client.arrivals)
        t0 = client.publish_pose(START + [0.001 * (i % 50), 0.0, 0.0])
        if client.event.wait(0.5) and len(client.arrivals) > n_before:
            latencies.append(client.arrivals[n_before] - t0)
        else:
            lost += 1
        time.sleep(0.004)
    return latencies, lost


def _warm_up(client: _Client, timeout: float = 10.0) -> None:
    """Send poses until five commands have come back (or ``timeout`` [s])."""
    n0, end = len(client.arrivals), time.monotonic() + timeout
    while len(client.arrivals) < n0 + 5 and time.monotonic() < end:
        client.publish_pose(START)
        time.sleep(0.01)


def control_rate() -> float:
    """``navigation_controller``'s default control rate [Hz]."""
    from ellipse_nav.navigation_controller import SPECS
    return float(next(spec.default for spec in SPECS if spec.name == 'control_rate'))


def estimator_rate() -> float:
    """``ellipse_estimator``'s default rate [Hz]: how often the graph sends ``obstacles``."""
    from ellipse_nav.ellipse_estimator import SPECS
    return float(next(spec.default for spec in SPECS if spec.name == 'rate'))


def bridge_rate() -> float:
    """``khepera_bridge``'s default cycle rate [Hz]: how often the graph sends each ``ir/<name>``."""
    from ellipse_nav.khepera_bridge import SPECS
    return float(next(spec.default for spec in SPECS if spec.name == 'rate_hz'))


def latency_and_rate(client: _Client, n_obstacles: int, samples: int, ir: bool = True
                     ) -> tuple[list[float], list[float], int]:
    """Ping-pong latencies [s]; then cmd_vel gaps [s] with 30 Hz poses, and lost pings.

    Meanwhile another process sends ``n_obstacles`` obstacles at the
    estimator's rate, as ``ellipse_estimator`` does in the running graph,
    and with ``ir`` a third the IR ranges at the bridge's rate.
    """
    stream = _start([sys.executable, '-m', 'ellipse_nav.benchmark_graph', '--stream',
                     str(n_obstacles)], client.domain)
    ranges = None
    try:
        if ir:
            ranges = _start([sys.executable, '-m', 'ellipse_nav.benchmark_graph',
                             '--ir-stream'], client.domain)
            if not client.wait_for_ir(20.0):
                raise RuntimeError('no IR stream within 20 s')
        if not client.wait_for_obstacles(n_obstacles, 20.0):
            raise RuntimeError(f'no stream of {n_obstacles} obstacles within 20 s')
        _warm_up(client)      # the controller must be commanding (fresh pose and obstacles)
        latencies, lost = ping_pong(client, samples)
        # Control rate with 30 Hz poses for 3 s.
        time.sleep(0.05)
        start = len(client.arrivals)
        end = time.monotonic() + 3.0
        k = 0
        while time.monotonic() < end:
            client.publish_pose(START + [0.001 * (k % 50), 0.0, 0.0])
            k += 1
            time.sleep(1.0 / 30.0)
        gaps = list(np.diff(client.arrivals[start:]))
    finally:
        _stop(stream)
        if ranges is not None:
            _stop(ranges)
    return latencies, gaps, lost


def ir_stream_main() -> int:
    """Send every ``ir/<name>`` (``+inf``: nothing seen) at the bridge's rate, as it does.

    The stream starts once the controller has matched every topic (and the
    client ``ir/IR_WATCHED`` too), so the client's first range means that the
    controller gets them all.
    """
    from sensor_msgs.msg import Range
    from ellipse_nav import conversions, qos
    from ellipse_nav.core.ir import SENSOR_NAMES
    from ellipse_nav.khepera_bridge import SPECS
    defaults = {spec.name: spec.default for spec in SPECS}
    max_range, field_of_view = defaults['ir_max_range'], defaults['ir_field_of_view']

    def setup(node) -> None:
        pubs = [node.create_publisher(Range, f'ir/{name}', qos.SENSOR) for name in SENSOR_NAMES]
        need = [2 if name == IR_WATCHED else 1 for name in SENSOR_NAMES]
        started = []

        def send() -> None:
            if not started and any(p.get_subscription_count() < n for p, n in zip(pubs, need)):
                return
            started.append(True)
            stamp = node.get_clock().now().to_msg()
            for name, pub in zip(SENSOR_NAMES, pubs):
                pub.publish(conversions.make_range(math.inf, f'ir_{name}', stamp,
                                                   min_range=0.01, max_range=max_range,
                                                   field_of_view=field_of_view))
        node.create_timer(1.0 / bridge_rate(), send)
    return _spin_helper('benchmark_graph_ir', setup)


def stream_main(n_obstacles: int) -> int:
    """Send ``n_obstacles`` obstacles at the estimator's rate, once two nodes subscribe.

    The stream starts only when both the controller and the benchmark's
    client are matched (then goes on whatever the count), so that both get
    its first message.
    """
    from visualization_msgs.msg import MarkerArray
    from ellipse_nav import conversions, qos
    obstacles = random_obstacles(n_obstacles)

    def setup(node) -> None:
        pub = node.create_publisher(MarkerArray, 'obstacles', qos.LATCHED)
        started = []

        def send() -> None:
            if started or pub.get_subscription_count() >= 2:
                started.append(True)
                pub.publish(conversions.ellipse_groups_to_raw_marker_array(   # as the estimator
                    [(obstacles, list(range(n_obstacles)), 'map')], 'world',
                    node.get_clock().now().to_msg()))
        node.create_timer(1.0 / estimator_rate(), send)
    return _spin_helper('benchmark_graph_obstacles', setup)


def codec_times(n_obstacles: int, samples: int = 50) -> dict[str, list[float]]:
    """Times [s] to write and read ``n_obstacles`` obstacles, through rclpy and raw.

    Returns
    -------
    dict
        ``encode rclpy`` (Marker objects, then rclpy's serializer), ``encode
        raw`` (:func:`conversions.ellipse_groups_to_raw_marker_array`),
        ``decode rclpy`` (rclpy's deserializer, then the markers' ellipses)
        and ``decode raw`` (:func:`conversions.raw_marker_array_to_ellipses`),
        ``samples`` times each.
    """
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray
    from ellipse_nav import conversions
    ellipses, ids = random_obstacles(n_obstacles), list(range(n_obstacles))
    raw = conversions.ellipse_groups_to_raw_marker_array([(ellipses, ids, 'map')], 'world',
                                                         Time())
    steps = {
        'encode rclpy': lambda: serialize_message(conversions.ellipses_to_marker_array(
            ellipses, ids, 'map', 'world', Time())),
        'encode raw': lambda: conversions.ellipse_groups_to_raw_marker_array(
            [(ellipses, ids, 'map')], 'world', Time()),
        'decode rclpy': lambda: conversions.marker_array_to_ellipses(
            deserialize_message(raw, MarkerArray), 'world'),
        'decode raw': lambda: conversions.raw_marker_array_to_ellipses(raw, 'world'),
    }
    times: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(samples):
        for name, step in steps.items():
            tic = time.perf_counter()
            step()
            times[name].append(time.perf_counter() - tic)
    return times


def echo_main() -> int:
    """The floor's other end: answer every ``pose`` with a zero ``cmd_vel`` at once."""
    from geometry_msgs.msg import PoseStamped, Twist
    from ellipse_nav import qos

    def setup(node) -> None:
        pub = node.create_publisher(Twist, 'cmd_vel', qos.COMMAND)
        node.create_subscription(PoseStamped, 'pose', lambda _msg: pub.publish(Twist()),
                                 qos.SENSOR)
    return _spin_helper('benchmark_graph_echo', setup)


def _spin_helper(name: str, setup) -> int:
    """Run helper node ``name``, made by ``setup(node)``, until SIGINT/SIGTERM or parent death."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init(args=[])
    node = rclpy.create_node(name)
    parent = os.getppid()
    try:
        setup(node)
        # a benchmark killed outright (SIGKILL) cannot stop its helpers: they stop themselves
        node.create_timer(0.5, lambda: os.getppid() != parent and rclpy.try_shutdown())
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _start(argv: list[str], domain: int) -> subprocess.Popen:
    """Start a process on ROS domain ``domain``, in its own session, output discarded."""
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            start_new_session=True,
                            env={**os.environ, 'ROS_DOMAIN_ID': str(domain)})


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after 5 s.

    Not SIGINT: a benchmark started in the background by a shell script gets
    SIGINT ignored, its children inherit that, and they would never stop.
    """
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(5.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def floor(client: _Client, samples: int) -> tuple[list[float], int] | None:
    """Ping-pong with :func:`echo_main` in another process: rclpy's own round trip [s]."""
    proc = _start([sys.executable, '-m', 'ellipse_nav.benchmark_graph', '--echo'],
                  client.domain)
    try:
        if not _wait(lambda: client.pose_pub.get_subscription_count() > 0
                     and client.cmd_publishers() > 0, 20.0):
            print('the echo node did not come up in 20 s', file=sys.stderr)
            return None
        _warm_up(client)
        return ping_pong(client, samples)
    finally:
        _stop(proc)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the numbers."""
    p = argparse.ArgumentParser(prog='benchmark_graph', description=__doc__.split('\n')[0])
    p.add_argument('--obstacles', type=int, nargs='+', default=[10, 40, 160])
    p.add_argument('--samples', type=int, default=400)
    p.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', '57')))
    p.add_argument('--no-replan', action='store_true',
                   help='the controller without R12 (its robot never moves, so R12 plans '
                        'every replan_after seconds)')
    p.add_argument('--rules', action='store_true',
                   help='time navigation_step alone per rule set (no ROS graph)')
    p.add_argument('--pauses', type=float, nargs='+', metavar='MS',
                   help='time the step after a sleep of each of these [ms] instead '
                        '(in this process only; 0: back to back)')
    p.add_argument('--echo', action='store_true', help=argparse.SUPPRESS)   # floor's node
    p.add_argument('--no-ir', action='store_true',
                   help='no ir/<name> stream during the latency and rate samples')
    p.add_argument('--stream', type=int, help=argparse.SUPPRESS)   # the obstacles' node
    p.add_argument('--ir-stream', action='store_true', help=argparse.SUPPRESS)  # the ranges'
    args = p.parse_args(argv)
    if args.echo:
        return echo_main()
    if args.stream is not None:
        return stream_main(args.stream)
    if args.ir_stream:
        return ir_stream_main()
    if args.rules:
        print(f'benchmark_graph --rules: {os.cpu_count()} CPUs, {args.samples} samples per case',
              flush=True)
        print_rules(args.obstacles, args.samples)
        return 0
    print(f'benchmark_graph: ROS_DOMAIN_ID={args.domain}, {os.cpu_count()} CPUs, '
          f'{args.samples} samples per case', flush=True)
    from ellipse_nav.bringup import DDS_TRANSPORTS, transport_environment
    note = transport_environment(os.environ)     # the transports bringup gives its graph
    print(f'benchmark_graph: {note or DDS_TRANSPORTS + "=" + os.environ[DDS_TRANSPORTS]}',
          flush=True)
    with _discovery_on_this_host():
        if args.pauses is not None:
            print_pauses(args.obstacles, args.samples, args.domain, not args.no_replan,
                         args.pauses)
            return 0
        return _graph(args)


@contextlib.contextmanager
def _discovery_on_this_host():
    """ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set, for this process and its children."""
    before = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        yield
    finally:
        if before is None:
            del os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']


def _graph(args: argparse.Namespace) -> int:
    """Every measure but ``--rules``: in this process, then against real processes."""
    period = 1.0 / control_rate()
    for n in args.obstacles:
        paced, paced_kinds = step_times(n, args.samples, args.domain, not args.no_replan,
                                        period)
        warm, warm_kinds = step_times(n, args.samples, args.domain, not args.no_replan,
                                      period, pause=0.0)
        print(f'step     {n:4d} obstacles: {percentiles(paced)}; back to back '
              f'{percentiles(warm)}', flush=True)
        print(f'  by kind, every {period * 1e3:.0f} ms: {by_kind(paced, paced_kinds)}; '
              f'back to back: {by_kind(warm, warm_kinds)}', flush=True)
    for n in args.obstacles:
        print(f'plan     {n:4d} obstacles: {percentiles(plan_times(n))}', flush=True)
    for n in args.obstacles:
        times = codec_times(n)
        for kind in ('encode', 'decode'):
            print(f'{kind}   {n:4d} obstacles: rclpy {percentiles(times[kind + " rclpy"])}; '
                  f'raw {percentiles(times[kind + " raw"])}', flush=True)
    exe = Path(sys.executable).parent / 'navigation_controller'
    extra = ['--ros-args', '-p', 'replan:=false'] if args.no_replan else []
    proc = _start([str(exe), *extra], args.domain)
    client = _Client(args.domain)
    try:
        if not _wait(lambda: client.pose_pub.get_subscription_count() > 0, 20.0):
            print('navigation_controller did not subscribe to pose in 20 s', file=sys.stderr)
            return 1
        for n in args.obstacles:
            lat, gaps, lost = latency_and_rate(client, n, args.samples, not args.no_ir)
            misses = int(np.sum(np.asarray(gaps) > 1.5 * period))
            print(f'latency  {n:4d} obstacles: {percentiles(lat)}  lost {lost}', flush=True)
            print(f'rate     {n:4d} obstacles: poses at 30 Hz -> cmd_vel at '
                  f'{len(gaps) / max(sum(gaps), 1e-9):.1f} Hz, largest gap '
                  f'{max(gaps) * 1e3:.1f} ms, {misses} gaps > {1.5 * period * 1e3:.0f} ms '
                  f'of {len(gaps)}', flush=True)
        _stop(proc)
        if not _wait(lambda: client.pose_pub.get_subscription_count() == 0, 10.0):
            print('navigation_controller still subscribed 10 s after SIGTERM', file=sys.stderr)
            return 1
        echo = floor(client, args.samples)
        if echo is None:
            return 1
        print(f'floor    (an echo node: pose -> zero cmd_vel, no computation): '
              f'{percentiles(echo[0])}  lost {echo[1]}', flush=True)
    finally:
        client.close()
        if proc.poll() is None:
            _stop(proc)
    return 0


if __name__ == '__main__':
    sys.exit(main())
