"""IR hit points over time -> clustered tracks -> fitted ellipses with stable ids.

Each update takes the world-frame points measured since the last one (and
the positions of the sensors that measured them). A point joins the track
whose fitted ellipse or stored points lie within ``gap`` of it; a point
within ``gap`` of two tracks merges them (the older id survives) unless
both are already fitted obstacles (touching obstacles such as the sides of
a U stay apart, the point joins the nearer); the
remaining points are clustered by single linkage with the same gap and start
new tracks. Every track keeps a bounded memory of its latest points and is
refitted by weighted least squares (:func:`fitting.fit_ellipse`, weights
from :func:`fitting.distance_weights`: far readings count less, as in
Adouane et al. 2011) once it holds ``min_points`` points. A fit that would
put a sensor that saw the obstacle inside the obstacle is refused (the
previous fit is kept). Tracks not seen for ``timeout`` seconds are dropped.

Free space clears tracks too: an update may carry the rays along which the
sensors saw nothing nearer than their range. A stored point that such a ray
passes through (within ``carve_width`` of its axis, more than
``carve_slack`` before its end, no farther than ``carve_range``) is erased
if its track has not been seen for ``carve_after`` seconds, and a track
left with fewer than ``min_points`` points is dropped. An obstacle that
moved away is then forgotten as soon as a sensor looks through its old
place, not only after ``timeout``; the tracks in view are left alone. A
partly erased track is refitted at once; if that fit is refused, its
previous ellipse stays until a fit is accepted or the track goes.

Deterministic: the same inputs give the same ids and ellipses.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ellipse_nav.core import ellipse as _ellipse
from ellipse_nav.core import fitting as _fitting

__all__ = ['TrackerError', 'Track', 'ObstacleTracker', 'cluster_points', 'unexplained',
           'KNOWN_DISTANCE']

KNOWN_DISTANCE = 0.06
"""[m] An IR point this close to a known obstacle (map, camera, wall) is explained by it."""

FIT_POINTS = 120
"""The default most stored points of a track that enter one fit."""


class TrackerError(ValueError):
    """Invalid tracker settings or inputs."""


def unexplained(points: np.ndarray, known: np.ndarray,
                known_distance: float = KNOWN_DISTANCE) -> np.ndarray:
    """Which points no known obstacle explains, so that they go to the tracker.

    Parameters
    ----------
    points : array_like, shape (M, 2)
        IR hit points [m]; a non-finite one is never unexplained (it is no
        evidence of an obstacle).
    known : array_like, shape (K, 5)
        Known ellipses ``(h, k, A, B, omega)`` (a map, the camera's, walls);
        rows with a non-finite value are ignored.
    known_distance : float
        [m] A point within this Eberly distance of a known ellipse (or
        inside one) is explained by it.

    Returns
    -------
    numpy.ndarray of bool, shape (M,)
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    known = np.asarray(known, dtype=float).reshape(-1, 5)
    known = known[np.all(np.isfinite(known), axis=1)]
    finite = np.all(np.isfinite(points), axis=1)
    if not len(known) or not finite.any():
        return finite
    out = np.zeros(len(points), dtype=bool)
    d = _ellipse.distance_only(known[None], points[finite][:, None])
    out[finite] = np.min(d, axis=1) > known_distance
    return out


@dataclass
class Track:
    """One tracked obstacle.

    Attributes
    ----------
    id : int
        Stable identifier (never reused by a tracker).
    points : collections.deque of (x, y, sensor_x, sensor_y)
        Latest points [m], bounded by the tracker's ``memory``.
    first_seen, last_seen : float
        [s]
    ellipse : numpy.ndarray, shape (5,), or None
        Latest accepted fit.
    residual : float
        Weighted RMS orthogonal distance of that fit [m] (NaN before a fit).
    dirty : bool
        New points since the last fit.
    """

    id: int
    points: deque
    first_seen: float
    last_seen: float
    ellipse: np.ndarray | None = None
    residual: float = float('nan')
    dirty: bool = True
    fit_count: int = field(default=0)
    fit_time: float = float('-inf')

    def xy(self) -> np.ndarray:
        """Stored points, shape (M, 2) [m]."""
        return np.array(self.points, dtype=float).reshape(-1, 4)[:, :2]

    def sensors(self) -> np.ndarray:
        """Sensor positions of the stored points, shape (M, 2) [m]."""
        return np.array(self.points, dtype=float).reshape(-1, 4)[:, 2:]


def cluster_points(points: np.ndarray, gap: float) -> np.ndarray:
    """Single-linkage clusters: points closer than ``gap`` (transitively) share a label.

    Parameters
    ----------
    points : array_like, shape (M, 2)
    gap : float
        [m]

    Returns
    -------
    numpy.ndarray of int, shape (M,)
        Labels 0..K-1 in order of first appearance.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    m = len(p)
    labels = np.full(m, -1)
    if m == 0:
        return labels
    near = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1]) <= gap
    k = 0
    for i in range(m):
        if labels[i] >= 0:
            continue
        stack = [i]
        labels[i] = k
        while stack:
            j = stack.pop()
            for n in np.flatnonzero(near[j] & (labels < 0)):
                labels[n] = k
                stack.append(n)
        k += 1
    return labels


class ObstacleTracker:
    """Cluster IR hit points over time into obstacles and fit ellipses.

    Parameters
    ----------
    gap : float
        Association / clustering distance [m], > 0.
    memory : int
        Points kept per track (the latest), >= min_points.
    timeout : float
        Drop a track not seen for this long [s], > 0. 30 s (10 s until
        2026-12-21): with 30 s the IR survey reached 82, 83 and 81 worlds of
        seeds 0-2 instead of 79, 78 and 78 (docs/experiments.md); a robot
        that circles a group of obstacles for longer than 10 s forgets the
        tracks behind it, the likely cause (not checked run by run). Without
        free rays (``update(..., free=...)``) tracks are cleared by age
        only, so an obstacle that moves away unseen leaves its track this long.
    min_points : int
        Points needed before a track is fitted and reported (>= 5, the WLS fit's minimum).
    weight_scale : float
        Sensor-point distance at which a point's weight halves [m]
        (:func:`fitting.distance_weights`).
    min_spacing : float
        A new point closer than this to a stored point of its track only
        refreshes the track (keeps the memory from filling with one spot) [m].
    min_axis, max_axis : float
        Bounds on the fitted semi-axes [m].
    extent_slack : float
        Bounded support: a fit may not reach farther than this beyond the
        stored points along its major axis [m]; a longer fit (a wall seen
        from one side leaves its length free) is shortened and recentred on
        the points.
    refit_period : float
        A track is refitted at most this often [s] (its first fit is immediate).
    fit_points : int, optional
        At most this many stored points (evenly spaced in memory order) enter
        a fit, which bounds its cost (>= min_points; default ``FIT_POINTS``,
        or ``min_points`` if that is more).
    carve_range : float
        Free rays clear stored points up to this distance from their sensor
        [m], >= 0; 0 turns the clearing off. A ray that saw nothing counts
        as free this far, so it must not exceed the range within which the
        sensor reliably sees an obstacle. The default is the simulated
        sensors' range (``ir.DEFAULT_CALIBRATION.max_range``);
        ``ellipse_estimator`` passes its ``track_carve_range``.
    carve_width : float
        A point this close to a free ray's axis is on the ray [m], > 0.
    carve_slack : float
        Points within this of a free ray's end are kept (range noise) [m], >= 0.
    carve_after : float
        Only the points of tracks not seen for this long are erased [s],
        >= 0: a track in view is being refreshed, and erasing its points
        (the ones the cone's blur put off the surface) cost the IR survey
        worlds (docs/experiments.md).
    """

    def __init__(self, *, gap: float = 0.06, memory: int = 120, timeout: float = 30.0,
                 min_points: int = 5, weight_scale: float = 0.1, min_spacing: float = 0.004,
                 min_axis: float = 0.01, max_axis: float = 2.0, extent_slack: float = 0.03,
                 refit_period: float = 0.5, fit_points: int | None = None,
                 carve_range: float = 0.25,
                 carve_width: float = 0.01, carve_slack: float = 0.02,
                 carve_after: float = 1.0):
        if not (gap > 0 and timeout > 0 and weight_scale > 0 and min_spacing >= 0):
            raise TrackerError('gap, timeout and weight_scale must be > 0, min_spacing >= 0; got '
                               f'gap={gap}, timeout={timeout}, weight_scale={weight_scale}, '
                               f'min_spacing={min_spacing}')
        if int(min_points) < 5:
            raise TrackerError(
                f'min_points must be >= 5 (the ellipse fit needs 5), got {min_points}')
        if int(memory) < int(min_points):
            raise TrackerError(f'memory ({memory}) must be >= min_points ({min_points})')
        if not (0 < min_axis <= max_axis):
            raise TrackerError(f'need 0 < min_axis <= max_axis, got {min_axis}, {max_axis}')
        self.gap = float(gap)
        self.memory = int(memory)
        self.timeout = float(timeout)
        self.min_points = int(min_points)
        self.weight_scale = float(weight_scale)
        self.min_spacing = float(min_spacing)
        self.min_axis = float(min_axis)
        self.max_axis = float(max_axis)
        if not (extent_slack >= 0 and refit_period >= 0):
            raise TrackerError(f'extent_slack and refit_period must be >= 0, got {extent_slack}, '
                               f'{refit_period}')
        self.extent_slack = float(extent_slack)
        self.refit_period = float(refit_period)
        if fit_points is None:         # the default, or min_points if that is more
            fit_points = max(FIT_POINTS, self.min_points)
        if int(fit_points) < self.min_points:
            raise TrackerError(
                f'fit_points ({fit_points}) must be >= min_points ({self.min_points})')
        self.fit_points = int(fit_points)
        if not (carve_range >= 0 and carve_width > 0 and carve_slack >= 0
                and carve_after >= 0 and np.isfinite(carve_range)):
            raise TrackerError('need a finite carve_range >= 0, carve_width > 0, '
                               f'carve_slack >= 0 and carve_after >= 0, got {carve_range}, '
                               f'{carve_width}, {carve_slack}, {carve_after}')
        self.carve_range = float(carve_range)
        self.carve_width = float(carve_width)
        self.carve_slack = float(carve_slack)
        self.carve_after = float(carve_after)
        self.tracks: dict[int, Track] = {}
        self._next_id = 0
        self._time = -np.inf

    def reset(self) -> None:
        """Forget every track (ids keep increasing)."""
        self.tracks.clear()

    # -- association -------------------------------------------------------------------------
    def _distances(self, pts: np.ndarray) -> tuple[list, np.ndarray]:
        """Distance of each point to each track (nearest stored point or fitted outline)."""
        ids = sorted(self.tracks)
        d = np.full((len(pts), len(ids)), np.inf)
        for j, tid in enumerate(ids):
            tr = self.tracks[tid]
            xy = tr.xy()
            if len(xy):
                d[:, j] = np.min(np.hypot(pts[:, None, 0] - xy[None, :, 0],
                                          pts[:, None, 1] - xy[None, :, 1]), axis=1)
            if tr.ellipse is not None:
                de = np.abs(_ellipse.distance_only(tr.ellipse, pts))
                d[:, j] = np.minimum(d[:, j], de)
        return ids, d

    def _merge(self, keep: int, other: int) -> None:
        a, b = self.tracks[keep], self.tracks.pop(other)
        merged = list(b.points) + list(a.points)
        a.points = deque(merged[-self.memory:], maxlen=self.memory)
        a.first_seen = min(a.first_seen, b.first_seen)
        a.last_seen = max(a.last_seen, b.last_seen)
        if a.ellipse is None:
            a.ellipse, a.residual = b.ellipse, b.residual
        a.fit_time = -np.inf  # refit now; the old fit stays until a new one is accepted
        a.dirty = True

    def _add(self, tr: Track, p: np.ndarray, s: np.ndarray, t: float) -> None:
        tr.last_seen = t
        xy = tr.xy()
        if len(xy) and np.min(np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1])) < self.min_spacing:
            return
        tr.points.append((float(p[0]), float(p[1]), float(s[0]), float(s[1])))
        tr.dirty = True

    def _new_track(self, t: float) -> Track:
        tr = Track(id=self._next_id, points=deque(maxlen=self.memory), first_seen=t, last_seen=t)
        self.tracks[tr.id] = tr
        self._next_id += 1
        return tr

    # -- fitting -----------------------------------------------------------------------------
    def _clip_extent(self, e: np.ndarray, xy: np.ndarray) -> np.ndarray:
        u = np.array([np.cos(e[4]), np.sin(e[4])])
        s = (xy - e[:2]) @ u
        lo, hi = float(s.min()), float(s.max())
        half = 0.5 * (hi - lo) + self.extent_slack
        if e[2] <= half:
            return e
        out = e.copy()
        out[:2] = e[:2] + u * 0.5 * (lo + hi)
        out[2] = max(half, out[3])
        return out

    def _fit(self, tr: Track, t: float) -> None:
        tr.dirty = False
        tr.fit_time = t
        xy, sensors = tr.xy(), tr.sensors()
        if len(xy) < self.min_points:
            return
        if len(xy) > self.fit_points:
            pick = np.round(np.linspace(0, len(xy) - 1, self.fit_points)).astype(int)
            xy, sensors = xy[pick], sensors[pick]
        try:
            w = _fitting.distance_weights(xy, sensors, scale=self.weight_scale)
            fit = _fitting.fit_ellipse(xy, w, min_axis=self.min_axis, max_axis=self.max_axis)
        except _fitting.FitError:
            return
        e = np.asarray(fit.params, dtype=float)
        if not np.all(np.isfinite(e)):
            return
        e = self._clip_extent(e, xy)
        # the sensors saw the obstacle from outside: a fit swallowing one is wrong
        if np.any(_ellipse.implicit(e, sensors) < 1.0):
            return
        tr.ellipse = e
        tr.residual = float(fit.residual)
        tr.fit_count += 1

    # -- free space --------------------------------------------------------------------------
    def _free_rays(self, free: tuple | None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``free`` checked, as origins (R, 2) [m], unit directions (R, 2) and the lengths (R,)
        [m] within which points are erased; None when nothing is to be erased."""
        if free is None:
            return None
        try:
            origins, headings, ranges = free
            origins = np.asarray(origins, dtype=float).reshape(-1, 2)
            headings = np.asarray(headings, dtype=float).reshape(-1)
            ranges = np.asarray(ranges, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise TrackerError('free must be (origins (R, 2), headings (R,), ranges (R,))'
                               ) from None
        if not (len(origins) == len(headings) == len(ranges)):
            raise TrackerError(f'free: {len(origins)} origins, {len(headings)} headings and '
                               f'{len(ranges)} ranges')
        if self.carve_range <= 0.0:
            return None
        length = np.minimum(ranges, self.carve_range) - self.carve_slack  # NaN: no reading
        ok = np.all(np.isfinite(origins), axis=1) & np.isfinite(headings) & (length > 0.0)
        if not ok.any():
            return None
        units = np.stack([np.cos(headings[ok]), np.sin(headings[ok])], -1)
        return origins[ok], units, length[ok]

    def _carve(self, rays: tuple[np.ndarray, np.ndarray, np.ndarray], t: float) -> None:
        """Erase the points of unseen tracks that the free rays pass through; drop thin tracks."""
        origins, units, length = rays
        for tid in sorted(self.tracks):
            tr = self.tracks[tid]
            if t - tr.last_seen < self.carve_after:
                continue
            pts = np.array(tr.points, dtype=float).reshape(-1, 4)
            rel = pts[:, None, :2] - origins[None]                                # (M, R, 2)
            along = rel[..., 0] * units[:, 0] + rel[..., 1] * units[:, 1]
            across = np.abs(rel[..., 1] * units[:, 0] - rel[..., 0] * units[:, 1])
            seen_through = ((along > 0.0) & (along < length) & (across < self.carve_width)).any(1)
            if not seen_through.any():
                continue
            keep = pts[~seen_through]
            if len(keep) < self.min_points:
                del self.tracks[tid]
                continue
            tr.points = deque(map(tuple, keep.tolist()), maxlen=self.memory)
            tr.dirty = True
            tr.fit_time = -np.inf     # refit now on what is left

    # -- public ------------------------------------------------------------------------------
    def update(self, t: float, points, sensors=None, free: tuple | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Add the points measured at time ``t`` and return the current obstacles.

        Parameters
        ----------
        t : float
            Time [s]; must not decrease between calls.
        points : array_like, shape (M, 2)
            World-frame hit points [m]; rows with NaN are ignored. M may be 0.
        sensors : array_like, shape (M, 2) or (2,), optional
            Position of the sensor (or robot) that measured each point [m],
            used for the distance weights and the fit sanity check. Default:
            the point itself (all weights 1, no check).
        free : (origins, headings, ranges), optional
            The rays of this update: sensor positions (R, 2) [m], headings
            (R,) [rad] and measured ranges (R,) [m], ``+inf`` where nothing
            was seen, NaN where there is no reading. Each is free space up to
            its range (at most ``carve_range``); the stored points it passes
            through, of tracks not seen for ``carve_after``, are erased
            before the new points are added. Default:
            none (tracks are cleared by ``timeout`` only).

        Returns
        -------
        ids : numpy.ndarray of int, shape (K,)
            Stable ids of the fitted tracks, ascending.
        ellipses : numpy.ndarray, shape (K, 5)
            Their ellipses ``h, k, A, B, omega``.

        Raises
        ------
        TrackerError
            If the shapes do not match or ``t`` goes backwards.
        """
        rays = self._free_rays(free)
        t = float(t)
        pts, sen = self._inputs(t, points, sensors)
        self._time = t
        for tid in [i for i, tr in self.tracks.items() if t - tr.last_seen > self.timeout]:
            del self.tracks[tid]
        if rays is not None:
            self._carve(rays, t)
        if len(pts):
            self._associate(pts, sen, t)
        for tr in self.tracks.values():
            if tr.dirty and t - tr.fit_time >= self.refit_period:
                self._fit(tr, t)
        fitted = [tid for tid in sorted(self.tracks) if self.tracks[tid].ellipse is not None]
        ellipses = np.array([self.tracks[i].ellipse for i in fitted], dtype=float).reshape(-1, 5)
        return np.array(fitted, dtype=int), ellipses

    def _inputs(self, t: float, points, sensors) -> tuple[np.ndarray, np.ndarray]:
        """Checked finite points and their sensors [m], shapes (M, 2), (M, 2), at time ``t`` [s]."""
        if t < self._time:
            raise TrackerError(f'time went backwards: {t} < {self._time}')
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if sensors is None:
            sen = pts.copy()
        else:
            sen = np.asarray(sensors, dtype=float)
            sen = np.broadcast_to(sen, pts.shape) if sen.shape == (2,) else sen.reshape(-1, 2)
            if sen.shape != pts.shape:
                raise TrackerError(f'sensors must have shape (2,) or {pts.shape}, got {sen.shape}')
        ok = np.all(np.isfinite(pts), axis=1) & np.all(np.isfinite(sen), axis=1)
        return pts[ok], sen[ok]

    def _associate(self, pts: np.ndarray, sen: np.ndarray, t: float) -> None:
        """Points join (and may merge) the tracks near them; the rest start new tracks."""
        fresh = np.ones(len(pts), dtype=bool)
        if self.tracks:
            ids, d = self._distances(pts)
            for i in range(len(pts)):
                close = [ids[j] for j in np.flatnonzero(d[i] <= self.gap)
                         if ids[j] in self.tracks]
                if not close:
                    continue
                fitted = [c for c in close if self.tracks[c].ellipse is not None]
                if len(fitted) >= 2:
                    # established obstacles that touch (a corner, a U) stay apart:
                    # the point joins the nearest, only unfitted fragments merge
                    keep = min(fitted, key=lambda c: d[i, ids.index(c)])
                    others = [c for c in close if c not in fitted]
                else:
                    keep = min(close)
                    others = [c for c in close if c != keep]
                for other in others:
                    if other in self.tracks:
                        self._merge(keep, other)
                self._add(self.tracks[keep], pts[i], sen[i], t)
                fresh[i] = False
        labels = cluster_points(pts[fresh], self.gap)
        new_pts, new_sen = pts[fresh], sen[fresh]
        for k in range(labels.max() + 1 if labels.size else 0):
            tr = self._new_track(t)
            for i in np.flatnonzero(labels == k):
                self._add(tr, new_pts[i], new_sen[i], t)
