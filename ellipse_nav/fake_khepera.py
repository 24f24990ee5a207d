"""fake_khepera: a simulated Khepera III that speaks the real serial protocol on a pty.

The node creates a pseudo-terminal with ``os.openpty`` and links its slave
device at ``device_path`` (default ``/tmp/fake_khepera``, or
``/tmp/fake_khepera_<ns>`` in a namespace), so ``khepera_bridge`` opens it
like the real robot's port. A serial thread answers the protocol with the
firmware model of :mod:`ellipse_nav.core.khepera`, paced at the configured
baud rate (10 bits a byte) plus a firmware reply delay. The executor runs the
arena (world file of benchmark.md: pose, moving obstacles, collisions) and
plays the overhead camera (``camera/robot_pose``, ``camera/obstacles``) with
noise, latency and dropouts; ground truth goes out on ``sim/pose`` and
``sim/obstacles``.

Fault injection (all parameters): garbage bytes, dropped replies, extra
latency, and a disconnect after N seconds (the pty closes, the link vanishes,
a new pty appears after ``disconnect_duration``; the robot keeps its last
wheel speeds meanwhile, as the real one does when its cable is pulled).

``trace_file`` (optional) records every line received, with the wall time,
so tests can check what reached the "wire".
"""
from __future__ import annotations

import collections
import math
import os
import select
import sys
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node

from geometry_msgs.msg import PoseArray, PoseStamped
from visualization_msgs.msg import MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import ellipse as ell
from ellipse_nav.core import ir as core_ir
from ellipse_nav.core import khepera as k3
from ellipse_nav.core.world import World, world_from_dict
from ellipse_nav.world_files import load_world
from ellipse_nav.nav_common import run_node
from ellipse_nav.params import LiveSettings, ParamSpec
from ellipse_nav.serial_link import reduce_timer_slack

DEFAULT_DEVICE = '/tmp/fake_khepera'
SWITCH_INTERVAL = 0.0005  # s, sys.setswitchinterval for the serial thread's latency
_CAMERA_LATENCY_MAX = 2.0  # s, the top of camera_latency's range (the history covers it)

