"""khepera_bridge against fake_khepera, through a real pty and real rclpy processes.

Two set-ups, each a fake robot process + a bridge process:
- clean: a wall 5 cm ahead of the front IR sensors; odometry, IR, NaN refusal,
  shutdown stop;
- faulty: the bridge starts before the port exists, the fake injects garbage
  bytes and dropped replies and disconnects for 1 s.
What reaches the "wire" is read from the fake's trace file (every received line).
"""
import math
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.time import Time
from sensor_msgs.msg import Range

from ellipse_nav import conversions, qos
from ellipse_nav.core import khepera as k3
from helpers_ros import NodeProcess, Probe, ros_env, wait_until

DOMAIN_CLEAN, DOMAIN_FAULTY = 14, 15
SENSOR_RADIUS, FRONT_HEADING = 0.065, math.radians(13.0)
# a flat wall (thin ellipse, major axis along y) whose near face is at x = WALL_X, so the
# front sensors' axis rays (13 deg off forward, from 65 mm) meet it after exactly 0.05 m
WALL_X = SENSOR_RADIUS * math.cos(FRONT_HEADING) + 0.05 * math.cos(FRONT_HEADING)
WALL_B = 0.02
CMD_TIMEOUT = 0.3
# the stop goes out on the first 20 ms cycle after cmd_timeout; the rest is DDS delivery and
# scheduling on a loaded 2-core machine (0.064 s seen at load average 12)
SLACK = 0.15
# counters start 3000 pulses (92 mm) below the signed 32-bit limit: the straight run wraps them
ENCODER_START = 2 ** 31 - 3000


def _world(path, obstacles):
    lines = ['name: test', 'arena: [-1.5, 1.5, -1.5, 1.5]',
             'robot: {x: 0.0, y: 0.0, theta: 0.0, radius: 0.065}',
             'target: {x: 1.0, y: 1.0, radius: 0.05}', 'obstacles:' + ('' if obstacles else ' []')]
    lines += [f'  - {{x: {x!r}, y: {y!r}, A: {a!r}, B: {b!r}, omega: {w!r}}}'
              for x, y, a, b, w in obstacles]
    path.write_text('\n'.join(lines) + '\n')
    return path


def _trace(path):
    """[(wall time, line)] of everything the fake received."""
    rows = []
    for raw in path.read_text().splitlines():
        stamp, _, line = raw.partition(' ')
        rows.append((float(stamp), line))
    return rows


def _commanded_interval(trace, since):
    """Seconds the wire held a non-zero D after ``since``: each one lasts until the next D.

    A stream gap longer than ``cmd_timeout`` on a loaded machine makes the bridge send
    D,l0,l0 (its safety rule) until the next cmd_vel: that pause is not motion time.
    """
    rows = [(t, _speeds(line)) for t, line in _trace(trace) if line.startswith('D') and t > since]
    return sum(t_next - t for (t, s), (t_next, _) in zip(rows, rows[1:]) if s != (0, 0))


def _speeds(line):
    return k3.parse_command(line.encode(), strip_prefix=True).args


