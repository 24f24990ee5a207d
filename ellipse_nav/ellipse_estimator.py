"""ellipse_estimator: IR ranges + pose -> obstacle ellipses -> ``obstacles``.

At ``rate`` the estimator turns the latest ``ir/<name>`` ranges (only those
younger than ``range_timeout``) into world hit points with the latest
``pose`` (sensor positions and headings of the Khepera III body), drops the
points that a known obstacle already explains (within ``known_distance`` of
a camera or map ellipse), and hands the rest to
:class:`ellipse_nav.core.tracking.ObstacleTracker`: clusters, weighted
least-squares ellipses (>= 5 points, weights falling with the robot-point
distance), stable ids. Every sensor's ray goes to the tracker as free space
too: the IR points it sees through (up to ``track_carve_range``) of tracks
not seen for the last second are erased, so an obstacle that moved away is
forgotten once a sensor looks through its old place, and after the
tracker's timeout otherwise.

The tracker runs in a worker thread (a fit can take tens of milliseconds):
the timer only gathers the new points for it and publishes the latest
tracks, so ``obstacles`` keeps its rate whatever the fitting costs; points
that arrive while the worker is busy are queued, never dropped.

The result, merged with ``obstacles/camera`` (dropped when older than
``camera_timeout``) and the static map of ``map_file`` (a world file; its
obstacles are published with ns ``map``), goes out on ``obstacles`` as one
MarkerArray (DELETEALL first, then a CYLINDER per ellipse). With ``walls``
the four sides of ``arena`` go out too, as the flat wall ellipses the
benchmark's simulator gives its navigator (``navigator.arena_walls``, ns
``walls``): the navigator treats a room's sides as obstacles only if it is
told where they are. Ids are unique across sources: IR tracks keep the
tracker's id, map obstacles get ``MAP_ID_BASE + i``, camera ones
``CAMERA_ID_BASE + i`` (wrapped into Marker's int32, so any camera id
passes), walls ``WALL_ID_BASE + i`` (bottom, top, left, right).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import ir as core_ir
from ellipse_nav.core.navigator import arena_walls
from ellipse_nav.core.tracking import KNOWN_DISTANCE, ObstacleTracker, unexplained
from ellipse_nav.nav_common import IR_SPECS, RangeInputs, run_node
from ellipse_nav.params import LiveSettings, ParamSpec

MAP_ID_BASE = 100000
CAMERA_ID_BASE = 200000
WALL_ID_BASE = 300000


def camera_marker_id(camera_id: int) -> int:
    """The ``obstacles`` id of camera obstacle ``camera_id``: ``CAMERA_ID_BASE +`` it, in int32.

    Wrapped modulo 2^32, so an id near the top of Marker's int32 range
    stays an int32 (and distinct ids stay distinct).
    """
    return (CAMERA_ID_BASE + int(camera_id) + 2 ** 31) % 2 ** 32 - 2 ** 31

SPECS = (
    ParamSpec('rate', 20.0, 'estimation and publication rate of obstacles', 'Hz', 0.5, 200.0,
              read_only=True),
    ParamSpec('frame_id', 'world', 'fixed frame of pose and obstacles', read_only=True),
    *IR_SPECS,
    ParamSpec('ir_max_range', 0.12, 'farther ranges are ignored (outside the useful range)',
              'm', 0.01, 2.0),
    ParamSpec('pose_timeout', 0.3, 'older pose: IR points are not placed in the world', 's',
              0.01, 10.0),
    ParamSpec('camera_timeout', 10.0, 'camera obstacles are kept at their last seen place '
              'this long after the camera went silent, then dropped', 's', 0.01, 3600.0),
    ParamSpec('known_distance', KNOWN_DISTANCE, 'IR points this close to a known (camera, '
              'map or wall) obstacle are explained by it', 'm', 0.0, 1.0),
    ParamSpec('map_file', '', 'world file whose obstacles are a static map (empty: none)',
              read_only=True),
    ParamSpec('walls', False, "publish the sides of arena as wall obstacles (ns walls)",
              read_only=True),
    ParamSpec('arena', [0.0, 3.0, 0.0, 3.0], 'xmin, xmax, ymin, ymax of the room whose sides '
              'are the walls', 'm', read_only=True),
    ParamSpec('use_ir', True, 'build obstacles from the IR sensors'),
    ParamSpec('use_camera', True, 'merge camera-seen obstacles'),
    ParamSpec('obstacle_height', 0.1, 'marker height', 'm', 0.0, 10.0),
    ParamSpec('track_gap', 0.06, 'IR points closer than this belong to one obstacle', 'm',
              1e-3, 1.0, read_only=True),
    ParamSpec('track_timeout', 30.0, 'an IR obstacle not seen for this long is forgotten', 's',
              0.1, 3600.0, read_only=True),
    ParamSpec('track_min_points', 5, 'IR points needed before an obstacle is fitted (>= 5)', '',
              5, 1000, read_only=True),
    ParamSpec('track_memory', 120, 'latest IR points kept per obstacle', '', 5, 10000,
              read_only=True),
    ParamSpec('track_carve_range', 0.12, 'IR rays erase the stored points they see through '
              '(of IR obstacles not seen for 1 s), up to 2 cm short of their range or of '
              'this; nothing seen reads as ir_max_range; 0: IR obstacles are forgotten by '
              'track_timeout only', 'm', 0.0, 1.0, read_only=True),
    ParamSpec('weight_scale', 0.1, 'sensor-point distance at which a point weight halves '
              '(distance-weighted least squares)', 'm', 1e-3, 10.0, read_only=True),
)

TRACKER_OPTIONS = {'track_gap': 'gap', 'track_timeout': 'timeout',
                   'track_min_points': 'min_points', 'track_memory': 'memory',
                   'track_carve_range': 'carve_range',
                   'weight_scale': 'weight_scale'}
"""Estimator parameter -> ObstacleTracker keyword."""


def tracker_options(values: dict) -> dict:
    """The ObstacleTracker keywords of the estimator's parameter ``values``.

    Parameters
    ----------
    values : dict
        The estimator's parameter values.

    Returns
    -------
    dict
        Keyword arguments of :class:`~ellipse_nav.core.tracking.ObstacleTracker`.
    """
    return {kw: values[name] for name, kw in TRACKER_OPTIONS.items()}


def _joined_rays(rays: list[tuple | None]) -> tuple[np.ndarray, ...] | None:
    """Several steps' free rays ``(origins (R, 2), headings (R,), ranges (R,))`` as one.

    None entries (no pose at that step) are skipped; None if all are.
    """
    rays = [r for r in rays if r is not None]
    if not rays:
        return None
    return tuple(np.concatenate([r[i] for r in rays]) for i in range(3))


class EllipseEstimatorNode(Node):
    """IR tracking + camera + map -> one obstacle list."""

    def __init__(self, **kwargs) -> None:
        super().__init__('ellipse_estimator', **kwargs)
        self._live = LiveSettings(self, SPECS, self._build)
        values = self._live.current
        self._ir = RangeInputs(values['ir_sensors'], values['ir_headings_deg'])
        self._pose: np.ndarray | None = None
        self._pose_time = -math.inf
        self._camera = np.zeros((0, 5))
        self._camera_ids: list[int] = []
        self._camera_time = -math.inf
        self._map = self._load_map(values['map_file'])
        self._walls = arena_walls(values['arena']) if values['walls'] else np.zeros((0, 5))
        self._tracker = ObstacleTracker(**tracker_options(values))
        self._t0 = time.monotonic()
        self._work = threading.Condition()
        self._pending: list[tuple[float, np.ndarray, np.ndarray, tuple | None]] = []
        self._tracks: tuple[list[int], np.ndarray] = ([], np.zeros((0, 5)))
        self._running = True
        self._worker = threading.Thread(target=self._track_loop, name='ellipse_tracker',
                                        daemon=True)
        self._worker.start()
        self._pub = self.create_publisher(MarkerArray, 'obstacles', qos.LATCHED)
        self._ir.subscribe(self, qos.SENSOR)
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos.SENSOR)
        self.create_subscription(MarkerArray, 'obstacles/camera', self._on_camera, qos.LATCHED)
        self.create_timer(1.0 / float(values['rate']), self._step)
        self.get_logger().info(f'{len(self._ir.names)} IR sensors, {len(self._map)} map obstacles'
                               + (f", walls round {list(values['arena'])}" if len(self._walls)
                                  else ''))

    @staticmethod
    def _build(values: dict) -> dict:
        arena = np.asarray(values['arena'], dtype=float)
        if arena.shape != (4,) or not np.all(np.isfinite(arena)) \
                or not (arena[0] < arena[1] and arena[2] < arena[3]):
            raise ValueError('arena must be four finite values xmin < xmax, ymin < ymax, '
                             f"got {list(values['arena'])}")
        if values['track_memory'] < values['track_min_points']:
            raise ValueError(f"track_memory ({values['track_memory']}) must be >= "
                             f"track_min_points ({values['track_min_points']})")
        return dict(values)

    def _load_map(self, path: str) -> np.ndarray:
        if not path:
            return np.zeros((0, 5))
        from ellipse_nav.world_files import load_world
        return np.asarray(load_world(path).obstacles, dtype=float).reshape(-1, 5)

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            self._pose = conversions.pose_stamped_to_array(msg, self._live.current['frame_id'])
        except conversions.FrameError as exc:     # IR hits would be placed in the wrong frame
            self.get_logger().error(f'pose ignored: {exc}', throttle_duration_sec=2.0)
            return
        except ValueError:
            return
        self._pose_time = time.monotonic()

    def _on_camera(self, msg: MarkerArray) -> None:
        try:
            ellipses, keys = conversions.marker_array_to_ellipses(
                msg, self._live.current['frame_id'])
        except conversions.FrameError as exc:
            self.get_logger().error(f'obstacles/camera ignored: {exc}', throttle_duration_sec=2.0)
            return
        self._camera, self._camera_ids = ellipses, [k[1] for k in keys]
        self._camera_time = time.monotonic()

    def hit_points(self, now: float, values: dict
                   ) -> tuple[np.ndarray, np.ndarray, tuple | None]:
        """World IR hit points, their sensor positions and the free rays.

        Returns
        -------
        (points, sensors, free) : tuple
            Points and sensors, shapes (M, 2), (M, 2) [m]; ``free`` as
            ``ObstacleTracker.update`` takes it: every sensor's position (S, 2)
            [m], heading (S,) [rad] and free range (S,) [m]
            (``RangeInputs.free``: capped at ``ir_max_range``, NaN where
            stale or NaN); None without a current pose.
        """
        if self._pose is None or now - self._pose_time > values['pose_timeout']:
            return np.zeros((0, 2)), np.zeros((0, 2)), None
        ranges = self._ir.fresh(now, values['range_timeout'])
        ranges = np.where(ranges <= values['ir_max_range'], ranges, np.inf)
        xy, heading = core_ir.sensor_poses(self._pose, values['ir_mount_radius'],
                                           self._ir.headings)
        points = core_ir.range_points(xy, heading, ranges)
        ok = np.isfinite(points[:, 0])
        free = (xy, heading,
                self._ir.free(now, values['range_timeout'], values['ir_max_range']))
        return points[ok], xy[ok], free

    def known(self, now: float, values: dict) -> tuple[np.ndarray, list[int], str]:
        """Camera ellipses (if fresh and enabled) and their ids."""
        if values['use_camera'] and now - self._camera_time <= values['camera_timeout']:
            return self._camera, [camera_marker_id(i) for i in self._camera_ids], 'camera'
        return np.zeros((0, 5)), [], 'camera'

    def _step(self) -> None:
        values = self._live.current
        now = time.monotonic()
        camera, camera_ids, _ = self.known(now, values)
        known = np.concatenate([self._map, self._walls, camera])
        ids_ir, ellipses_ir = [], np.zeros((0, 5))
        if values['use_ir']:
            points, sensors, free = self.hit_points(now, values)
            far = unexplained(points, known, values['known_distance'])
            points, sensors = points[far], sensors[far]
            with self._work:
                self._pending.append((now - self._t0, points, sensors, free))
                self._work.notify()
                ids_ir, ellipses_ir = self._tracks
        stamp = self.get_clock().now().to_msg()
        frame, height = values['frame_id'], values['obstacle_height']
        # serialized here, three times faster than building Marker objects for rclpy
        self._pub.publish(conversions.ellipse_groups_to_raw_marker_array([
            (self._map, [MAP_ID_BASE + i for i in range(len(self._map))], 'map'),
            (self._walls, [WALL_ID_BASE + i for i in range(len(self._walls))], 'walls'),
            (camera, camera_ids, 'camera'),
            (ellipses_ir, [int(i) for i in ids_ir], 'ir')], frame, stamp, height))

    def _track_loop(self) -> None:
        """Worker: feed the queued points to the tracker, keep its latest result."""
        while True:
            with self._work:
                self._work.wait_for(lambda: self._pending or not self._running)
                if not self._running:
                    return
                batch, self._pending = self._pending, []
            t = batch[-1][0]
            points = np.concatenate([b[1] for b in batch]).reshape(-1, 2)
            sensors = np.concatenate([b[2] for b in batch]).reshape(-1, 2)
            free = _joined_rays([b[3] for b in batch])
            try:
                ids, ellipses = self._tracker.update(t, points, sensors, free)
            except ValueError as exc:
                self.get_logger().error(f'tracker refused an update: {exc}',
                                        throttle_duration_sec=2.0)
                continue
            ellipses = np.asarray(ellipses, dtype=float).reshape(-1, 5)
            good = np.all(np.isfinite(ellipses), axis=1) & (ellipses[:, 3] > 0.0)
            result = ([int(i) for i, g in zip(ids, good) if g], ellipses[good])
            if len(result[0]) != len(self._tracks[0]):
                self.get_logger().info(f'{len(result[0])} obstacles seen by IR')
            with self._work:
                self._tracks = result

    def destroy_node(self):
        """Stop the tracker worker, then destroy the node."""
        with self._work:
            self._running = False
            self._work.notify()
        self._worker.join(2.0)
        return super().destroy_node()


def main(args=None):
    """Run the ellipse estimator until Ctrl-C / SIGTERM."""
    run_node(EllipseEstimatorNode, args)


if __name__ == '__main__':
    main()
