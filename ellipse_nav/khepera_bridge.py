"""khepera_bridge: the Khepera III serial driver.

``cmd_vel`` (geometry_msgs/Twist) -> wheel speeds (``D``), clamped to the
regulated limit keeping the turning radius, dead band handled; encoders
(``R``) -> ``odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, 32-bit wrap
handled); proximity IR (``N``) -> one sensor_msgs/Range per enabled body
sensor on ``ir/<name>`` (+inf when nothing is seen); ``/diagnostics`` with
the link state, error counts and round-trip latency.

All serial I/O runs in :class:`ellipse_nav.serial_link.SerialLink`'s thread;
the executor only sets the wanted twist and drains the sample queue in a
timer. Safety: no ``cmd_vel`` within ``cmd_timeout`` -> ``D,l0,l0``; a
non-finite or absurd ``cmd_vel`` is refused (throttled warning) and the
wheels stop; the port missing or vanishing -> retries with backoff, the
wheels stopped first thing after reconnecting; shutdown (SIGINT/SIGTERM) ->
wheels stopped before the port closes.
"""
from __future__ import annotations

import math
import queue
import sys
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import Range

from ellipse_nav import conversions, qos
from ellipse_nav.core import ir as core_ir
from ellipse_nav.core import khepera as k3
from ellipse_nav.nav_common import run_node
from ellipse_nav.params import LiveSettings, ParamSpec
from ellipse_nav.serial_link import (DriveConfig, LinkConfig, LinkStats, Sample, SerialLink,
                                     percentile_ms)

BODY_SENSORS = k3.IR_NAMES[:9]
DEFAULT_PORT = '/tmp/fake_khepera'
SWITCH_INTERVAL = 0.0005  # s, sys.setswitchinterval for the serial thread's latency
SLOW_CYCLE = 0.8
"""A link cycling below this fraction of ``rate_hz`` is reported (diagnostics WARN, a warning)."""
SLOW_WARN_PERIOD = 30.0   # s, at most one slow-link warning this often


ADAPTER_TRIP_MS = 10.0
"""A round trip [ms] this long or longer points at a USB-serial adapter's latency timer
(16 ms by default); a shorter one in a slow cycle at a busy CPU (a simulated robot on a
loaded machine answers in 4-8 ms)."""


def slow_link(stats: LinkStats, rate_hz: float) -> str | None:
    """Why the connected link cycles below ``SLOW_CYCLE * rate_hz``, or None if it does not.

    The cycle is three round trips (D, R, N) with one request in flight, since
    K-Team's serial server drops input that waits while it replies: a
    USB-serial adapter holding each reply for its default 16 ms latency
    timer cuts 50 Hz to about 18 Hz, and every command waits that much
    longer.

    Parameters
    ----------
    stats : LinkStats
        A snapshot; its cycle stamps count from the last connection.
    rate_hz : float
        The cycle rate asked for [Hz].

    Returns
    -------
    str or None
        The warning, once the connection has run 100 cycles and their rate
        is low; else None.
    """
    if stats.state != 'connected' or len(stats.cycle_stamps) < 100 \
            or stats.cycle_rate >= SLOW_CYCLE * rate_hz:
        return None
    trip = percentile_ms(stats.latencies, 50)
    head = (f'cycling at {stats.cycle_rate:.1f} Hz, below rate_hz {rate_hz:g}: serial round '
            f'trip p50 {trip:.1f} ms')
    if math.isfinite(trip) and trip < ADAPTER_TRIP_MS:
        # a latency timer holds each reply 16 ms by default (1 ms at the lowest)
        return head + ' (short for a latency timer: a busy CPU here or on the other end?)'
    return head + ' (a USB-serial adapter? lower its latency timer, see docs/usage.md)'

