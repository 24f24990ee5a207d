"""ellipse_estimator: IR ranges + pose -> obstacle ellipses -> ``obstacles``.

At ``rate`` the estimator turns the latest ``ir/<name>`` ranges (only those
younger than ``range_timeout``) into world hit points with the latest
``pose`` (sensor positions and headings of the Khepera III body), drops the
points that a known obstacle already explains (within ``known_distance`` of
a camera or map ellipse), and hands the rest to
:class:`ellipse_nav.core.tracking.ObstacleTracker`: clusters, weighted
least-squares ellipses (>= 5 points, weights falling with the robot-point
distance), stable ids, forgotten after the tracker's timeout.

The result, merged with ``obstacles/camera`` (dropped when older than
``camera_timeout``) and the static map of ``map_file`` (a world file; its
obstacles are published with ns ``map``), goes out on ``obstacles`` as one
MarkerArray (DELETEALL first, then a CYLINDER per ellipse). Ids are unique
across sources: IR tracks keep the tracker's id, map obstacles get
``MAP_ID_BASE + i``, camera ones ``CAMERA_ID_BASE + i``.
"""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Range
from visualization_msgs.msg import MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import ellipse as ell
from ellipse_nav.core import ir as core_ir
from ellipse_nav.core.tracking import ObstacleTracker
from ellipse_nav.nav_common import run_node
from ellipse_nav.params import LiveSettings, ParamSpec

MAP_ID_BASE = 100000
CAMERA_ID_BASE = 200000

SPECS = (
    ParamSpec('rate', 20.0, 'estimation and publication rate of obstacles', 'Hz', 0.5, 200.0,
              read_only=True),
    ParamSpec('frame_id', 'world', 'fixed frame of pose and obstacles', read_only=True),
    ParamSpec('ir_sensors', list(core_ir.SENSOR_NAMES), 'body IR sensors subscribed as '
              'ir/<name>', read_only=True),
    ParamSpec('ir_headings_deg', [float(v) for v in np.rad2deg(core_ir.SENSOR_HEADINGS)],
              'heading of each sensor of ir_sensors in the robot frame', 'deg', read_only=True),
    ParamSpec('ir_mount_radius', float(core_ir.MOUNT_RADIUS), 'sensor distance from the robot '
              'centre', 'm', 0.0, 1.0),
    ParamSpec('ir_max_range', 0.12, 'farther ranges are ignored (outside the useful range)',
              'm', 0.01, 2.0),
    ParamSpec('range_timeout', 0.3, 'older IR ranges are ignored', 's', 0.01, 10.0),
    ParamSpec('pose_timeout', 0.3, 'older pose: IR points are not placed in the world', 's',
              0.01, 10.0),
    ParamSpec('camera_timeout', 1.0, 'camera obstacles older than this are dropped', 's',
              0.01, 60.0),
    ParamSpec('known_distance', 0.03, 'IR points this close to a known (camera/map) obstacle '
              'are explained by it', 'm', 0.0, 1.0),
    ParamSpec('map_file', '', 'world file whose obstacles are a static map (empty: none)',
              read_only=True),
    ParamSpec('use_ir', True, 'build obstacles from the IR sensors'),
    ParamSpec('use_camera', True, 'merge camera-seen obstacles'),
    ParamSpec('obstacle_height', 0.1, 'marker height', 'm', 0.0, 10.0),
)