SPECS = (
    ParamSpec('world_file', '', 'world file (benchmark.md format); empty: the default room '
              'without obstacles (arena [0, 3] x [0, 3] m, start (0.3, 0.3), target (2.7, 2.7), '
              "as the other nodes' defaults assume)", read_only=True),
    ParamSpec('obstacles_wait_for_robot', True, 'moving obstacles stay still until the robot '
              'first moves, so a mission meets them in the same place however long the '
              'graph took to start', read_only=True),
    ParamSpec('device_path', DEFAULT_DEVICE, 'symlink to the pty slave; the default gets '
              '_<namespace> appended in a namespace', read_only=True),
    ParamSpec('baud', 115200, 'simulated line rate (10 bits a byte)', 'bit/s', 1200, 4000000,
              read_only=True),
    ParamSpec('reply_delay', 0.0001, 'firmware processing delay before each reply', 's',
              0.0, 1.0, read_only=True),
    ParamSpec('firmware_version', 3, 'firmware major version (>= 3 selects the new units)',
              '', 1, 9, read_only=True),
    ParamSpec('firmware_revision', 0, 'firmware revision', '', 0, 255, read_only=True),
    ParamSpec('strip_width_prefix', True, 'emulate the KoreBot 2 server: drop the first '
              'character of every D/I/L argument', read_only=True),
    ParamSpec('mm_per_pulse_legacy', k3.UNITS_LEGACY.mm_per_pulse, 'encoder, firmware < 3',
              'mm', 1e-4, 1.0, read_only=True),
    ParamSpec('speed_units_per_mm_s_legacy', k3.UNITS_LEGACY.speed_per_mm_s,
              'speed units per mm/s, firmware < 3', '', 1.0, 1e4, read_only=True),
    ParamSpec('mm_per_pulse', k3.UNITS_MODERN.mm_per_pulse, 'encoder, firmware >= 3', 'mm',
              1e-4, 1.0, read_only=True),
    ParamSpec('speed_units_per_mm_s', k3.UNITS_MODERN.speed_per_mm_s,
              'speed units per mm/s, firmware >= 3', '', 1.0, 1e4, read_only=True),
    ParamSpec('wheel_base', k3.WHEEL_BASE, 'true axle length', 'm', 0.05, 0.2, read_only=True),
    ParamSpec('max_speed', k3.MAX_SPEED_UNITS, 'regulated speed limit', 'speed units',
              1, 100000, read_only=True),
    ParamSpec('open_loop_max', k3.OPEN_LOOP_MAX_UNITS, 'open-loop speed limit', 'speed units',
              1, 100000, read_only=True),
    ParamSpec('dead_band', k3.DEAD_BAND_UNITS, 'regulator dead band', 'speed units', 0, 20000,
              read_only=True),
    ParamSpec('encoder_start', 0, 'initial value of both 32-bit encoder counters (test the '
              'wrap: 2147480000)', 'pulses', -2 ** 31, 2 ** 31 - 1, read_only=True),
    ParamSpec('time_constant', 0.05, 'first-order lag of the speed regulator', 's', 1e-3, 2.0,
              read_only=True),
    ParamSpec('ir_table_distances', list(k3.IR_TABLE_DISTANCES), 'IR calibration distances',
              'm', read_only=True),
    ParamSpec('ir_table_readings', list(k3.IR_TABLE_READINGS), 'IR calibration readings',
              read_only=True),
    ParamSpec('ir_headings_deg', list(k3.IR_HEADINGS_DEG), 'headings of the 9 body IR '
              'sensors', 'deg', read_only=True),
    ParamSpec('ir_sensor_radius', k3.IR_RADIUS, 'IR sensor distance from the centre', 'm',
              0.0, 0.2, read_only=True),
    ParamSpec('ir_cone', math.radians(20.0), 'IR cone width (rays spread over it)', 'rad',
              0.0, 1.5, read_only=True),
    ParamSpec('ir_rays', 3, 'rays cast per IR sensor (the nearest hit counts)', '', 1, 31,
              read_only=True),
    ParamSpec('ir_noise_relative', 0.02, 'IR reading noise, relative sigma', '', 0.0, 1.0),
    ParamSpec('ir_noise_absolute', 1.0, 'IR reading noise, absolute sigma', 'reading',
              0.0, 500.0),
    ParamSpec('sim_rate_hz', 100.0, 'arena integration and sim/pose rate', 'Hz', 1.0, 1000.0,
              read_only=True),
    ParamSpec('camera_rate_hz', 30.0, 'overhead camera rate', 'Hz', 0.1, 200.0,
              read_only=True),
    ParamSpec('camera_noise_xy', 0.002, 'camera position noise sigma', 'm', 0.0, 1.0),
    ParamSpec('camera_noise_yaw', 0.01, 'camera yaw noise sigma', 'rad', 0.0, 3.2),
    ParamSpec('camera_latency', 0.04, 'camera latency (age of a detection)', 's', 0.0,
              _CAMERA_LATENCY_MAX),
    ParamSpec('camera_dropout', 0.02, 'probability a camera frame is lost', '', 0.0, 1.0),
    ParamSpec('camera_frame', 'camera', 'frame_id of camera detections', read_only=True),
    ParamSpec('world_frame', 'world', 'frame_id of the ground truth', read_only=True),
    ParamSpec('garbage_probability', 0.0, 'probability of random bytes before a reply', '',
              0.0, 1.0),
    ParamSpec('drop_probability', 0.0, 'probability a reply is never sent', '', 0.0, 1.0),
    ParamSpec('extra_latency', 0.0, 'extra delay before every reply', 's', 0.0, 5.0),
    ParamSpec('disconnect_after', 0.0, 'close the pty this long after start (0: never)', 's',
              0.0, 1e6, read_only=True),
    ParamSpec('disconnect_duration', 1.0, 'how long the port stays away', 's', 0.0, 1e3,
              read_only=True),
    ParamSpec('seed', 0, 'seed of the noise and fault generators', '', 0, 2 ** 31 - 1,
              read_only=True),
    ParamSpec('trace_file', '', 'if set, append every received line here (wall time, line)',
              read_only=True),
)

_EMPTY_WORLD = {'name': 'empty', 'arena': [0.0, 3.0, 0.0, 3.0],
                'robot': {'x': 0.3, 'y': 0.3, 'theta': 0.785, 'radius': 0.065},
                'target': {'x': 2.7, 'y': 2.7, 'radius': 0.05}, 'obstacles': []}
"""The default room (config/worlds/default.yaml) without its obstacles: the estimator's
``arena`` and the goal the selector and controller default to, so that nodes started
one by one with ``ros2 run`` agree."""