SPECS = (
    ParamSpec('port', DEFAULT_PORT, 'serial device of the robot; the default gets _<namespace> '
              'appended in a namespace (as fake_khepera does)', read_only=True),
    ParamSpec('baud', 115200, 'serial line rate', 'bit/s', 1200, 4000000, read_only=True),
    ParamSpec('rate_hz', 50.0, 'D + R + N cycle rate', 'Hz', 1.0, 1000.0, read_only=True),
    ParamSpec('request_timeout', 0.05, 'time allowed for each reply, on top of the time the '
              'longest reply takes at the baud rate', 's', 0.001, 2.0,
              read_only=True),
    ParamSpec('reconnect_backoff_min', 0.1, 'first retry delay when the port is missing', 's',
              0.01, 10.0, read_only=True),
    ParamSpec('reconnect_backoff_max', 2.0, 'longest retry delay', 's', 0.01, 60.0,
              read_only=True),
    ParamSpec('reconnect_after_timeouts', 10, 'unanswered requests in a row before the port '
              'is reopened', '', 1, 1000, read_only=True),
    ParamSpec('mm_per_pulse', 0.0, 'encoder resolution; 0: from the firmware version (B)',
              'mm', 0.0, 1.0, read_only=True),
    ParamSpec('speed_units_per_mm_s', 0.0, 'speed units per mm/s; 0: from the firmware '
              'version (B)', '', 0.0, 1e4, read_only=True),
    ParamSpec('mm_per_pulse_legacy', k3.UNITS_LEGACY.mm_per_pulse, 'encoder, firmware < 3',
              'mm', 1e-4, 1.0, read_only=True),
    ParamSpec('speed_units_per_mm_s_legacy', k3.UNITS_LEGACY.speed_per_mm_s,
              'speed units per mm/s, firmware < 3', '', 1.0, 1e4, read_only=True),
    ParamSpec('mm_per_pulse_modern', k3.UNITS_MODERN.mm_per_pulse, 'encoder, firmware >= 3',
              'mm', 1e-4, 1.0, read_only=True),
    ParamSpec('speed_units_per_mm_s_modern', k3.UNITS_MODERN.speed_per_mm_s,
              'speed units per mm/s, firmware >= 3', '', 1.0, 1e4, read_only=True),
    ParamSpec('wheel_base', k3.WHEEL_BASE, 'axle length (calibrate: 88.4 to 89.6 mm)', 'm',
              0.05, 0.2, read_only=True),
    ParamSpec('wheel_diameter', k3.WHEEL_DIAMETER, 'wheel diameter (reported in '
              '/diagnostics; the encoder scale is mm_per_pulse)', 'm', 0.01, 0.2,
              read_only=True),
    ParamSpec('max_speed', k3.MAX_SPEED_UNITS, 'regulated speed limit', 'speed units',
              1, 100000, read_only=True),
    ParamSpec('dead_band', k3.DEAD_BAND_UNITS, 'speeds the regulator cannot hold',
              'speed units', 0, 20000, read_only=True),
    ParamSpec('ir_table_distances', list(k3.IR_TABLE_DISTANCES), 'IR calibration distances '
              '(increasing)', 'm', read_only=True),
    ParamSpec('ir_table_readings', list(k3.IR_TABLE_READINGS), 'IR calibration readings '
              '(decreasing)', read_only=True),
    ParamSpec('ir_max_range', 0.12, 'farther readings are reported as +inf', 'm', 0.01, 1.0),
    ParamSpec('ir_field_of_view', math.radians(20.0), 'IR cone', 'rad', 0.01, 3.0),
    ParamSpec('ir_enabled', list(BODY_SENSORS), 'body IR sensors published on ir/<name>'),
    ParamSpec('cmd_timeout', 0.5, 'stop the wheels when cmd_vel is older', 's', 0.01, 10.0),
    ParamSpec('cmd_limit_linear', 2.0, 'larger |linear.x| is refused, not clamped', 'm/s',
              0.01, 100.0),
    ParamSpec('cmd_limit_angular', 30.0, 'larger |angular.z| is refused, not clamped',
              'rad/s', 0.01, 1000.0),
    ParamSpec('odom_frame', 'odom', 'odometry frame', read_only=True),
    ParamSpec('base_frame', 'base_link', 'robot frame', read_only=True),
    ParamSpec('ir_frame_prefix', 'ir_', 'IR frames are <prefix><name>', read_only=True),
    ParamSpec('odom_pose_variance', [1e-4, 1e-4, 1e-3], 'x, y, yaw variance', 'm^2, rad^2'),
    ParamSpec('odom_twist_variance', [1e-4, 1e-3], 'v, w variance', 'm^2/s^2, rad^2/s^2'),
    ParamSpec('diagnostics_period', 1.0, '/diagnostics period', 's', 0.05, 60.0,
              read_only=True),
)


@dataclass(frozen=True)
class BridgeSettings:
    """The live settings of the bridge (rebuilt on each valid parameter change)."""

    drive: DriveConfig
    calibration: core_ir.Calibration
    ir_enabled: tuple[str, ...]
    ir_max_range: float
    ir_field_of_view: float
    cmd_limit_linear: float
    cmd_limit_angular: float
    pose_variance: tuple[float, float, float]
    twist_variance: tuple[float, float]


