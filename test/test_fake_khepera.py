"""fake_khepera as a robot: the protocol on its pty, timing, physics, camera, ground truth.

Talks to the pty with pyserial (what the bridge does) and listens to the
ROS topics with a probe node; the fake runs as a real process.
"""
import math
import os
import time

import numpy as np
import pytest
import serial
from geometry_msgs.msg import PoseArray, PoseStamped
from visualization_msgs.msg import Marker, MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import ellipse as ell
from ellipse_nav.core import khepera as k3
from helpers_ros import NodeProcess, Probe, ros_env, wait_until

DOMAIN = 16
DOMAIN_IN_PROCESS = 19      # the in-process fake: not the domain of the module's fake process
BYTE_TIME = 10.0 / 115200
WALL = (0.40, 0.0, 0.30, 0.05, math.pi / 2)        # 0.35 m ahead of the robot centre
MOVER = (-0.8, 0.8, 0.10, 0.05, 0.0, 0.05, 0.0)    # ... + vx, vy
CAMERA_SIGMA = 0.01
CAMERA_LATENCY = 0.1


@pytest.fixture(scope='module')
def fake(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('fake')
    world = tmp / 'world.yaml'
    world.write_text('\n'.join([
        'name: fake-test', 'arena: [-1.5, 1.5, -1.5, 1.5]',
        'robot: {x: 0.0, y: 0.0, theta: 0.0, radius: 0.065}',
        'target: {x: 1.0, y: -1.0, radius: 0.05}', 'obstacles:',
        '  - {x: %r, y: %r, A: %r, B: %r, omega: %r}' % WALL,
        '  - {x: %r, y: %r, A: %r, B: %r, omega: %r, vx: %r, vy: %r}' % MOVER]) + '\n')
    namespace = f'k3_t{os.getpid()}'
    device = f'/tmp/fake_khepera_{namespace}'
    proc = NodeProcess(['fake_khepera', '--ros-args', '-r', f'__ns:=/{namespace}',
                        '-p', f'world_file:={world}', '-p', 'seed:=11',
                        '-p', f'camera_noise_xy:={CAMERA_SIGMA}',
                        '-p', f'camera_latency:={CAMERA_LATENCY}',
                        '-p', 'camera_dropout:=0.2', '-p', 'camera_rate_hz:=30.0',
                        # the mover moves from the start, whichever tests ran before
                        '-p', 'obstacles_wait_for_robot:=false'],
                       ros_env(DOMAIN), tmp)
    probe = Probe('fake_test_probe', DOMAIN)
    got = {'cam': [], 'cam_obs': [], 'truth': [], 'truth_obs': []}
    ns = f'/{namespace}/'

    def keep(key):
        def callback(msg):
            got[key].append((time.time(), msg))
        return callback

    probe.node.create_subscription(PoseStamped, ns + 'camera/robot_pose', keep('cam'), qos.SENSOR)
    probe.node.create_subscription(PoseArray, ns + 'camera/obstacles', keep('cam_obs'), qos.SENSOR)
    probe.node.create_subscription(PoseStamped, ns + 'sim/pose', keep('truth'), qos.SENSOR)
    probe.node.create_subscription(MarkerArray, ns + 'sim/obstacles', keep('truth_obs'),
                                   qos.LATCHED)
    port = None
    try:
        assert wait_until(lambda: os.path.islink(device), 20.0), proc.log()
        port = serial.Serial(device, 115200, timeout=2.0)   # replies take ms: a bound only
        assert probe.wait_for(lambda: all(len(v) > 2 for v in got.values()), 20.0), proc.log()
        yield {'proc': proc, 'port': port, 'device': device, 'got': got, 'probe': probe}
    finally:
        if port is not None:
            port.close()
        proc.stop()
        probe.close()
    assert not os.path.lexists(device), 'the device link must go with the node'


def ask(port, line: bytes) -> tuple[bytes, float]:
    port.reset_input_buffer()
    t0 = time.perf_counter()
    port.write(line)
    reply = port.readline()
    return reply, time.perf_counter() - t0


def test_device_is_a_pty_linked_at_the_namespaced_path(fake):
    assert os.path.realpath(fake['device']).startswith('/dev/pts/')


def test_protocol_replies_and_quirks(fake):
    port = fake['port']
    assert ask(port, b'B\n')[0] == b'b,3,0\r\n'
    assert ask(port, b'Q,1\n')[0] == b'$\r\n'
    assert ask(port, b'D,l1,l2,l3\n')[0] == b'$\r\n'
    assert ask(port, b'D,25,25\r')[0] == b'd\r\n'       # accepted as 5, 5: the prefix is eaten
    reply = k3.parse_reply(ask(port, b'N\n')[0])
    assert reply.letter == 'n' and len(reply.values) == 12
    ask(port, b'D,l0,l0\n')


def test_replies_are_paced_at_the_baud_rate(fake):
    port = fake['port']
    times = []
    for _ in range(20):
        reply, dt = ask(port, b'N\n')
        times.append((dt, len(reply)))
    floor = min(dt - (2 + n) * BYTE_TIME for dt, n in times)
    print(f'N round trip p50 {1e3 * np.median([t for t, _ in times]):.2f} ms; the bytes alone '
          f'take {1e3 * (2 + times[0][1]) * BYTE_TIME:.2f} ms')
    assert floor >= 0.0          # never faster than the line allows


def _parameter_setter(fake, name):
    """``(set(value), client)``: set the fake's parameter ``name`` over its service."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    probe = fake['probe']
    ns = os.path.basename(fake['device'])[len('fake_khepera_'):]
    client = probe.node.create_client(SetParameters, f'/{ns}/fake_khepera/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)

    def set_value(value):
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()]))
        assert probe.wait_for(future.done, 10.0) and future.result().results[0].successful
    return set_value, client


def test_extra_latency_fault_is_live(fake):
    probe, port = fake['probe'], fake['port']
    set_latency, client = _parameter_setter(fake, 'extra_latency')
    base = min(ask(port, b'R\n')[1] for _ in range(5))
    set_latency(0.03)
    slow = min(ask(port, b'R\n')[1] for _ in range(5))
    set_latency(0.0)
    print(f'extra_latency 0.03 s: R round trip {1e3 * base:.2f} -> {1e3 * slow:.2f} ms')
    assert slow - base == pytest.approx(0.03, abs=0.01)
    probe.node.destroy_client(client)


def test_speed_regulation_and_dead_band(fake):
    port = fake['port']
    assert ask(port, b'D,l21872,l-21872\n')[0] == b'd\r\n'

    def speeds():
        return k3.parse_reply(ask(port, b'E\n')[0]).values
    # the wheels settle within a few time constants of 0.05 s of the fake's own clock
    assert wait_until(lambda: np.allclose(speeds(), (21872, -21872), atol=20), 5.0), speeds()
    ask(port, b'D,l1500,l1500\n')                       # inside the dead band: no motion
    assert wait_until(lambda: speeds() == (0, 0), 5.0), speeds()
    ask(port, b'D,l0,l0\n')


def test_collision_blocks_the_disc_at_the_true_ellipse(fake):
    port, got = fake['port'], fake['got']
    truth = lambda: conversions.pose_stamped_to_array(got['truth'][-1][1])  # noqa: E731
    yaw = truth()[2]                                    # face the wall again
    ask(port, b'D,l-8000,l8000\n' if yaw < 0 else b'D,l8000,l-8000\n')
    assert wait_until(lambda: abs(truth()[2]) < 0.05, 10.0)
    ask(port, b'D,l0,l0\n')
    assert wait_until(lambda: k3.parse_reply(ask(port, b'E\n')[0]).values == (0, 0), 5.0)
    r0 = k3.parse_reply(ask(port, b'R\n')[0]).values
    ask(port, b'D,l43000,l43000\n')                     # 0.2 m/s into the wall, 0.35 m away

    def wheels_mm():
        r = k3.parse_reply(ask(port, b'R\n')[0]).values
        return k3.encoder_delta(r[0], r0[0]) * 0.03068
    # 0.285 m of free way: once the wheels have turned 0.5 m the disc has long been at the
    # wall (the fake's own clock, however loaded the machine; not a fixed sleep)
    assert wait_until(lambda: wheels_mm() > 500.0, 15.0)
    p1, s1 = truth(), _stamp(got['truth'][-1][1])
    # the window the motion is measured over: 0.3 s of the fake's own truth stamps
    assert wait_until(lambda: _stamp(got['truth'][-1][1]) >= s1 + 0.3, 10.0)
    p2 = truth()
    r1 = k3.parse_reply(ask(port, b'R\n')[0]).values
    ask(port, b'D,l0,l0\n')
    d, _ = ell.distance(np.array(WALL), p2[:2])
    print(f'blocked at x = {p2[0]:.4f} m, {float(d):.4f} m from the wall (robot radius 0.065)')
    assert 0.060 <= float(d) <= 0.075                   # touching, not inside
    assert abs(p2[0] - p1[0]) < 1e-3                    # not moving any more ...
    assert k3.encoder_delta(r1[0], r0[0]) * 0.03068 > 400.0   # ... but the wheels slip on


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _camera_lags(got, frames) -> list[float]:
    """Each camera frame's stamp behind the newest ground truth received before it [s]."""
    lags = []
    for t, msg in frames:
        truth = [_stamp(m) for tt, m in got['truth'] if tt <= t]
        lags.append(truth[-1] - _stamp(msg))
    return lags


def test_camera_rate_noise_latency_and_dropouts(fake):
    got, probe = fake['got'], fake['probe']
    n0 = len(got['cam'])
    assert probe.wait_for(lambda: len(got['cam']) >= n0 + 48, 10.0)     # about 2 s of frames
    frames = got['cam'][n0:n0 + 48]
    # the rate by the frames' own stamps (taken at 30 Hz, 20 % dropped), not by their arrival
    rate = (len(frames) - 1) / (_stamp(frames[-1][1]) - _stamp(frames[0][1]))
    print(f'camera: {rate:.1f} Hz by the stamps (30 Hz, 20% dropout)')
    assert 18.0 <= rate <= 28.0
    assert np.median(_camera_lags(got, frames)) == pytest.approx(CAMERA_LATENCY, abs=0.04)
    assert frames[0][1].header.frame_id == 'camera'
    # the robot is at rest: the spread of the detections is the camera noise
    xs = np.array([conversions.pose_stamped_to_array(m)[0] for _, m in frames])
    assert np.std(xs) == pytest.approx(CAMERA_SIGMA, rel=0.5)
    true_x = conversions.pose_stamped_to_array(got['truth'][-1][1])[0]
    assert np.mean(xs) == pytest.approx(true_x, abs=3 * CAMERA_SIGMA / math.sqrt(len(xs)) + 1e-3)


def test_a_camera_latency_raised_live_to_its_top_is_kept(fake):
    # the camera reports what the robot was 1.9 s ago: its stamps lag the truth's by that
    probe, got = fake['probe'], fake['got']
    set_latency, client = _parameter_setter(fake, 'camera_latency')

    # the fake has run for more than 1.9 s (the probe heard it all along)
    assert probe.wait_for(lambda: got['truth'][-1][0] - got['truth'][0][0] > 2.5, 10.0)
    try:
        set_latency(1.9)
        n0 = len(got['cam'])
        # frames after the change: each one's lag behind the newest truth received before it
        assert probe.wait_for(lambda: len(got['cam']) > n0 + 10, 10.0)
        t_set = got['cam'][n0][0]
        assert probe.wait_for(lambda: got['cam'][-1][0] > t_set + 0.5, 10.0)
        lags = _camera_lags(got, got['cam'][n0:])
        print(f'camera latency 1.9 s: lag of the last frames {np.round(lags[-5:], 3)} s')
        assert np.median(lags[-10:]) == pytest.approx(1.9, abs=0.1)
    finally:
        set_latency(CAMERA_LATENCY)
        probe.node.destroy_client(client)


def test_obstacles_ground_truth_and_camera(fake):
    got = fake['got']
    markers = got['truth_obs'][-1][1].markers
    assert markers[0].action == Marker.DELETEALL
    cylinders = [m for m in markers if m.action == Marker.ADD]
    assert [m.type for m in cylinders] == [Marker.CYLINDER] * 2
    wall = conversions.marker_to_ellipse(cylinders[0])
    np.testing.assert_allclose(wall[:4], WALL[:4], atol=1e-9)
    assert math.cos(2 * (wall[4] - WALL[4])) == pytest.approx(1.0)
    # the moving obstacle moves at (vx, vy)
    (ta, a), (tb, b) = got['truth_obs'][0], got['truth_obs'][-1]
    xa = conversions.marker_to_ellipse([m for m in a.markers if m.action == Marker.ADD][1])
    xb = conversions.marker_to_ellipse([m for m in b.markers if m.action == Marker.ADD][1])
    assert (xb[0] - xa[0]) / (tb - ta) == pytest.approx(MOVER[5], rel=0.2)
    assert xb[1] == pytest.approx(MOVER[1], abs=1e-9)
    cam = got['cam_obs'][-1][1]
    assert len(cam.poses) == 2
    assert cam.poses[0].position.x == pytest.approx(WALL[0], abs=5 * CAMERA_SIGMA)


def test_disconnect_fault_removes_and_restores_the_port(tmp_path):
    device = str(tmp_path / 'k3')
    proc = NodeProcess(['fake_khepera', '--ros-args', '-p', f'device_path:={device}',
                        '-p', 'disconnect_after:=3.0', '-p', 'disconnect_duration:=0.8'],
                       ros_env(DOMAIN), tmp_path)
    try:
        assert wait_until(lambda: os.path.islink(device), 20.0), proc.log()
        first = os.path.realpath(device)
        # the first exchange well before disconnect_after (3 s from the node's start)
        with serial.Serial(device, 115200, timeout=2.0) as port:
            port.write(b'B\n')
            assert port.readline() == b'b,3,0\r\n'
            assert wait_until(lambda: not os.path.lexists(device), 10.0)
            with pytest.raises(serial.SerialException):
                port.write(b'B\n')
                port.readline()
                port.read(1)
        assert wait_until(lambda: os.path.islink(device), 5.0)
        with serial.Serial(device, 115200, timeout=2.0) as port:
            port.write(b'B\n')
            assert port.readline() == b'b,3,0\r\n'
        assert proc.alive
        print(f'disconnect: {first} vanished and came back as {os.path.realpath(device)}')
    finally:
        proc.stop()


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
    from ellipse_nav import fake_khepera
    _yaml_equals_specs('fake_khepera', fake_khepera.SPECS)


def test_moving_obstacles_wait_for_the_robot_when_asked():
    from ellipse_nav.core.world import world_from_dict
    from ellipse_nav.fake_khepera import Arena
    world = world_from_dict({
        'name': 'lane', 'arena': [0.0, 3.0, 0.0, 3.0],
        'robot': {'x': 0.3, 'y': 0.3, 'theta': 0.0, 'radius': 0.065},
        'target': {'x': 2.5, 'y': 2.5, 'radius': 0.05},
        'obstacles': [{'x': 1.5, 'y': 1.5, 'A': 0.2, 'B': 0.1, 'omega': 0.0, 'vx': 0.1, 'vy': 0.0}]})
    held = Arena(world, 0.0885, t0=0.0, wait_for_robot=True)
    free = Arena(world, 0.0885, t0=0.0, wait_for_robot=False)
    for arena in (held, free):
        arena.step(2.0, 0.0, 0.0)                 # two seconds with the wheels still
    assert held.obstacles[0, 0] == 1.5
    assert free.obstacles[0, 0] == pytest.approx(1.7)
    held.step(2.02, 0.002, 0.002)                 # the robot moves: this step counts
    held.step(3.02, 0.0, 0.0)
    assert held.obstacles[0, 0] == pytest.approx(1.5 + 0.1 * 1.02)


def _empty_box(robot_x: float):
    """An Arena of a 1 m box without obstacles, the robot at (robot_x, 0.5) facing +x."""
    from ellipse_nav.core.world import world_from_dict
    from ellipse_nav.fake_khepera import Arena
    return Arena(world_from_dict({
        'name': 'box', 'arena': [0.0, 1.0, 0.0, 1.0],
        'robot': {'x': robot_x, 'y': 0.5, 'theta': 0.0, 'radius': 0.065},
        'target': {'x': 0.2, 'y': 0.2, 'radius': 0.05}, 'obstacles': []}), 0.0885, t0=0.0)


def test_the_arena_sides_stop_the_disc_like_an_obstacle():
    arena = _empty_box(0.5)
    for i in range(1, 101):                       # 1 m straight at the right side, 1 cm a step
        arena.step(0.01 * i, 0.01, 0.01)
    assert 1.0 - 0.065 - 0.011 <= arena.pose[0] <= 1.0 - 0.065   # held at the side
    assert arena.collisions == 1
    arena.step(1.02, -0.1, -0.1)                  # backing away is allowed
    assert arena.pose[0] < 1.0 - 0.065 - 0.09


def test_the_ir_sensors_see_the_arena_sides():
    from ellipse_nav.core import ir as core_ir
    arena = _empty_box(0.9)
    headings = np.deg2rad(core_ir.SENSOR_HEADINGS_DEG)
    d = arena.ray_distances(headings, 0.065, 0.35, 5, 0.25)
    front = [core_ir.SENSOR_NAMES.index(n) for n in ('front_left', 'front_right')]
    # the right side, 0.1 m ahead of the centre: the ray of each front cone (+-0.175 rad
    # about +-13 deg) nearest the x axis meets it first
    sx = 0.9 + 0.065 * np.cos(headings[front])
    nearest = np.abs(headings[front]) - 0.175
    assert d[front] == pytest.approx((1.0 - sx) / np.cos(nearest), abs=1e-9)
    back = core_ir.SENSOR_NAMES.index('back')
    assert d[back] == pytest.approx(0.9 - 0.065, abs=1e-9)   # straight at the left side


def _ray_circle(origin: np.ndarray, angle: float, centre: np.ndarray, r: float) -> float:
    """Distance along a ray to a circle, from the quadratic in closed form (inf: a miss)."""
    u = np.array([np.cos(angle), np.sin(angle)])
    rel = origin - centre
    b, c = float(rel @ u), float(rel @ rel) - r * r
    disc = b * b - c
    if disc < 0.0:
        return np.inf
    t = -b - np.sqrt(disc)
    return t if t >= 0.0 else np.inf


def _ray_box(origin: np.ndarray, angle: float, side: float) -> float:
    """Distance along a ray from inside the box [0, side]^2 to its boundary."""
    u = np.array([np.cos(angle), np.sin(angle)])
    exits = [((side if c > 0 else 0.0) - o) / c for o, c in zip(origin, u) if abs(c) > 1e-12]
    return min(exits)


def test_the_ir_sensors_see_an_obstacle_at_the_nearest_ray_of_each_cone():
    from ellipse_nav.core import ir as core_ir
    from ellipse_nav.core.world import world_from_dict
    from ellipse_nav.fake_khepera import Arena
    centre, r = np.array([0.75, 0.55]), 0.06           # ahead and a little to the left
    arena = Arena(world_from_dict({
        'name': 'one', 'arena': [0.0, 3.0, 0.0, 3.0],
        'robot': {'x': 0.6, 'y': 0.5, 'theta': 0.0, 'radius': 0.065},
        'target': {'x': 2.5, 'y': 2.5, 'radius': 0.05},
        'obstacles': [{'x': centre[0], 'y': centre[1], 'A': r, 'B': r, 'omega': 0.3}]}),
        0.0885, t0=0.0)
    headings = np.deg2rad(core_ir.SENSOR_HEADINGS_DEG)
    d = arena.ray_distances(headings, 0.065, 0.35, 5, 0.25)
    for s, heading in enumerate(headings):
        origin = np.array([0.6, 0.5]) + 0.065 * np.array([np.cos(heading), np.sin(heading)])
        rays = [min(_ray_circle(origin, heading + o, centre, r), _ray_box(origin, heading + o, 3.0))
                for o in np.linspace(-0.175, 0.175, 5)]
        assert d[s] == pytest.approx(min(rays), abs=1e-9), core_ir.SENSOR_NAMES[s]
    assert d[core_ir.SENSOR_NAMES.index('front_left')] < 0.2      # the obstacle, not a side
    assert d[core_ir.SENSOR_NAMES.index('back')] == pytest.approx(0.6 - 0.065, abs=1e-9)
    # an obstacle moved onto a sensor (the disc itself is held off): that sensor reads 0
    arena.obstacles = np.array([[0.665, 0.5, 0.02, 0.02, 0.0]])     # round the front sensors
    d = arena.ray_distances(headings, 0.065, 0.35, 5, 0.25)
    front = [core_ir.SENSOR_NAMES.index(n) for n in ('front_left', 'front_right')]
    assert np.all(d[front] == 0.0) and np.all(d[[i for i in range(9) if i not in front]] > 0)


def test_fault_parameters_change_live_and_a_refused_change_changes_nothing(tmp_path):
    # in this process, on a context of its own: what a SetParameters call does to the fake
    import rclpy
    from rclpy.parameter import Parameter

    from ellipse_nav.fake_khepera import FakeKheperaNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_IN_PROCESS)
    device = str(tmp_path / 'k3')
    node = FakeKheperaNode(context=ctx, parameter_overrides=[
        Parameter('device_path', value=device)])
    try:
        assert os.path.islink(device)
        assert node._faults.garbage == 0.0
        ok = node.set_parameters([Parameter('garbage_probability', value=0.25),
                                  Parameter('extra_latency', value=0.01)])
        assert all(r.successful for r in ok)
        assert (node._faults.garbage, node._faults.extra_latency) == (0.25, 0.01)
        assert node._p['garbage_probability'] == 0.25
        refused = node.set_parameters_atomically([Parameter('drop_probability', value=0.5),
                                                  Parameter('garbage_probability', value=2.0)])
        assert not refused.successful                     # 2.0 is no probability
        assert (node._faults.garbage, node._faults.drop) == (0.25, 0.0)
        assert node._p['drop_probability'] == 0.0        # nothing of the refused call taken
        with pytest.raises(TypeError):
            node._p['drop_probability'] = 0.5            # read-only: replaced whole only
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert not os.path.lexists(device)