class Rig:
    """A probe node that streams cmd_vel and records odom, ir/* and /diagnostics."""

    def __init__(self, domain):
        self.probe = Probe(f'bridge_test_probe_{domain}', domain)
        node = self.probe.node
        self.cmd_pub = node.create_publisher(Twist, 'cmd_vel', qos.COMMAND)
        self.odom: list[Odometry] = []
        self.ranges: dict[str, Range] = {}
        self.diagnostics: list[DiagnosticArray] = []
        self.truth: list[PoseStamped] = []
        node.create_subscription(PoseStamped, 'sim/pose', self.truth.append, qos.SENSOR)
        node.create_subscription(Odometry, 'odom', self.odom.append, qos.SENSOR)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append,
                                 qos.TELEMETRY)
        self.range_stamps: list[tuple[float, str]] = []   # (header stamp [s], sensor)
        for name in k3.IR_NAMES[:9]:
            node.create_subscription(Range, f'ir/{name}',
                                     lambda m, n=name: self._on_range(n, m), qos.SENSOR)
        self.command = None
        self.published: list[float] = []           # wall time of each cmd_vel sent [s]
        node.create_timer(0.05, self._stream)

    def _on_range(self, name, msg):
        self.ranges[name] = msg
        self.range_stamps.append((conversions.stamp_to_seconds(msg.header.stamp), name))

    def sensors_after(self, t):
        """The sensors of the ranges stamped after ``t`` [s, wall], each once per range."""
        return [n for stamp, n in list(self.range_stamps) if stamp > t]

    def _stream(self):
        command = self.command
        if command is not None:
            self.published.append(time.time())     # before: never later than the send
            self.cmd_pub.publish(command)

    def send(self, v, w):
        """Publish at once, then keep streaming at 20 Hz."""
        msg = Twist()
        msg.linear.x, msg.angular.z = float(v), float(w)
        self.command = msg
        self.published.append(time.time())
        self.cmd_pub.publish(msg)

    def silence(self):
        """Stop publishing cmd_vel; return the wall time of the last publish (upper bound)."""
        self.command = None
        return time.time()

    def pose(self):
        return conversions.odometry_to_arrays(self.odom[-1])[0]

    def true_pose(self):
        return conversions.pose_stamped_to_array(self.truth[-1])

    def settle(self, timeout=5.0):
        """Wait until odom and the ground truth both stop changing (the robot is at rest)."""
        def still():
            a, ta = self.pose(), self.true_pose()
            time.sleep(0.15)
            return np.allclose(a, self.pose(), atol=1e-5) and \
                np.allclose(ta, self.true_pose(), atol=1e-5)
        assert wait_until(still, timeout), 'the robot did not come to rest'

    def diag_values(self):
        status = self.diagnostics[-1].status[0]
        return {kv.key: kv.value for kv in status.values}