@dataclass(frozen=True)
class _Faults:
    """Serial faults to inject: garbage and dropped-reply probabilities, extra latency [s]."""

    garbage: float
    drop: float
    extra_latency: float


class Arena:
    """True state: robot pose, obstacles (moving, bouncing off the walls), collisions.

    The arena's sides are walls: the robot's disc stops at them as at an obstacle.

    Only :meth:`step` (the simulation timer) writes the state, and it replaces
    ``pose`` and ``obstacles`` with new arrays instead of changing them in
    place, so the serial thread can read them without a lock.
    """

    def __init__(self, world: World, wheel_base: float, t0: float,
                 wait_for_robot: bool = False):
        self.world = world
        self._holding = bool(wait_for_robot)
        self.wheel_base = wheel_base
        self.pose = np.array(world.robot, dtype=float)
        self.obstacles = np.array(world.obstacles, dtype=float).reshape(-1, 5)
        self.velocities = np.array(world.velocities, dtype=float).reshape(-1, 2)
        self.collisions = 0
        self.in_collision = False
        self._budget = 0.0
        self._t = t0

    def step(self, t: float, d_left: float, d_right: float) -> None:
        """Move the obstacles to time ``t`` [s] and the robot by its wheel travels [m].

        A move that would bring the robot disc into an obstacle (true Eberly
        distance below the radius) or across a side of the arena is refused; turning on the spot is allowed,
        and the wheels slip (the encoders have counted the travel anyway).
        The exact check runs only when the motion since the last one could
        have used up the clearance then measured (a lower bound), so a robot
        far from everything costs nothing.
        """
        dt = max(0.0, t - self._t)
        self._t = max(self._t, t)
        obstacle_motion = 0.0
        if self._holding and (d_left != 0.0 or d_right != 0.0):
            self._holding = False
        if dt > 0.0 and not self._holding and len(self.obstacles) and np.any(self.velocities):
            self._move_obstacles(dt)
            obstacle_motion = float(np.max(np.hypot(*self.velocities.T))) * dt
        candidate = k3.integrate_odometry(self.pose, d_left, d_right, self.wheel_base)
        self._budget -= float(np.hypot(*(candidate[:2] - self.pose[:2]))) + obstacle_motion
        if self._budget > 0.0 and not self.in_collision:
            self.pose = candidate
            return
        clear_now, clear_next = self._clearance(np.stack([self.pose[:2], candidate[:2]]))
        if clear_next < 0.0 <= clear_now:
            if not self.in_collision:
                self.collisions += 1
            self.in_collision = True
            self.pose = np.array([self.pose[0], self.pose[1], candidate[2]])
            self._budget = 0.0
            return
        self.in_collision = bool(clear_next < 0.0)
        self.pose = candidate
        self._budget = float(clear_next)

    def _move_obstacles(self, dt: float) -> None:
        xmin, xmax, ymin, ymax = self.world.arena
        obstacles, velocities = self.obstacles.copy(), self.velocities.copy()
        obstacles[:, :2] += velocities * dt
        for axis, (low, high) in enumerate(((xmin, xmax), (ymin, ymax))):
            out = (obstacles[:, axis] < low) | (obstacles[:, axis] > high)
            velocities[out, axis] *= -1.0
            obstacles[:, axis] = np.clip(obstacles[:, axis], low, high)
        self.obstacles, self.velocities = obstacles, velocities

    def _near(self, xy: np.ndarray, reach: float) -> np.ndarray:
        """Obstacles whose bounding circle comes within ``reach`` [m] of any point of xy (P, 2)."""
        centre_distance = np.hypot(*(xy[:, None, :] - self.obstacles[None, :, :2]).T).T
        return self.obstacles[np.any(centre_distance - self.obstacles[:, 2] < reach, axis=0)]

    def _clearance(self, xy: np.ndarray) -> np.ndarray:
        """Lower bound of (distance to the nearest obstacle or side - robot radius) at points (P, 2).

        The arena's sides are walls (as in the benchmark's simulator). Exact
        (Eberly) for obstacles whose bounding circle is within the radius of
        a point, the bounding-circle bound for the others.
        """
        radius = self.world.robot_radius
        xmin, xmax, ymin, ymax = self.world.arena
        sides = np.min([xy[:, 0] - xmin, xmax - xy[:, 0], xy[:, 1] - ymin, ymax - xy[:, 1]],
                       axis=0) - radius
        if not len(self.obstacles):
            return sides
        centre = np.hypot(*(xy[:, None, :] - self.obstacles[None, :, :2]).transpose(2, 0, 1))
        bound = centre - self.obstacles[None, :, 2] - radius                 # (P, M)
        near = np.any(bound < 0.0, axis=0)
        if np.any(near):
            d, _ = ell.distance(self.obstacles[near][None, :, :],
                                np.broadcast_to(xy[:, None, :], (len(xy), int(near.sum()), 2)))
            bound[:, near] = d - radius
        return np.minimum(bound.min(axis=1), sides)

    def ray_distances(self, headings: np.ndarray, radius: float, cone: float, rays: int,
                      max_range: float) -> np.ndarray:
        """Nearest obstacle or side distance along each body sensor's cone, shape (S,) [m].

        The sides are walls to the IR sensors too, as a real room's are
        (``ellipse_estimator`` explains such hits by its ``walls``). A sensor
        touching or inside an obstacle (a moving one can reach it) reads 0.
        The cones are :func:`ellipse_nav.core.ir.cone_cast`'s, as the
        survey's sensors.
        """
        # only the obstacles whose bounding circle comes within range of a sensor
        sensors, _ = core_ir.sensor_poses(self.pose, radius, headings)
        near = self._near(sensors, max_range) if len(self.obstacles) else self.obstacles
        fan = core_ir.cone_cast(self.pose[None], near[None], n_rays=rays, cone=cone,
                                mount_radius=radius, headings=headings, box=self.world.arena)
        return fan.t.min(axis=-1)[0]


