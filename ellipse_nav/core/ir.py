"""Khepera III body infrared sensors: layout, calibration, ray casting.

The layout and the default calibration table are those of ``khepera3.md``
(K-Team Khepera III manual, published calibration data): 9 body sensors at
about 65 mm from the centre; raw reading against distance from the sensor,
saturating under 1 cm and fading into the noise floor past 25 cm. The
conversion interpolates the table monotonically in log-log space and never
extrapolates: closer than the first entry reads as that entry (saturation),
farther than the last entry is ``+inf`` (REP-117: nothing seen).

Simulated scans cast a fan of rays over each sensor's cone (about 20 deg)
onto the true obstacle ellipses and keep the nearest hit, the way the real
sensor reports the strongest reflection.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ellipse_nav.core import ellipse as _ellipse
from ellipse_nav.core.geometry import ray_box_exit, wrap_angle

__all__ = [
    'SENSOR_NAMES', 'SENSOR_HEADINGS_DEG', 'SENSOR_HEADINGS', 'MOUNT_RADIUS', 'CONE_ANGLE', 'N_SENSORS',
    'CalibrationError', 'Calibration', 'DEFAULT_CALIBRATION', 'reading_to_range',
    'range_to_reading', 'sensor_poses', 'ray_cast', 'ConeCast', 'cone_cast', 'IRScan', 'scan',
    'range_points',
]

#: Body sensor names in the order of the ``N`` reply (khepera3.md).
SENSOR_NAMES = ('back_left', 'left_90', 'left_45', 'front_left', 'front_right',
                'right_45', 'right_90', 'back_right', 'back')
#: Sensor headings in the robot frame [deg] (0 = forward, positive = left).
SENSOR_HEADINGS_DEG = (128.0, 77.0, 43.0, 13.0, -13.0, -43.0, -77.0, -128.0, 180.0)
#: The same [rad].
SENSOR_HEADINGS = np.deg2rad(np.array(SENSOR_HEADINGS_DEG))
#: Distance of the sensors from the robot centre [m].
MOUNT_RADIUS = 0.065
#: Full opening angle of a sensor's cone [rad].
CONE_ANGLE = np.deg2rad(20.0)
N_SENSORS = len(SENSOR_NAMES)

_DEFAULT_DISTANCES = (0.01, 0.0225, 0.0405, 0.0585, 0.0855, 0.1035, 0.153, 0.25)
_DEFAULT_READINGS = (3950.0, 1945.0, 653.0, 284.0, 101.0, 60.0, 23.0, 11.0)


class CalibrationError(ValueError):
    """A calibration table is not usable (not monotonic, non-positive, too short)."""


@dataclass(frozen=True)
class Calibration:
    """Raw IR reading against distance from the sensor.

    Attributes
    ----------
    distances : tuple of float
        Strictly increasing distances [m], all > 0.
    readings : tuple of float
        Strictly decreasing raw readings (> 0), same length (>= 2).
    """

    distances: tuple = _DEFAULT_DISTANCES
    readings: tuple = _DEFAULT_READINGS

    def __post_init__(self):
        d = np.asarray(self.distances, dtype=float)
        r = np.asarray(self.readings, dtype=float)
        if d.ndim != 1 or d.shape != r.shape or d.size < 2:
            raise CalibrationError(
                'calibration needs two equal-length lists of >= 2 entries, got '
                f'{d.size} distances '
                f'and {r.size} readings')
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(r))):
            raise CalibrationError('calibration entries must be finite')
        if np.any(d <= 0) or np.any(r <= 0):
            raise CalibrationError(
                'calibration distances and readings must be > 0 (log interpolation)')
        if np.any(np.diff(d) <= 0):
            raise CalibrationError(
                f'calibration distances must increase strictly, got {d.tolist()}')
        if np.any(np.diff(r) >= 0):
            raise CalibrationError(
                f'calibration readings must decrease strictly, got {r.tolist()}')
        object.__setattr__(self, 'distances', tuple(float(x) for x in d))
        object.__setattr__(self, 'readings', tuple(float(x) for x in r))

    @property
    def min_range(self) -> float:
        """Nearest tabulated distance [m] (readings at or above saturate here)."""
        return self.distances[0]

    @property
    def max_range(self) -> float:
        """Farthest tabulated distance [m]; beyond it nothing is seen."""
        return self.distances[-1]

    def distance(self, reading: np.ndarray | float) -> np.ndarray:
        """Raw readings -> distances [m], shape of ``reading`` (:func:`reading_to_range`)."""
        return reading_to_range(reading, self)

    def reading(self, distance: np.ndarray | float) -> np.ndarray:
        """Distances [m] -> noise-free raw readings, shape of ``distance`` (:func:`range_to_reading`)."""
        return range_to_reading(distance, self)


DEFAULT_CALIBRATION = Calibration()


def reading_to_range(reading, calibration: Calibration = DEFAULT_CALIBRATION) -> np.ndarray:
    """Convert raw readings to distances from the sensor.

    Parameters
    ----------
    reading : array_like, shape (...)
        Raw proximity readings (counts).
    calibration : Calibration

    Returns
    -------
    numpy.ndarray, shape (...)
        Distance [m]; the table's first distance for readings at or above
        its first (saturated) reading, ``+inf`` below its last reading or for
        non-finite / non-positive readings. Never extrapolated.
    """
    r = np.asarray(reading, dtype=float)
    lr = np.log(np.asarray(calibration.readings))
    ld = np.log(np.asarray(calibration.distances))
    with np.errstate(divide='ignore', invalid='ignore'):
        lx = np.log(np.where(r > 0, r, np.nan))
    ok = np.isfinite(lx) & (r >= calibration.readings[-1])
    # np.interp needs increasing x: reverse the (decreasing) readings.
    out = np.exp(np.interp(np.where(ok, lx, lr[-1]), lr[::-1], ld[::-1]))
    out = np.where(r >= calibration.readings[0], calibration.distances[0], out)  # saturated
    return np.where(ok, out, np.inf)


def range_to_reading(distance, calibration: Calibration = DEFAULT_CALIBRATION) -> np.ndarray:
    """Convert distances from the sensor to raw readings (the inverse table).

    Parameters
    ----------
    distance : array_like, shape (...)
        [m]; ``+inf`` or NaN means nothing in range.
    calibration : Calibration

    Returns
    -------
    numpy.ndarray, shape (...)
        Raw reading: saturated (first reading) at or below the first
        distance, 0 beyond the last distance, log-log interpolated between.
    """
    d = np.asarray(distance, dtype=float)
    lr = np.log(np.asarray(calibration.readings))
    ld = np.log(np.asarray(calibration.distances))
    inside = np.isfinite(d) & (d <= calibration.max_range)
    dd = np.clip(np.where(inside, d, calibration.max_range), calibration.min_range,
                 calibration.max_range)
    out = np.exp(np.interp(np.log(dd), ld, lr))
    out = np.where(dd <= calibration.min_range, calibration.readings[0], out)  # saturated
    return np.where(inside, out, 0.0)


def sensor_poses(pose, mount_radius: float = MOUNT_RADIUS,
                 headings=SENSOR_HEADINGS) -> tuple[np.ndarray, np.ndarray]:
    """World positions and headings of the body sensors.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        Robot pose ``x, y, theta`` [m, m, rad].
    mount_radius : float
        Sensor distance from the centre [m].
    headings : array_like, shape (S,)
        Sensor headings in the robot frame [rad].

    Returns
    -------
    xy : numpy.ndarray, shape (..., S, 2)
        Sensor positions [m].
    heading : numpy.ndarray, shape (..., S)
        World headings [rad], wrapped.
    """
    p = np.asarray(pose, dtype=float)
    ang = p[..., 2:3] + np.asarray(headings, dtype=float)
    xy = p[..., None, :2] + mount_radius * np.stack([np.cos(ang), np.sin(ang)], -1)
    return xy, wrap_angle(ang)


def ray_cast(origin, heading, ellipses, valid=None) -> np.ndarray:
    """Distance along rays to the first crossing of ellipse boundaries.

    Parameters
    ----------
    origin : array_like, shape (..., 2)
        Ray origins [m].
    heading : array_like, shape (...)
        Ray directions [rad].
    ellipses : array_like, shape (..., N, 5)
        Obstacles ``h, k, A, B, omega``; broadcast against the ray batch.
    valid : array_like of bool, shape (..., N), optional

    Returns
    -------
    numpy.ndarray, shape (...)
        Nearest non-negative ray parameter t [m] where the ray meets an
        ellipse boundary, ``+inf`` if none. A ray starting inside an ellipse
        reports 0 (the sensor is touching or inside the obstacle).
    """
    o = np.asarray(origin, dtype=float)[..., None, :]
    th = np.asarray(heading, dtype=float)[..., None]
    e = np.asarray(ellipses, dtype=float)
    direction = np.stack([np.cos(th), np.sin(th)], -1)
    t = _ellipse.ray_intersect(e, o, direction)
    # a sensor touching or inside an obstacle sees it at distance 0
    t = np.where(_ellipse.implicit(e, o) <= 1.0, 0.0, t)
    if valid is not None:
        t = np.where(np.asarray(valid, dtype=bool), t, np.inf)
    return t.min(axis=-1) if t.shape[-1] else np.full(t.shape[:-1], np.inf)


@dataclass
class IRScan:
    """One simulated scan of the body sensors for W robots.

    Attributes
    ----------
    ranges : numpy.ndarray, shape (W, S)
        Measured distance from each sensor [m] (after the reading noise and
        the calibration round trip), ``+inf`` when nothing is in range.
    readings : numpy.ndarray, shape (W, S)
        Raw readings (counts).
    true_ranges : numpy.ndarray, shape (W, S)
        Noise-free nearest distance over the cone [m] (``+inf`` if none).
    hit_points : numpy.ndarray, shape (W, S, 2)
        True world point of the nearest hit [m], NaN where nothing is in range.
    sensor_xy : numpy.ndarray, shape (W, S, 2)
        Sensor positions [m].
    sensor_heading : numpy.ndarray, shape (W, S)
        Sensor headings in the world [rad].
    """

    ranges: np.ndarray
    readings: np.ndarray
    true_ranges: np.ndarray
    hit_points: np.ndarray
    sensor_xy: np.ndarray
    sensor_heading: np.ndarray


@dataclass(frozen=True)
class ConeCast:
    """Every ray of every body sensor's cone, for W robots (:func:`cone_cast`).

    Attributes
    ----------
    t : numpy.ndarray, shape (W, S, R)
        Distance along each ray to the first obstacle boundary or arena side
        [m]; 0 for a sensor touching or inside an obstacle, ``+inf`` for none.
    ray_heading : numpy.ndarray, shape (W, S, R)
        World heading of each ray [rad].
    sensor_xy : numpy.ndarray, shape (W, S, 2)
        Sensor positions [m].
    sensor_heading : numpy.ndarray, shape (W, S)
        Sensor axis headings in the world [rad].
    """

    t: np.ndarray
    ray_heading: np.ndarray
    sensor_xy: np.ndarray
    sensor_heading: np.ndarray


def cone_cast(pose, ellipses, valid=None, *, n_rays: int = 5, cone: float = CONE_ANGLE,
              mount_radius: float = MOUNT_RADIUS, headings=SENSOR_HEADINGS,
              box=None) -> ConeCast:
    """Cast ``n_rays`` rays spread evenly over each body sensor's cone.

    The geometry shared by :func:`scan` (the survey's sensors) and
    ``fake_khepera`` (the simulated robot's), before any calibration.

    Parameters
    ----------
    pose : array_like, shape (W, 3)
    ellipses : array_like, shape (W, N, 5)
    valid : array_like of bool, shape (W, N), optional
    n_rays : int
        Rays per cone (>= 1; 1 = the axis only).
    cone : float
        Full cone angle [rad].
    mount_radius : float
        [m]
    headings : array_like, shape (S,)
        [rad], robot frame.
    box : array_like, shape (W, 4) or (4,), optional
        Each robot's arena (or one for all) ``xmin, xmax, ymin, ymax`` [m]:
        its sides are walls to the sensors too, as a room's are. None: no
        sides.

    Returns
    -------
    ConeCast

    Raises
    ------
    ValueError
        If ``n_rays < 1``.
    """
    if n_rays < 1:
        raise ValueError(f'n_rays must be >= 1, got {n_rays}')
    p = np.atleast_2d(np.asarray(pose, dtype=float))
    e = np.asarray(ellipses, dtype=float).reshape(p.shape[0], -1, 5)
    xy, heading = sensor_poses(p, mount_radius, headings)             # (W,S,2), (W,S)
    offsets = np.linspace(-cone / 2, cone / 2, n_rays) if n_rays > 1 else np.zeros(1)
    ray_heading = heading[..., None] + offsets                         # (W,S,R)
    ray_origin = np.broadcast_to(xy[:, :, None, :], ray_heading.shape + (2,))
    vv = None if valid is None else np.asarray(valid, dtype=bool)[:, None, None, :]
    t = ray_cast(ray_origin, ray_heading, e[:, None, None, :, :], vv)   # (W,S,R)
    if box is not None:
        dirs = np.stack([np.cos(ray_heading), np.sin(ray_heading)], -1)
        box = np.broadcast_to(np.asarray(box, dtype=float), (p.shape[0], 4))
        t = np.minimum(t, ray_box_exit(ray_origin, dirs, box[:, None, None, :]))
    return ConeCast(t=t, ray_heading=ray_heading, sensor_xy=xy, sensor_heading=heading)


def scan(pose, ellipses, valid=None, *, calibration: Calibration = DEFAULT_CALIBRATION,
         noise: float = 0.0, rng: np.random.Generator | None = None, n_rays: int = 5,
         cone: float = CONE_ANGLE, mount_radius: float = MOUNT_RADIUS,
         headings=SENSOR_HEADINGS, box=None, normal: np.ndarray | None = None) -> IRScan:
    """Simulate the body IR sensors of W robots against true obstacles.

    The nearest of each cone's rays (:func:`cone_cast`) is the reflection
    the sensor reports, through the calibration and the reading noise.

    Parameters
    ----------
    pose, ellipses, valid, n_rays, cone, mount_radius, headings, box
        As for :func:`cone_cast`.
    calibration : Calibration
    noise : float
        Relative standard deviation of the raw reading (multiplicative
        zero-mean Gaussian, e.g. 0.05 for 5 %); 0 for a noise-free scan.
    rng : numpy.random.Generator, optional
        Draws the noise; one of ``rng`` and ``normal`` is required when ``noise > 0``.
    normal : numpy.ndarray, shape (W, n_sensors), optional
        Standard normal draws to use instead of ``rng`` (e.g. one stream per
        world, so that a world's noise does not depend on its batch).

    Returns
    -------
    IRScan

    Raises
    ------
    ValueError
        If ``noise`` is negative, ``noise > 0`` with neither ``rng`` nor
        ``normal``, ``normal`` of another shape than the readings, or ``n_rays < 1``.
    """
    if noise < 0:
        raise ValueError(f'noise must be >= 0, got {noise}')
    if noise > 0 and rng is None and normal is None:
        raise ValueError('noise > 0 needs an rng (numpy.random.Generator) or normal draws')
    fan = cone_cast(pose, ellipses, valid, n_rays=n_rays, cone=cone,
                    mount_radius=mount_radius, headings=headings, box=box)
    t, ray_heading, xy, heading = fan.t, fan.ray_heading, fan.sensor_xy, fan.sensor_heading
    best = np.argmin(t, axis=-1)
    true_range = np.take_along_axis(t, best[..., None], -1)[..., 0]
    best_heading = np.take_along_axis(ray_heading, best[..., None], -1)[..., 0]
    seen = true_range <= calibration.max_range
    hit = xy + true_range[..., None] * np.stack([np.cos(best_heading), np.sin(best_heading)], -1)
    hit = np.where(seen[..., None], hit, np.nan)
    reading = range_to_reading(np.where(seen, true_range, np.inf), calibration)
    if noise > 0:
        if normal is None:
            normal = rng.standard_normal(reading.shape)
        elif np.shape(normal) != reading.shape:
            raise ValueError(f'normal must have the readings\' shape {reading.shape}, '
                             f'got {np.shape(normal)}')
        reading = reading * (1.0 + noise * normal)
        reading = np.where(seen, np.clip(reading, 0.0, None), 0.0)
    ranges = reading_to_range(reading, calibration)
    return IRScan(ranges=ranges, readings=reading, true_ranges=np.where(seen, true_range, np.inf),
                  hit_points=hit, sensor_xy=xy, sensor_heading=heading)


def range_points(sensor_xy, sensor_heading, ranges) -> np.ndarray:
    """World points implied by measured ranges along the sensor axes.

    This is what a perception pipeline can compute from the readings alone
    (the sensor does not know where in its cone the reflection came from).

    Parameters
    ----------
    sensor_xy : array_like, shape (..., 2)
    sensor_heading : array_like, shape (...)
    ranges : array_like, shape (...)
        [m], ``+inf`` for nothing seen.

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        Points [m], NaN where the range is not finite.
    """
    r = np.asarray(ranges, dtype=float)
    th = np.asarray(sensor_heading, dtype=float)
    unit = np.stack([np.cos(th), np.sin(th)], -1)
    pts = np.asarray(sensor_xy, dtype=float) + r[..., None] * unit
    return np.where(np.isfinite(r)[..., None], pts, np.nan)