@pytest.fixture(scope='module')
def clean(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('clean')
    world = _world(tmp / 'wall.yaml', [(WALL_X + WALL_B, 0.0, 0.3, WALL_B, math.pi / 2)])
    device, trace = str(tmp / 'k3'), tmp / 'trace.txt'
    env = ros_env(DOMAIN_CLEAN)
    fake = NodeProcess(['fake_khepera', '--ros-args', '-p', f'world_file:={world}',
                        '-p', f'device_path:={device}', '-p', f'trace_file:={trace}',
                        '-p', 'seed:=3', '-p', f'encoder_start:={ENCODER_START}'], env, tmp)
    assert wait_until(lambda: (tmp / 'k3').exists(), 15.0), fake.log()
    bridge = NodeProcess(['khepera_bridge', '--ros-args', '-p', f'port:={device}',
                          '-p', f'cmd_timeout:={CMD_TIMEOUT}'], env, tmp)
    rig = Rig(DOMAIN_CLEAN)
    try:
        assert rig.probe.wait_matched(rig.cmd_pub, 20.0), bridge.log()
        assert rig.probe.wait_for(lambda: len(rig.odom) > 5 and len(rig.ranges) == 9
                                  and len(rig.truth) > 5, 15.0), \
            bridge.log() + fake.log()
        yield rig, fake, bridge, trace
    finally:
        bridge.stop()
        fake.stop()
        rig.probe.close()


def test_obstacle_5cm_ahead_reads_on_the_front_sensors_and_inf_behind(clean):
    rig, *_ = clean
    t0 = rig.probe.node.get_clock().now().nanoseconds    # readings taken from now on
    assert rig.probe.wait_for(lambda: all(
        Time.from_msg(m.header.stamp).nanoseconds > t0 for m in list(rig.ranges.values())), 5.0)
    front = [rig.ranges['front_left'].range, rig.ranges['front_right'].range]
    print(f'front_left {front[0]:.4f} m, front_right {front[1]:.4f} m, '
          f'back {rig.ranges["back"].range}')
    assert front == pytest.approx([0.05, 0.05], abs=0.01)
    assert rig.ranges['back'].range == math.inf
    assert rig.ranges['front_left'].radiation_type == Range.INFRARED
    assert rig.ranges['front_left'].header.frame_id == 'ir_front_left'


def test_pure_rotation_gives_the_right_yaw(clean):
    rig, fake, bridge, trace = clean
    yaw0, true0, t0 = rig.pose()[2], rig.true_pose(), time.time()
    rig.send(0.0, math.pi / 4)
    time.sleep(2.0)
    rig.send(0.0, 0.0)
    rig.settle()
    pose, true1 = rig.pose(), rig.true_pose()
    turned = (pose[2] - yaw0 + math.pi) % (2 * math.pi) - math.pi
    true_turn = (true1[2] - true0[2] + math.pi) % (2 * math.pi) - math.pi
    wire = _commanded_interval(trace, t0)
    print(f'rotation: pi/4 rad/s commanded for {wire:.3f} s on the wire (2 s asked) -> odom '
          f'yaw {turned:.4f} rad, expected {math.pi / 4 * wire:.4f}, true {true_turn:.4f}; '
          f'drift {math.hypot(*pose[:2]):.5f} m')
    assert wire == pytest.approx(2.0, abs=0.4)   # delivery jitter on a loaded machine
    assert turned == pytest.approx(math.pi / 4 * wire, rel=0.05)
    assert turned == pytest.approx(true_turn, abs=0.01)
    assert math.hypot(*pose[:2]) < 0.005


def test_straight_0_1_m_s_for_2_s_gives_0_2_m(clean):
    rig, fake, bridge, trace = clean
    start, true0, t0 = rig.pose(), rig.true_pose(), time.time()
    rig.send(0.1, 0.0)
    time.sleep(2.0)
    rig.send(0.0, 0.0)
    rig.settle()
    end, true1 = rig.pose(), rig.true_pose()
    d = end[:2] - start[:2]
    heading = np.array([math.cos(start[2]), math.sin(start[2])])
    along, across = float(d @ heading), float(d[0] * heading[1] - d[1] * heading[0])
    true_along = float(np.hypot(*(true1[:2] - true0[:2])))
    wire = _commanded_interval(trace, t0)
    print(f'straight: 0.1 m/s commanded for {wire:.3f} s on the wire (2 s asked) -> odom '
          f'{along:.4f} m along the heading, expected {0.1 * wire:.4f}, true {true_along:.4f} '
          f'(lateral {across:.5f} m)')
    assert wire == pytest.approx(2.0, abs=0.4)   # delivery jitter on a loaded machine
    assert along == pytest.approx(0.1 * wire, rel=0.05)
    assert along == pytest.approx(true_along, abs=0.002)      # across the 32-bit wrap

    assert abs(across) < 0.01
    assert rig.odom[-1].header.frame_id == 'odom' and rig.odom[-1].child_frame_id == 'base_link'
    assert rig.odom[-1].pose.covariance[0] > 0


def test_nan_inf_and_huge_cmd_vel_never_reach_the_port(clean):
    rig, fake, bridge, trace = clean
    # a cmd_timeout longer than the bad commands last: only the refusal can stop the wheels
    assert _set_parameter(rig, 'cmd_timeout', 5.0).successful
    try:
        rig.send(0.05, 0.0)
        time.sleep(0.3)                           # pacing: moving before the bad commands
        t_bad = time.time()
        for bad in [(math.nan, 0.0), (0.0, math.inf), (1e12, 0.0), (0.0, -math.inf)]:
            rig.send(*bad)
            time.sleep(0.15)                      # pacing: the bad commands 150 ms apart
        t_good = time.time()
        rig.send(0.0, 0.0)
        assert wait_until(lambda: any(t > t_good and line.startswith('D')
                                      for t, line in _trace(trace)), 5.0)
    finally:
        rig.send(0.0, 0.0)                        # whatever failed, no bad command streams on
        restored = _set_parameter(rig, 'cmd_timeout', CMD_TIMEOUT).successful
    assert restored, 'cmd_timeout not restored: the next tests would wait 5 s for a stop'
    rows = _trace(trace)
    speeds = [_speeds(line) for _, line in rows if line.startswith('D')]
    assert not any('nan' in line.lower() or 'inf' in line.lower() for _, line in rows)
    assert all(abs(s) <= k3.MAX_SPEED_UNITS for pair in speeds for s in pair)
    # once refused, the wheels are stopped: the robot was moving when the bad commands
    # began, a zero D came while only bad commands were sent (streamed at 20 Hz), and
    # every D after it is zero
    d_rows = [(t, _speeds(line)) for t, line in rows if line.startswith('D')]
    first_zero = next((t for t, pair in d_rows if t > t_bad and pair == (0, 0)), None)
    assert first_zero is not None and first_zero < t_good, (t_bad, t_good, d_rows)
    assert any(pair != (0, 0) for t, pair in d_rows if t_bad - 0.3 < t < first_zero), d_rows
    assert all(pair == (0, 0) for t, pair in d_rows if t >= first_zero)
    assert 'refused cmd_vel' in bridge.log()
    assert rig.probe.wait_for(lambda: int(rig.diag_values()['refused_cmd_vel']) >= 4, 3.0)
    # the status is named by the node's fully qualified name: one per robot with --ns
    assert rig.diagnostics[-1].status[0].name == '/khepera_bridge: serial link'


def test_no_cmd_vel_within_timeout_stops_the_wheels(clean):
    rig, fake, bridge, trace = clean

    def d_rows():
        return [(t, _speeds(line)) for t, line in _trace(trace) if line.startswith('D')]
    sent = time.time()
    rig.send(0.05, 0.0)
    # the command reached the wheels (else a stop "within the timeout" proves nothing)
    assert wait_until(lambda: sum(t > sent and s != (0, 0) for t, s in d_rows()) >= 5,
                      5.0), bridge.log()
    t_last = rig.silence()
    # wait for the stop itself, then for a few cycles after it (no fixed sleep)
    assert wait_until(lambda: any(t > t_last and s == (0, 0) for t, s in d_rows()),
                      CMD_TIMEOUT + 5.0), bridge.log()
    first_zero = next(t for t, s in d_rows() if t > t_last and s == (0, 0))
    last_sent = max(rig.published)
    print(f'cmd_timeout {CMD_TIMEOUT} s: wheels commanded to 0 after '
          f'{first_zero - last_sent:.3f} s of silence')
    # not before the timeout (the bridge judges by arrival, after the publish) nor long after
    assert first_zero - last_sent >= CMD_TIMEOUT - 0.01
    assert first_zero - t_last <= CMD_TIMEOUT + SLACK
    assert wait_until(lambda: sum(t > first_zero for t, _ in d_rows()) >= 5, 5.0)
    assert all(s == (0, 0) for t, s in d_rows() if t > first_zero)


def _set_parameter(rig, name, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = rig.probe.node.create_client(SetParameters, '/khepera_bridge/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()]))
    assert rig.probe.wait_for(future.done, 10.0)
    rig.probe.node.destroy_client(client)
    return future.result().results[0]


def test_live_parameters_validate_and_take_effect(clean):
    rig, *_ = clean
    bad = _set_parameter(rig, 'ir_enabled', ['back', 'no_such_sensor'])
    assert not bad.successful and 'no_such_sensor' in bad.reason
    assert not _set_parameter(rig, 'cmd_timeout', -1.0).successful
    assert not _set_parameter(rig, 'port', '/dev/null').successful        # read-only
    assert _set_parameter(rig, 'ir_enabled', ['back']).successful
    t_set = time.time()        # the change is made: later stamps are the new sensor list's
    assert rig.probe.wait_for(lambda: rig.sensors_after(t_set).count('back') >= 5, 3.0)
    assert set(rig.sensors_after(t_set)) == {'back'}
    assert _set_parameter(rig, 'ir_enabled', list(k3.IR_NAMES[:9])).successful


def test_sigterm_stops_the_wheels_before_the_port_closes(clean):
    rig, fake, bridge, trace = clean
    sent = time.time()
    rig.send(0.05, 0.05)
    assert wait_until(lambda: sum(t > sent and line.startswith('D') and _speeds(line) != (0, 0)
                                  for t, line in _trace(trace)) >= 3, 5.0), bridge.log()
    code = bridge.stop(signal.SIGTERM)
    rig.command = None
    rows = [line for _, line in _trace(trace) if line.startswith('D')]
    print(f'after SIGTERM: exit code {code}, last command {rows[-1]!r}')
    assert _speeds(rows[-2]) != (0, 0)          # it was moving ...
    assert _speeds(rows[-1]) == (0, 0)          # ... and the last thing sent was a stop
    assert 'wheels stopped, closing the port' in bridge.log()
    assert code == 0, bridge.log()


@pytest.fixture(scope='module')
def faulty(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('faulty')
    device, trace = str(tmp / 'k3'), tmp / 'trace.txt'
    env = ros_env(DOMAIN_FAULTY)
    # the bridge first: the port does not exist yet
    bridge = NodeProcess(['khepera_bridge', '--ros-args', '-p', f'port:={device}',
                          '-p', f'cmd_timeout:={CMD_TIMEOUT}', '-p', 'reconnect_backoff_max:=0.5'],
                         env, tmp)
    rig = Rig(DOMAIN_FAULTY)
    fake = None
    try:
        assert rig.probe.wait_matched(rig.cmd_pub, 20.0)
        assert rig.probe.wait_for(lambda: 'cannot open' in bridge.log(), 10.0), bridge.log()
        fake = NodeProcess(['fake_khepera', '--ros-args', '-p', f'device_path:={device}',
                            '-p', f'trace_file:={trace}', '-p', 'garbage_probability:=0.05',
                            '-p', 'drop_probability:=0.05', '-p', 'disconnect_after:=3.0',
                            '-p', 'disconnect_duration:=1.0', '-p', 'seed:=5',
                            '-p', 'firmware_version:=2'], env, tmp)
        assert rig.probe.wait_for(lambda: len(rig.odom) > 5 and len(rig.truth) > 5, 20.0), \
            bridge.log() + fake.log()
        yield rig, fake, bridge, trace
    finally:
        bridge.stop()
        if fake is not None:
            fake.stop()
        rig.probe.close()


def test_bridge_survives_garbage_drops_and_a_disconnect(faulty):
    rig, fake, bridge, trace = faulty
    rig.send(0.05, 0.0)
    reconnected = rig.probe.wait_for(lambda: 'reconnected to' in bridge.log(), 12.0)
    assert reconnected, bridge.log()
    n_odom = len(rig.odom)
    assert rig.probe.wait_for(lambda: len(rig.odom) > n_odom + 10, 5.0)   # data flows again
    rig.send(0.0, 0.0)
    rig.settle()
    odom0, true0 = rig.pose(), rig.true_pose()
    rig.send(0.05, 0.0)
    time.sleep(1.0)
    rig.send(0.0, 0.0)
    rig.settle()
    odom1, true1 = rig.pose(), rig.true_pose()
    rig.send(0.05, 0.0)
    time.sleep(0.5)
    t_last = rig.silence()
    # firmware 2.x: the bridge read B and switched to the old units, so odometry still agrees
    moved, true_moved = np.hypot(*(odom1[:2] - odom0[:2])), np.hypot(*(true1[:2] - true0[:2]))
    print(f'faulty link, firmware 2.0: odom moved {moved:.4f} m, truth {true_moved:.4f} m')
    assert moved == pytest.approx(true_moved, rel=0.1) and true_moved > 0.03
    assert '0.047 mm/pulse' in bridge.log()

    def d_rows():
        return [(t, _speeds(line)) for t, line in _trace(trace) if line.startswith('D')]
    # wait for the stop after the last command, then a few cycles past it (no fixed sleep)
    assert wait_until(lambda: any(t > t_last and s == (0, 0) for t, s in d_rows()),
                      CMD_TIMEOUT + 5.0), bridge.log()
    first_zero = next(t for t, s in d_rows() if t > t_last and s == (0, 0))
    assert wait_until(lambda: sum(t > first_zero for t, _ in d_rows()) >= 5, 5.0)
    assert bridge.alive and fake.alive
    stats = rig.diag_values()
    print('faulty link diagnostics:', {k: stats[k] for k in (
        'connects', 'protocol_errors', 'timeouts', 'stale_replies', 'io_errors',
        'round_trip_p50_ms', 'round_trip_p99_ms', 'cycle_rate_hz')})
    assert int(stats['connects']) >= 2 and stats['state'] == 'connected'
    # the shortest exchange ('R\n' + 'r,0,0\r\n') is 9 bytes on the line: 0.78 ms at 115200
    assert 0.78 <= float(stats['round_trip_p50_ms']) <= float(stats['round_trip_p99_ms'])
    assert int(stats['protocol_errors']) + int(stats['timeouts']) > 0
    rows = _trace(trace)
    # the first command after the disconnect gap is a stop
    gaps = [i for i in range(1, len(rows)) if rows[i][0] - rows[i - 1][0] > 0.5]
    assert gaps, 'no disconnect gap in the trace'
    assert rows[gaps[0]][1] == 'D,l0,l0'
    assert any(_speeds(line) != (0, 0) for t, line in rows[gaps[0]:] if line.startswith('D'))
    # and the wheels are at zero within cmd_timeout of the last command
    print(f'faulty link: wheels commanded to 0 {first_zero - t_last:.3f} s after the last '
          f'cmd_vel (cmd_timeout {CMD_TIMEOUT} s)')
    assert first_zero - t_last <= CMD_TIMEOUT + SLACK
    assert all(s == (0, 0) for t, s in d_rows() if t > first_zero)


def _yaml_equals_specs(node_name, specs):
    import yaml
    from ellipse_nav.resources import config_path
    with open(config_path(f'{node_name}.yaml'), encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    assert list(data) == [node_name]
    config = data[node_name]['ros__parameters']
    assert sorted(config) == sorted(s.name for s in specs)
    for spec in specs:
        assert config[spec.name] == spec.default, spec.name
        assert type(config[spec.name]) is type(spec.default), spec.name


def test_config_file_equals_the_declared_defaults():
    from ellipse_nav import khepera_bridge
    _yaml_equals_specs('khepera_bridge', khepera_bridge.SPECS)


DOMAIN_SLOW = 17


def test_a_slow_serial_link_is_reported(tmp_path):
    """Replies held 16 ms each (a USB-serial adapter's default latency timer): three round
    trips a cycle cut 50 Hz to about 18 Hz, which nothing told the user."""
    device = str(tmp_path / 'k3')
    env = ros_env(DOMAIN_SLOW)
    fake = NodeProcess(['fake_khepera', '--ros-args', '-p', f'device_path:={device}',
                        '-p', 'reply_delay:=0.016'], env, tmp_path)
    bridge = None
    rig = Rig(DOMAIN_SLOW)
    try:
        assert wait_until(lambda: (tmp_path / 'k3').exists(), 15.0), fake.log()
        bridge = NodeProcess(['khepera_bridge', '--ros-args', '-p', f'port:={device}',
                              '-p', 'diagnostics_period:=0.5'], env, tmp_path)

        def warned():
            return rig.diagnostics \
                and rig.diagnostics[-1].status[0].level == DiagnosticStatus.WARN \
                and 'below rate_hz 50' in rig.diagnostics[-1].status[0].message
        assert rig.probe.wait_for(warned, 30.0), bridge.log()
        assert float(rig.diag_values()['cycle_rate_hz']) < 0.8 * 50.0
        assert 'lower its latency timer' in bridge.log()
    finally:
        if bridge is not None:
            bridge.stop()
        fake.stop()
        rig.probe.close()


def test_slow_link_judges_the_last_100_cycles_of_a_connected_link():
    from ellipse_nav.khepera_bridge import slow_link
    from ellipse_nav.serial_link import LinkStats
    stamps = list(range(100))
    assert slow_link(LinkStats(state='connected', cycle_rate=45.0, cycle_stamps=stamps), 50.0) \
        is None
    assert slow_link(LinkStats(state='connected', cycle_rate=18.0, cycle_stamps=stamps[:50]),
                     50.0) is None                      # too few cycles yet
    assert slow_link(LinkStats(state='reconnecting', cycle_rate=0.0, cycle_stamps=stamps),
                     50.0) is None                      # its own ERROR says more
    why = slow_link(LinkStats(state='connected', cycle_rate=18.0, cycle_stamps=stamps,
                              latencies=[0.017] * 10), 50.0)
    assert '18.0 Hz' in why and '17.0 ms' in why and 'lower its latency timer' in why
    # fast round trips in a slow cycle: the host, not the link (simulation on a loaded machine)
    why = slow_link(LinkStats(state='connected', cycle_rate=36.0, cycle_stamps=stamps,
                              latencies=[0.004] * 10), 50.0)
    assert '36.0 Hz' in why and 'busy CPU' in why and 'lower its latency timer' not in why