def _firmware_config(p: dict) -> k3.FirmwareConfig:
    """The simulated firmware of parameters ``p``, with the units its version uses."""
    legacy = k3.Units(p['mm_per_pulse_legacy'], p['speed_units_per_mm_s_legacy'])
    modern = k3.Units(p['mm_per_pulse'], p['speed_units_per_mm_s'])
    units = k3.units_for_firmware(p['firmware_version'], p['firmware_revision'],
                                  legacy=legacy, modern=modern)
    return k3.FirmwareConfig(
        version=p['firmware_version'], revision=p['firmware_revision'], units=units,
        max_speed=p['max_speed'], open_loop_max=p['open_loop_max'],
        dead_band=p['dead_band'], time_constant=p['time_constant'],
        strip_prefix=p['strip_width_prefix'])


@dataclass(frozen=True)
class _FakeSettings:
    """The fake's parameters as one frozen object, and the faults they ask for."""

    values: MappingProxyType
    faults: _Faults


def _fake_settings(values: dict) -> _FakeSettings:
    """:class:`_FakeSettings` of validated parameter ``values`` (``LiveSettings``' build)."""
    return _FakeSettings(MappingProxyType(dict(values)),
                         _Faults(values['garbage_probability'], values['drop_probability'],
                                 values['extra_latency']))