class EllipseEstimatorNode(Node):
    """IR tracking + camera + map -> one obstacle list."""

    def __init__(self, **kwargs) -> None:
        super().__init__('ellipse_estimator', **kwargs)
        self._live = LiveSettings(self, SPECS, self._build)
        values = self._live.current
        self._names = list(values['ir_sensors'])
        self._headings = np.deg2rad(np.asarray(values['ir_headings_deg'], dtype=float))
        if self._headings.shape != (len(self._names),):
            raise ValueError(f'ir_headings_deg has {self._headings.size} values for '
                             f'{len(self._names)} sensors')
        self._ranges = np.full(len(self._names), math.inf)
        self._range_times = np.full(len(self._names), -math.inf)
        self._pose: np.ndarray | None = None
        self._pose_time = -math.inf
        self._camera = np.zeros((0, 5))
        self._camera_ids: list[int] = []
        self._camera_time = -math.inf
        self._map = self._load_map(values['map_file'])
        self._tracker = ObstacleTracker()
        self._t0 = time.monotonic()
        self._pub = self.create_publisher(MarkerArray, 'obstacles', qos.LATCHED)
        for i, name in enumerate(self._names):
            self.create_subscription(Range, f'ir/{name}',
                                     lambda msg, i=i: self._on_range(i, msg), qos.SENSOR)
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos.SENSOR)
        self.create_subscription(MarkerArray, 'obstacles/camera', self._on_camera, qos.LATCHED)
        self.create_timer(1.0 / float(values['rate']), self._step)
        self.get_logger().info(f'{len(self._names)} IR sensors, {len(self._map)} map obstacles')

    @staticmethod
    def _build(values: dict) -> dict:
        return dict(values)

    def _load_map(self, path: str) -> np.ndarray:
        if not path:
            return np.zeros((0, 5))
        from ellipse_nav.core.world import load_world
        return np.asarray(load_world(path).obstacles, dtype=float).reshape(-1, 5)

    def _on_range(self, index: int, msg: Range) -> None:
        self._ranges[index] = conversions.range_to_distance(msg)
        self._range_times[index] = time.monotonic()

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            self._pose = conversions.pose_stamped_to_array(msg)
        except ValueError:
            return
        self._pose_time = time.monotonic()

    def _on_camera(self, msg: MarkerArray) -> None:
        ellipses, keys = conversions.marker_array_to_ellipses(msg)
        self._camera, self._camera_ids = ellipses, [k[1] for k in keys]
        self._camera_time = time.monotonic()

    def hit_points(self, now: float, values: dict) -> tuple[np.ndarray, np.ndarray]:
        """World IR hit points and their sensor positions, shapes (M, 2), (M, 2)."""
        if self._pose is None or now - self._pose_time > values['pose_timeout']:
            return np.zeros((0, 2)), np.zeros((0, 2))
        fresh = (now - self._range_times <= values['range_timeout']) \
            & np.isfinite(self._ranges) & (self._ranges <= values['ir_max_range'])
        xy, heading = core_ir.sensor_poses(self._pose, values['ir_mount_radius'], self._headings)
        points = core_ir.range_points(xy, heading, np.where(fresh, self._ranges, np.inf))
        ok = np.isfinite(points[:, 0])
        return points[ok], xy[ok]

    def known(self, now: float, values: dict) -> tuple[np.ndarray, list[int], str]:
        """Camera ellipses (if fresh and enabled) and their ids."""
        if values['use_camera'] and now - self._camera_time <= values['camera_timeout']:
            return self._camera, [CAMERA_ID_BASE + i for i in self._camera_ids], 'camera'
        return np.zeros((0, 5)), [], 'camera'

    def _step(self) -> None:
        values = self._live.current
        now = time.monotonic()
        camera, camera_ids, _ = self.known(now, values)
        known = np.concatenate([self._map, camera]) if len(camera) else self._map
        ids_ir, ellipses_ir = [], np.zeros((0, 5))
        if values['use_ir']:
            points, sensors = self.hit_points(now, values)
            if len(points) and len(known):
                far = np.min(ell.distance_only(known[None], points[:, None]), axis=1) \
                    > values['known_distance']
                points, sensors = points[far], sensors[far]
            ids_ir, ellipses_ir = self._tracker.update(now - self._t0, points, sensors)
            ellipses_ir = np.asarray(ellipses_ir, dtype=float).reshape(-1, 5)
            good = np.all(np.isfinite(ellipses_ir), axis=1) & (ellipses_ir[:, 3] > 0.0)
            ids_ir = [int(i) for i, g in zip(ids_ir, good) if g]
            ellipses_ir = ellipses_ir[good]
        stamp = self.get_clock().now().to_msg()
        frame, height = values['frame_id'], values['obstacle_height']
        msg = conversions.ellipses_to_marker_array(
            self._map, [MAP_ID_BASE + i for i in range(len(self._map))], 'map', frame, stamp,
            height)
        msg.markers += conversions.ellipses_to_marker_array(
            camera, camera_ids, 'camera', frame, stamp, height, delete_first=False).markers
        msg.markers += conversions.ellipses_to_marker_array(
            ellipses_ir, [int(i) for i in ids_ir], 'ir', frame, stamp, height,
            delete_first=False).markers
        self._pub.publish(msg)


def main(args=None):
    """Run the ellipse estimator until Ctrl-C / SIGTERM."""
    run_node(EllipseEstimatorNode, args)


if __name__ == '__main__':
    main()