def build_settings(p: dict) -> BridgeSettings:
    """Validate parameter values and build :class:`BridgeSettings` (ValueError if invalid)."""
    unknown = [n for n in p['ir_enabled'] if n not in BODY_SENSORS]
    if unknown:
        raise ValueError(f'ir_enabled: unknown sensors {unknown}; known: {list(BODY_SENSORS)}')
    if p['dead_band'] >= p['max_speed']:
        raise ValueError('dead_band must be below max_speed')
    pose_var, twist_var = tuple(p['odom_pose_variance']), tuple(p['odom_twist_variance'])
    if len(pose_var) != 3 or len(twist_var) != 2 or \
            not all(math.isfinite(v) and v >= 0 for v in pose_var + twist_var):
        raise ValueError('odom_pose_variance needs 3 and odom_twist_variance 2 finite '
                         'values >= 0')
    return BridgeSettings(
        drive=DriveConfig(p['wheel_base'], p['max_speed'], p['dead_band'], p['cmd_timeout']),
        calibration=core_ir.Calibration(p['ir_table_distances'], p['ir_table_readings']),
        ir_enabled=tuple(p['ir_enabled']), ir_max_range=p['ir_max_range'],
        ir_field_of_view=p['ir_field_of_view'], cmd_limit_linear=p['cmd_limit_linear'],
        cmd_limit_angular=p['cmd_limit_angular'], pose_variance=pose_var,
        twist_variance=twist_var)