class FakeKheperaNode(Node):
    """Simulated Khepera III on a pty plus arena, camera and ground truth."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fake_khepera', **kwargs)
        self._live = LiveSettings(self, SPECS, _fake_settings)
        p = self._p
        # one generator per thread (numpy Generators are not thread-safe)
        self._rng, self._rng_serial = (np.random.default_rng(g) for g in
                                       np.random.SeedSequence(p['seed']).spawn(2))
        config = _firmware_config(p)
        self._calibration = core_ir.Calibration(p['ir_table_distances'], p['ir_table_readings'])
        self._headings = np.radians(np.asarray(p['ir_headings_deg'], dtype=float))
        if self._headings.shape != (9,):
            raise ValueError(f'ir_headings_deg needs 9 values, got {len(self._headings)}')
        world = load_world(p['world_file']) if p['world_file'] \
            else world_from_dict(_EMPTY_WORLD, '<empty world>')
        t0 = time.monotonic()
        self._lock = threading.Lock()
        self._model = k3.FirmwareModel(config, t0)
        self._model.handle(k3.encode_command('I', p['encoder_start'], p['encoder_start']), t0)
        self._arena = Arena(world, p['wheel_base'], t0, p['obstacles_wait_for_robot'])
        self._device = self._device_path(p['device_path'])
        self._byte_time = 10.0 / p['baud']
        self._trace = open(p['trace_file'], 'a', buffering=1) if p['trace_file'] else None
        # sim/pose samples for the camera's latency, which may be raised live to its top
        self._history = collections.deque(
            maxlen=int(p['sim_rate_hz'] * (_CAMERA_LATENCY_MAX + 0.2)) + 8)
        self._create_publishers()
        self._stop = threading.Event()
        self._fds: tuple[int, int] | None = None
        self._open_pty()
        self._thread = threading.Thread(target=self._serial_loop, name='fake_khepera_serial',
                                        daemon=True)
        self._thread.start()
        self.create_timer(1.0 / p['sim_rate_hz'], self._on_sim)
        self.create_timer(1.0 / p['camera_rate_hz'], self._on_camera)
        self._obstacle_tick = 0
        units = config.units
        self.get_logger().info(
            f'fake Khepera III (firmware {config.version}.{config.revision}, '
            f'{units.mm_per_pulse} mm/pulse, {units.speed_per_mm_s} units per mm/s) on '
            f'{self._device} at {p["baud"]} baud, world "{world.name}" with '
            f'{world.n_obstacles} obstacles')

    def _create_publishers(self) -> None:
        """Ground truth (``sim/*``) and the overhead camera's detections (``camera/*``)."""
        self._pub_truth = self.create_publisher(PoseStamped, 'sim/pose', qos.SENSOR)
        self._pub_truth_obs = self.create_publisher(MarkerArray, 'sim/obstacles',
                                                    qos.LATCHED)
        self._pub_cam = self.create_publisher(PoseStamped, 'camera/robot_pose',
                                              qos.SENSOR)
        self._pub_cam_obs = self.create_publisher(PoseArray, 'camera/obstacles',
                                                  qos.SENSOR)

    # ---------------------------------------------------------------- parameters
    @property
    def _p(self) -> MappingProxyType:
        """The parameters in use (replaced whole once rclpy has taken a change)."""
        return self._live.current.values

    @property
    def _faults(self) -> _Faults:
        """The serial faults in use (with :attr:`_p`, replaced whole on a change)."""
        return self._live.current.faults

    def _device_path(self, path: str) -> str:
        ns = self.get_namespace().strip('/')
        if path == DEFAULT_DEVICE and ns:
            path = f'{DEFAULT_DEVICE}_{ns.replace("/", "_")}'
        return path

    # ---------------------------------------------------------------- pty
    def _open_pty(self) -> None:
        link = Path(self._device)
        if link.exists() and not link.is_symlink():
            raise ValueError(f'device_path {link} exists and is not a symlink: refusing to '
                             f'replace it (is it a real serial port?)')
        master, slave = os.openpty()
        tty.setraw(slave)          # no echo, no CR/NL translation: a plain byte pipe
        tmp = link.with_name(link.name + '.tmp')
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(slave))
        tmp.replace(link)          # atomic: the path is always either old or new
        self._fds = (master, slave)

    def _close_pty(self) -> None:
        if self._fds is None:
            return
        try:
            if Path(self._device).is_symlink():
                Path(self._device).unlink()
        except OSError:
            pass
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds = None

    # ---------------------------------------------------------------- serial thread
    def _serial_loop(self) -> None:
        reduce_timer_slack()      # pace bytes to ~20 us, not the default 50 us slack
        framer = k3.LineFramer()
        start = time.monotonic()
        disconnect_at = start + self._p['disconnect_after'] if self._p['disconnect_after'] > 0 \
            else math.inf
        rx_clock = tx_clock = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= disconnect_at:
                disconnect_at = math.inf
                self.get_logger().warn(
                    f'fault injection: disconnecting {self._device} for '
                    f'{self._p["disconnect_duration"]:.2f} s')
                self._close_pty()
                framer.clear()
                if self._stop.wait(self._p['disconnect_duration']):
                    return
                while True:
                    try:
                        self._open_pty()
                        break
                    except (OSError, ValueError) as exc:
                        self.get_logger().error(f'cannot recreate the pty: {exc}; retrying')
                        if self._stop.wait(1.0):
                            return
                self.get_logger().info(f'fault injection: {self._device} is back')
            master = self._fds[0]
            try:
                ready, _, _ = select.select([master], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(master, 4096)
            except OSError:
                continue
            now = time.monotonic()
            rx_clock = max(rx_clock, now)
            for line in framer.feed(data):
                rx_clock += (len(line) + 1) * self._byte_time
                tx_clock = self._answer(master, line, rx_clock, tx_clock)

    def _answer(self, master: int, line: bytes, rx_done: float, tx_clock: float) -> float:
        """Answer one request: the firmware sees it when its last byte has arrived
        (``rx_done``) plus the reply delay; the reply's last byte leaves after its bytes'
        time on the line. One sleep per request, to the moment the reply is complete."""
        if self._trace is not None:
            self._trace.write(f'{time.time():.6f} {line.decode("ascii", "replace")}\n')
        faults = self._faults
        t_firmware = max(rx_done, time.monotonic()) + self._p['reply_delay'] \
            + faults.extra_latency
        with self._lock:
            reply = self._model.handle(line, t_firmware, self._proximity)
        if self._rng_serial.random() < faults.drop:
            return tx_clock
        if self._rng_serial.random() < faults.garbage:
            reply = self._rng_serial.integers(0, 256, int(self._rng_serial.integers(1, 12)),
                                       dtype=np.uint8).tobytes() + reply
        tx_clock = max(tx_clock, t_firmware) + len(reply) * self._byte_time
        _sleep_until(tx_clock)
        try:
            os.write(master, reply)
        except OSError:
            pass
        return tx_clock

    def _proximity(self) -> np.ndarray:
        """The 11 IR readings at the pose of the last simulation step (at most one sim period old)."""
        p = self._p
        d = self._arena.ray_distances(self._headings, p['ir_sensor_radius'], p['ir_cone'],
                                      p['ir_rays'], self._calibration.max_range)
        clean = self._calibration.reading(d)
        rng = self._rng_serial
        noisy = clean * (1.0 + p['ir_noise_relative'] * rng.standard_normal(9)) \
            + p['ir_noise_absolute'] * rng.standard_normal(9)
        return np.concatenate([np.clip(noisy, 0.0, None), np.zeros(2)])

    # ---------------------------------------------------------------- executor side
    def _on_sim(self) -> None:
        now = time.monotonic()
        with self._lock:
            self._model.advance(now)
            d_left, d_right = self._model.take_travel()
        self._arena.step(now, d_left, d_right)      # the slow part, outside the lock
        pose, obstacles = self._arena.pose, self._arena.obstacles
        self._history.append((now, pose, obstacles))
        stamp = self.get_clock().now().to_msg()
        frame = self._p['world_frame']
        self._pub_truth.publish(conversions.array_to_pose_stamped(pose, frame, stamp))
        self._obstacle_tick += 1
        moving = bool(np.any(self._arena.velocities != 0.0))
        if self._obstacle_tick == 1 or (moving and self._obstacle_tick % 10 == 0):
            self._pub_truth_obs.publish(conversions.ellipses_to_marker_array(
                obstacles, list(range(len(obstacles))), 'map', frame, stamp))

    def _on_camera(self) -> None:
        p = self._p
        if not self._history or self._rng.random() < p['camera_dropout']:
            return
        wanted = time.monotonic() - p['camera_latency']
        sample = next((s for s in reversed(self._history) if s[0] <= wanted), self._history[0])
        t, pose, obstacles = sample
        noise = self._rng.standard_normal(3) * [p['camera_noise_xy'], p['camera_noise_xy'],
                                                p['camera_noise_yaw']]
        age = Duration(seconds=max(0.0, time.monotonic() - t))
        stamp = (self.get_clock().now() - age).to_msg()
        frame = p['camera_frame']
        self._pub_cam.publish(conversions.array_to_pose_stamped(pose + noise, frame, stamp))
        obs = np.zeros((len(obstacles), 3))
        if len(obstacles):
            obs[:, :2] = obstacles[:, :2] + p['camera_noise_xy'] * \
                self._rng.standard_normal((len(obstacles), 2))
            obs[:, 2] = obstacles[:, 4] + p['camera_noise_yaw'] * \
                self._rng.standard_normal(len(obstacles))
        self._pub_cam_obs.publish(conversions.array_to_pose_array(obs, frame, stamp))

    def destroy_node(self):
        """Stop the serial thread, remove the device link, close the pty."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._close_pty()
        if self._trace is not None:
            self._trace.close()
        return super().destroy_node()


def _sleep_until(deadline: float) -> None:
    remaining = deadline - time.monotonic()
    if remaining > 0:
        time.sleep(remaining)


def main(args=None):
    """Run the fake Khepera III until Ctrl-C / SIGTERM."""
    # the serial thread must not wait up to 5 ms (the default) for the GIL while the
    # executor thread computes: hand it over every 0.5 ms
    sys.setswitchinterval(SWITCH_INTERVAL)
    run_node(FakeKheperaNode, args)


if __name__ == '__main__':
    main()