class KheperaBridgeNode(Node):
    """Serial bridge between ROS and a Khepera III (real or fake_khepera)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('khepera_bridge', **kwargs)
        self._live = LiveSettings(self, SPECS, build_settings, self._on_settings)
        p = {s.name: self.get_parameter(s.name).value for s in SPECS}
        ns = self.get_namespace().strip('/')
        if p['port'] == DEFAULT_PORT and ns:
            p['port'] = f'{DEFAULT_PORT}_{ns.replace("/", "_")}'
        self._p = p
        override = None
        if p['mm_per_pulse'] > 0 and p['speed_units_per_mm_s'] > 0:
            override = k3.Units(p['mm_per_pulse'], p['speed_units_per_mm_s'])
        elif p['mm_per_pulse'] > 0 or p['speed_units_per_mm_s'] > 0:
            raise ValueError('set both mm_per_pulse and speed_units_per_mm_s, or neither')
        config = LinkConfig(
            port=p['port'], baud=p['baud'], rate_hz=p['rate_hz'],
            request_timeout=p['request_timeout'], backoff_min=p['reconnect_backoff_min'],
            backoff_max=p['reconnect_backoff_max'],
            reconnect_after_timeouts=p['reconnect_after_timeouts'], units_override=override,
            legacy_units=k3.Units(p['mm_per_pulse_legacy'], p['speed_units_per_mm_s_legacy']),
            modern_units=k3.Units(p['mm_per_pulse_modern'], p['speed_units_per_mm_s_modern']),
            read_ir=bool(self._live.current.ir_enabled))
        self._pose = np.zeros(3)
        self._vw = np.zeros(2)
        self._last_counts: tuple[int, int] | None = None
        self._last_count_time = 0.0
        self._refused = 0
        self._errors_seen = 0
        self._odom_pub = self.create_publisher(Odometry, 'odom', qos.SENSOR)
        self._ir_pubs = {name: self.create_publisher(Range, f'ir/{name}', qos.SENSOR)
                         for name in BODY_SENSORS}
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos.TELEMETRY)
        self.create_subscription(Twist, 'cmd_vel', self._on_cmd_vel, qos.COMMAND)
        self._link = SerialLink(config, self._live.current.drive, self._log)
        self._link.start()
        self.create_timer(1.0 / p['rate_hz'], self._drain)
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self.get_logger().info(f'khepera_bridge on {p["port"]} at {p["baud"]} baud, '
                               f'{p["rate_hz"]:.0f} Hz, cmd_timeout {p["cmd_timeout"]} s')

    # ------------------------------------------------------------ callbacks
    def _log(self, level: str, message: str) -> None:
        # one call site per severity: rclpy refuses a severity change at one site
        if not self.context.ok():   # shutting down: rosout is gone, the console is not
            print(f'[{level.upper()}] [{self.get_name()}]: {message}', file=sys.stderr,
                  flush=True)
            return
        logger = self.get_logger()
        if level == 'error':
            logger.error(message)
        elif level == 'warn':
            logger.warning(message)
        else:
            logger.info(message)

    def _on_settings(self, settings: BridgeSettings) -> None:
        self._link.set_drive(settings.drive)

    def _on_cmd_vel(self, msg: Twist) -> None:
        v, w = conversions.twist_to_array(msg)
        s = self._live.current
        if not (math.isfinite(v) and math.isfinite(w)) or abs(v) > s.cmd_limit_linear \
                or abs(w) > s.cmd_limit_angular:
            self._refused += 1
            self._link.halt()
            self.get_logger().warning(
                f'refused cmd_vel (linear.x={v}, angular.z={w}): not finite or beyond '
                f'cmd_limit_linear/cmd_limit_angular; wheels stopped ({self._refused} refused)',
                throttle_duration_sec=1.0)
            return
        self._link.set_twist(v, w)

    def _drain(self) -> None:
        while True:
            try:
                sample = self._link.samples.get_nowait()
            except queue.Empty:
                return
            if sample.kind == 'r':
                self._on_encoders(sample)
            elif sample.kind == 'n':
                self._on_ir(sample)
            elif sample.kind == 'connected':
                if self._last_counts is not None:
                    self.get_logger().warning('reconnected: odometry re-baselined (motion '
                                              'while disconnected is not in odom)')
                self._last_counts = None

    def _stamp(self, t: float):
        age = max(0.0, time.monotonic() - t)
        return (self.get_clock().now() - Duration(seconds=age)).to_msg()

    def _on_encoders(self, sample: Sample) -> None:
        counts = sample.values
        if self._last_counts is None:
            self._last_counts, self._last_count_time = counts, sample.t
            return
        scale = sample.units.mm_per_pulse / 1000.0
        d_left = k3.encoder_delta(counts[0], self._last_counts[0]) * scale
        d_right = k3.encoder_delta(counts[1], self._last_counts[1]) * scale
        dt = sample.t - self._last_count_time
        self._last_counts, self._last_count_time = counts, sample.t
        s = self._live.current
        wheel_base = s.drive.wheel_base
        self._pose = k3.integrate_odometry(self._pose, d_left, d_right, wheel_base)
        if dt > 0:
            self._vw = np.array([0.5 * (d_left + d_right) / dt,
                                 (d_right - d_left) / (wheel_base * dt)])
        self._odom_pub.publish(conversions.make_odometry(
            self._pose, self._vw, self._stamp(sample.t), s.pose_variance, s.twist_variance,
            self._p['odom_frame'], self._p['base_frame']))

    def _on_ir(self, sample: Sample) -> None:
        s = self._live.current
        distances = s.calibration.distance(np.asarray(sample.values[:9], dtype=float))
        stamp = self._stamp(sample.t)
        for index, name in enumerate(BODY_SENSORS):
            if name not in s.ir_enabled:
                continue
            self._ir_pubs[name].publish(conversions.make_range(
                float(distances[index]), self._p['ir_frame_prefix'] + name, stamp,
                min_range=s.calibration.min_range, max_range=s.ir_max_range,
                field_of_view=s.ir_field_of_view))

    def _publish_diagnostics(self) -> None:
        stats: LinkStats = self._link.stats()
        errors = stats.timeouts + stats.protocol_errors + stats.rejected + stats.io_errors
        new_errors, self._errors_seen = errors - self._errors_seen, errors
        if stats.state == 'connected':
            parts = ['connected']
            if new_errors:
                parts.append(f'{new_errors} errors since the last report')
            slow = slow_link(stats, self._p['rate_hz'])
            if slow:
                parts.append(slow)
                self.get_logger().warning(slow, throttle_duration_sec=SLOW_WARN_PERIOD)
            level = DiagnosticStatus.WARN if len(parts) > 1 else DiagnosticStatus.OK
            message = ', '.join(parts)
        else:
            level, message = DiagnosticStatus.ERROR, stats.state
        values = {
            'state': stats.state, 'port': self._p['port'], 'firmware': stats.firmware,
            'connects': stats.connects, 'protocol_errors': stats.protocol_errors,
            'rejected_commands': stats.rejected, 'timeouts': stats.timeouts,
            'stale_replies': stats.stale_replies, 'io_errors': stats.io_errors,
            'refused_cmd_vel': self._refused, 'cycles': stats.cycles,
            'cycle_rate_hz': f'{stats.cycle_rate:.1f}',
            'round_trip_p50_ms': f'{percentile_ms(stats.latencies, 50):.2f}',
            'round_trip_p99_ms': f'{percentile_ms(stats.latencies, 99):.2f}',
            'last_error': stats.last_error,
            'wheel_diameter_m': self._p['wheel_diameter'],
        }
        name = f'{self.get_fully_qualified_name()}: serial link'    # one per robot (--ns)
        self._diag_pub.publish(conversions.make_diagnostic_array(
            [conversions.make_diagnostic_status(name, self._p['port'], level, message, values)],
            self.get_clock().now().to_msg()))

    def destroy_node(self):
        """Stop the wheels and close the port (in the worker) before the node goes."""
        self._link.stop()
        return super().destroy_node()


def main(args=None):
    """Run the bridge until Ctrl-C / SIGTERM; the wheels are stopped before the port closes."""
    # the serial thread must not wait up to 5 ms (the default) for the GIL while the
    # executor thread computes: hand it over every 0.5 ms
    sys.setswitchinterval(SWITCH_INTERVAL)
    run_node(KheperaBridgeNode, args)


if __name__ == '__main__':
    main()
