"""Batched headless simulator: W worlds stepped together as arrays.

Each step: obstacles move (constant velocity, bouncing off the arena walls),
the method perceives them (the true ellipses with fresh zero-mean Gaussian
noise, or the IR pipeline: ray-cast readings -> tracker -> weighted
least-squares fits), commands ``(v, w)``, the robots move along exact arcs
(eq 2), and the outcome of every world still running is checked against the
TRUE obstacles with the Eberly distance. Every world ends with exactly one
outcome: ``reached``, ``collision``, ``left_arena`` (the robot's disc
crosses a side of the arena: a room's wall), ``stuck`` or ``timeout``; a
world that has ended stops moving (its mask is cleared) while
the others go on.

In ``perception='ellipse'`` mode the per-step path has no Python loop over
worlds or obstacles; the IR mode loops over worlds for the trackers.
"""
from __future__ import annotations

import dataclasses
import time as _time
import zlib
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from ellipse_nav.core import ellipse as _ellipse
from ellipse_nav.core import ir as _ir
from ellipse_nav.core import kinematics as _kin
from ellipse_nav.core.geometry import norm2, wrap_angle
from ellipse_nav.core.world import PAD_ELLIPSE, StackedWorlds, World, stack_worlds

__all__ = [
    'OUTCOMES', 'REACHED', 'COLLISION', 'LEFT_ARENA', 'STUCK', 'TIMEOUT', 'RUNNING',
    'MODE_ATTRACTION', 'MODE_AVOIDANCE', 'MODE_REACHED',
    'MethodOutput', 'Method', 'EllipticMethod', 'CircularMethod', 'Trace', 'SimResult',
    'SimulationError', 'simulate', 'check_settings', 'obstacles_at', 'nearest_distance', 'STUCK_TIME',
    'STUCK_ROAM',
]

#: Outcome codes (index into :data:`OUTCOMES`); -1 while running.
RUNNING, REACHED, COLLISION, LEFT_ARENA, STUCK, TIMEOUT = -1, 0, 1, 2, 3, 4
OUTCOMES = ('reached', 'collision', 'left_arena', 'stuck', 'timeout')

STUCK_TIME = 30.0
"""[s] Default ``simulate(stuck_time=)``: this long without progress ends a run ``stuck``."""

STUCK_ROAM = 0.5
"""[m] Default ``simulate(stuck_roam=)``: new ground is this far from where a run has been.

1 m until 2026-12-21: a robot that followed R12's detour down one side of
a group and back up 0.8-1 m beside its way out (world 801 of seed 1)
covered no new ground for 30 s and ended stuck 14 s before it reached.
"""

IR_MODEL = 2
"""What the IR mode simulates: 1, the sensors see the obstacles only; 2 (since
2026-12-20), they see the arena's sides too and the tracker gets only the
points the wall ellipses do not explain. Recorded with survey results."""

# Same values as navigator.MODE_* (docs/design.md); repeated so that the
# simulator and the baselines do not need the navigator to import.
MODE_ATTRACTION, MODE_AVOIDANCE, MODE_REACHED = 0, 1, 2

_V_FLOOR = 0.01  # [m/s] speed floor of the curvature integral (turning on the spot)


class SimulationError(ValueError):
    """Invalid simulator arguments."""


@dataclass
class MethodOutput:
    """What a method returns for a batch of W worlds (all arrays of shape (W,)).

    Attributes
    ----------
    v, w : numpy.ndarray
        Commanded forward speed [m/s] and yaw rate [rad/s], already saturated.
    mode : numpy.ndarray of int
        ``MODE_*``; baselines report ``MODE_ATTRACTION``.
    active : numpy.ndarray of int
        Index of the obstacle being avoided, -1 if none.
    v1, v2 : numpy.ndarray
        Lyapunov values V1 = d^2/2 and V2 = theta_e^2/2 (NaN where undefined).
    direction : numpy.ndarray of int, optional
        Avoidance direction (+1 clockwise, -1 counter-clockwise, 0 none).
    """

    v: np.ndarray
    w: np.ndarray
    mode: np.ndarray
    active: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    direction: np.ndarray | None = None


class Method(Protocol):
    """A navigation method for a batch of worlds (docs/design.md)."""

    name: str

    def reset(self, n_worlds: int) -> None:
        """Forget all memory and prepare for ``n_worlds`` worlds."""

    def step(self, pose: np.ndarray, target: np.ndarray, obstacles: np.ndarray,
             valid: np.ndarray, dt: float) -> MethodOutput:
        """One control step: pose (W,3), target (W,2), obstacles (W,N,5), valid (W,N)."""

    # Optional: ``keep(mask)`` -- forget the worlds where mask (shape (W,)) is False;
    # later steps receive only the others. The simulator then stops stepping ended worlds.
    # Optional: ``uses_ranges = True`` -- in the IR mode ``step`` also gets
    # ``ranges=navigator.RangeScan`` (the latest raw scan, shape (W, 9)).


class EllipticMethod:
    """The paper's method: ``navigator.navigation_step`` on the perceived ellipses.

    Parameters
    ----------
    gains : control.NavGains, optional
        Defaults to ``NavGains()``.
    replan : planner.ReplanOptions, optional
        R12: plan a grid path on the perceived obstacles when a robot stalls
        and move its target along it (:mod:`ellipse_nav.core.planner`); off
        when None.
    """

    name = 'elliptic'
    uses_ranges = True
    """simulate() passes the IR mode's raw ranges (``ranges=``, for R11)."""

    def __init__(self, gains=None, replan=None):
        from ellipse_nav.core import control
        self.gains = control.NavGains() if gains is None else gains
        self.replan = replan
        self.memory = None
        self.replanner = None

    def reset(self, n_worlds: int) -> None:
        from ellipse_nav.core import navigator, planner
        self.memory = navigator.NavMemory.empty(n_worlds)
        self.last = None
        self.replanner = None if self.replan is None else planner.Replanner(
            n_worlds, self.replan, self.gains.robot_radius)

    def keep(self, mask: np.ndarray) -> None:
        """Forget the worlds where ``mask`` is False; later steps get only the others."""
        m = np.asarray(mask, dtype=bool)
        mem = self.memory
        if mem is None:
            return
        if self.replanner is not None:
            self.replanner.keep(m)
        n_old = m.shape[0]
        parts = {f.name: getattr(mem, f.name) for f in dataclasses.fields(mem)}
        self.memory = type(mem)(**{
            name: value[m].copy() if isinstance(value, np.ndarray) and value.shape[:1] == (n_old,)
            else value for name, value in parts.items()})

    def _perceive(self, obstacles: np.ndarray) -> np.ndarray:
        return obstacles

    def step(self, pose, target, obstacles, valid, dt,
             ranges: 'navigator.RangeScan | None' = None) -> MethodOutput:
        from ellipse_nav.core import navigator
        if self.memory is None or self.memory.direction.shape[0] != pose.shape[0]:
            self.reset(pose.shape[0])
        perceived = self._perceive(obstacles)
        guide = None
        if self.replanner is not None:
            target = self.replanner.sub_targets(pose, target, perceived, valid, dt)
            guide = self.replanner.guides(pose, target)
        out = navigator.navigation_step(pose, target, perceived, valid, self.gains,
                                        self.memory, dt=dt, ranges=ranges, guide=guide)
        self.last = out
        return MethodOutput(v=out.v, w=out.w, mode=out.mode, active=out.active,
                            v1=out.v1, v2=out.v2, direction=out.direction)


class CircularMethod(EllipticMethod):
    """The same architecture with every obstacle replaced by its bounding circle.

    This is the earlier circular limit-cycle work the paper improves on.
    """

    name = 'circular'

    def _perceive(self, obstacles: np.ndarray) -> np.ndarray:
        # walls (longer than merge_max_axis) stay walls: a room-sized circle
        # would swallow the arena
        wall = obstacles[..., 2:3] > self.gains.merge_max_axis
        return np.where(wall, obstacles, _ellipse.bounding_circle(obstacles))


@dataclass
class Trace:
    """Per-step recording (``record=True``), T steps (row 0 = initial state).

    Attributes
    ----------
    t : numpy.ndarray, shape (T,)
        Time [s].
    pose : numpy.ndarray, shape (T, W, 3)
    v, w : numpy.ndarray, shape (T, W)
        Commands applied after the pose of the same row (NaN once ended and in the last row).
    mode, active, direction : numpy.ndarray of int, shape (T, W)
        -1 once the world has ended (mode) / no data.
    v1, v2 : numpy.ndarray, shape (T, W)
    obstacles : numpy.ndarray, shape (T, W, N, 5) or None
        True obstacles per step (only recorded when some obstacle moves).
    running : numpy.ndarray of bool, shape (T, W)
        The world was still running at that row.
    perceived : numpy.ndarray, shape (T, W, M, 5) or None
        What the method was given, NaN rows where not valid (IR mode only).
    """

    t: np.ndarray
    pose: np.ndarray
    v: np.ndarray
    w: np.ndarray
    mode: np.ndarray
    active: np.ndarray
    direction: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    obstacles: np.ndarray | None
    running: np.ndarray
    perceived: np.ndarray | None = None

    def path(self, i: int) -> np.ndarray:
        """Poses of world ``i`` while it was running (and its final pose), shape (T_i, 3)."""
        rows = np.flatnonzero(self.running[:, i])
        last = min(rows[-1] + 1, len(self.t) - 1) if rows.size else 0
        return self.pose[:last + 1, i]


@dataclass
class SimResult:
    """Outcome and metrics of every world (arrays of shape (W,)).

    Attributes
    ----------
    names : list of str
    method : str
    outcome_code : numpy.ndarray of int
        Index into :data:`OUTCOMES`.
    time : numpy.ndarray
        Time of the outcome [s].
    path_length : numpy.ndarray
        [m]
    min_clearance : numpy.ndarray
        Minimum over steps of (true distance to the nearest obstacle - R_R) [m];
        +inf in a world without obstacles.
    curvature_integral : numpy.ndarray
        Integral of squared curvature along the path, sum of w^2 / max(|v|, 0.01) dt [1/m].
    angular_acceleration_integral : numpy.ndarray
        Integral of squared angular acceleration, sum of (dw/dt)^2 dt [rad^2/s^3].
    compute_time : numpy.ndarray
        Mean method time per control step, amortised per world [s].
    steps : numpy.ndarray of int
        Control steps taken.
    final_pose : numpy.ndarray, shape (W, 3)
    trace : Trace or None
    paths : list of numpy.ndarray or None
        With ``path_every > 0``: per world, shape (T_i, 3), float32 rows
        ``(x, y, mode)`` [m, m, mode code] every ``path_every`` control steps
        while it ran, then its final pose with mode -1.
    """

    names: list
    method: str
    outcome_code: np.ndarray
    time: np.ndarray
    path_length: np.ndarray
    min_clearance: np.ndarray
    curvature_integral: np.ndarray
    angular_acceleration_integral: np.ndarray
    compute_time: np.ndarray
    steps: np.ndarray
    final_pose: np.ndarray
    trace: Trace | None = None
    perception: str = 'ellipse'
    paths: list | None = None

    @property
    def outcome(self) -> list:
        """Outcome names, one per world."""
        return [OUTCOMES[c] for c in self.outcome_code]

    def counts(self) -> dict:
        """Number of worlds per outcome (all outcomes present, zeros included)."""
        return {name: int(np.sum(self.outcome_code == i)) for i, name in enumerate(OUTCOMES)}

    def metrics(self, i: int) -> dict:
        """JSON-ready metrics of world ``i``."""
        def num(x):
            x = float(x)
            return x if np.isfinite(x) else None
        return {
            'world': self.names[i], 'method': self.method, 'perception': self.perception,
            'outcome': OUTCOMES[self.outcome_code[i]], 'time': num(self.time[i]),
            'path_length': num(self.path_length[i]), 'min_clearance': num(self.min_clearance[i]),
            'curvature_integral': num(self.curvature_integral[i]),
            'angular_acceleration_integral': num(self.angular_acceleration_integral[i]),
            'compute_time_per_step': num(self.compute_time[i]), 'steps': int(self.steps[i]),
        }


class _Ground:
    """Where each world has been, as landmarks at least ``roam`` apart (the stuck rule).

    Every position passed to :meth:`visit` lies within ``roam`` of a
    landmark: one at ``roam`` or more from all of them is new ground and
    becomes a landmark itself.

    Parameters
    ----------
    start_xy : numpy.ndarray, shape (W, 2)
        Start positions [m], the first landmarks.
    roam : float
        [m], > 0; ``inf``: nothing is new ground.
    """

    def __init__(self, start_xy: np.ndarray, roam: float) -> None:
        self.roam = float(roam)
        self.marks = np.array(start_xy, dtype=float).reshape(-1, 1, 2)   # NaN rows: unused
        self.count = np.ones(self.marks.shape[0], dtype=int)

    def visit(self, idx: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Where positions ``p`` (n, 2) [m] of worlds ``idx`` (n,) are new ground, shape (n,)."""
        if not np.isfinite(self.roam):
            return np.zeros(idx.size, dtype=bool)
        m = self.marks[idx]
        near = np.hypot(m[..., 0] - p[:, None, 0], m[..., 1] - p[:, None, 1]) < self.roam
        new = ~near.any(axis=1)                          # NaN padding compares False
        if new.any():
            rows = idx[new]
            if self.count[rows].max() >= self.marks.shape[1]:
                self.marks = np.concatenate([self.marks, np.full_like(self.marks, np.nan)], 1)
            self.marks[rows, self.count[rows]] = p[new]
            self.count[rows] += 1
        return new


def _half_extents(obstacles: np.ndarray) -> np.ndarray:
    """Axis-aligned half extents of ellipses, shape (..., 2)."""
    a, b, om = obstacles[..., 2], obstacles[..., 3], obstacles[..., 4]
    c, s = np.cos(om), np.sin(om)
    return np.stack([np.hypot(a * c, b * s), np.hypot(a * s, b * c)], -1)


def _advance_obstacles(obstacles, velocities, arena, dt):
    """Move obstacles by ``velocities * dt`` and bounce them off the arena walls (in place)."""
    obstacles[..., :2] += velocities * dt
    half = _half_extents(obstacles)
    lo = arena[:, None, [0, 2]] + half
    hi = arena[:, None, [1, 3]] - half
    moving = velocities != 0.0
    below = moving & (obstacles[..., :2] < lo) & (velocities < 0)
    above = moving & (obstacles[..., :2] > hi) & (velocities > 0)
    flip = below | above
    velocities[flip] *= -1.0
    obstacles[..., :2] = np.where(below, 2 * lo - obstacles[..., :2],
                                  np.where(above, 2 * hi - obstacles[..., :2], obstacles[..., :2]))


def obstacles_at(stacked: StackedWorlds, t: float, dt: float = 0.02) -> np.ndarray:
    """True obstacles of stacked worlds at time ``t`` (same stepping as :func:`simulate`).

    Returns
    -------
    numpy.ndarray, shape (W, N, 5)
    """
    obs = stacked.obstacles.copy()
    vel = stacked.velocities.copy()
    for _ in range(int(round(t / dt))):
        _advance_obstacles(obs, vel, stacked.arena, dt)
    return obs


class _WorldNoise:
    """One noise stream per world, keyed by (seed, world name).

    A world's draws do not depend on which other worlds share the batch, so a
    world replayed alone (``benchmark run WORLD.yaml``) perceives exactly the
    noise it perceived in the survey. Draws come in blocks of ``BLOCK`` steps
    so that W generators cost W calls every ``BLOCK`` steps, not every step.
    """

    BLOCK = 32

    def __init__(self, names, counts, n_max, seed, width=5, stream=()):
        base = np.random.SeedSequence(seed).entropy if seed is None else int(seed)
        self._gens = [np.random.default_rng([base, zlib.crc32(str(n).encode()), *stream])
                      for n in names]
        self._counts = np.asarray(counts, dtype=int)
        self._width = width
        self._buf = np.zeros((len(names), self.BLOCK, n_max, width), dtype=np.float32)
        self._filled = np.full(len(names), -1)       # block index held by each world

    def draw(self, k: int, live: np.ndarray) -> np.ndarray:
        """Standard normal draws ``k`` for worlds ``live``, shape (L, n_max, width)."""
        block = k // self.BLOCK
        for i in live[self._filled[live] != block]:
            n = self._counts[i]
            self._buf[i, :, :n] = self._gens[i].standard_normal((self.BLOCK, n, self._width),
                                                                dtype=np.float32)
            self._filled[i] = block
        return self._buf[live, k % self.BLOCK]


def _noisy(obstacles, valid, sigma_pos, sigma_omega, normal):
    """Perceived ellipses: true + zero-mean Gaussian noise, kept valid (A >= B > 0).

    ``normal`` holds standard normal draws of the same shape as ``obstacles``.
    """
    if sigma_pos == 0 and sigma_omega == 0:
        return obstacles.copy()
    out = normal.astype(float)
    out *= np.array([sigma_pos, sigma_pos, sigma_pos, sigma_pos, sigma_omega])
    out += obstacles
    np.maximum(out[..., 2:4], 1e-3, out=out[..., 2:4])
    swap = out[..., 3] > out[..., 2]
    if swap.any():
        a = out[..., 2][swap]
        out[..., 2][swap] = out[..., 3][swap]
        out[..., 3][swap] = a
        out[..., 4][swap] = wrap_angle(out[..., 4][swap] + np.pi / 2)
    if not valid.all():
        out[~valid] = obstacles[~valid]
    return out


def nearest_distance(obstacles: np.ndarray, valid: np.ndarray, points: np.ndarray,
                     candidates: int = 4) -> np.ndarray:
    """Signed distance from each world's point to its nearest valid obstacle (Eberly).

    Exact, but only the ``candidates`` obstacles with the smallest lower
    bound ``|p - c| - A`` get the Eberly distance; a world whose next lower
    bound could still beat them is recomputed over all its obstacles. Uses
    ``|p - c| - A <= d <= |p - c| - B``.

    Parameters
    ----------
    obstacles : numpy.ndarray, shape (W, N, 5)
    valid : numpy.ndarray of bool, shape (W, N)
    points : numpy.ndarray, shape (W, 2)
    candidates : int

    Returns
    -------
    numpy.ndarray, shape (W,)
        [m], ``+inf`` for a world without valid obstacles.
    """
    n_w, n = valid.shape
    if n == 0:
        return np.full(n_w, np.inf)
    if n <= candidates:
        d = _ellipse.distance_only(obstacles, points[:, None, :])
        return np.where(valid, d, np.inf).min(axis=1)
    r = norm2(obstacles[..., 0] - points[:, None, 0], obstacles[..., 1] - points[:, None, 1])
    lower = np.where(valid, r - obstacles[..., 2], np.inf)
    order = np.argpartition(lower, candidates, axis=1)
    pick = order[:, :candidates]
    sub = np.take_along_axis(obstacles, pick[..., None], axis=1)
    ok = np.take_along_axis(valid, pick, axis=1)
    d = np.where(ok, _ellipse.distance_only(sub, points[:, None, :]), np.inf).min(axis=1)
    next_lower = np.take_along_axis(lower, order[:, candidates:candidates + 1], axis=1)[:, 0]
    redo = np.flatnonzero(next_lower < d)
    if redo.size:
        full = _ellipse.distance_only(obstacles[redo], points[redo, None, :])
        d[redo] = np.where(valid[redo], full, np.inf).min(axis=1)
    return d


class _IRPerception:
    """IR perception for W worlds: scans, one tracker per world, padded fits.

    With ``arena`` (W, 4) the sensors see the arena's sides too, and the
    points that ``walls`` (W, K, 5) explain (``tracking.unexplained``) do
    not reach the tracker, as in ``ellipse_estimator``. Every scan's rays
    also go to the tracker as free space (``ObstacleTracker.update(free=...)``).
    """

    def __init__(self, names, *, period, noise, max_tracks, seed, tracker_options,
                 arena=None, walls=None):
        from ellipse_nav.core.tracking import ObstacleTracker
        n_worlds = len(names)
        self.trackers = [ObstacleTracker(**tracker_options) for _ in range(n_worlds)]
        self.arena, self.walls = arena, walls
        self.period = period
        self.noise = noise
        self.max_tracks = max_tracks
        # one stream per world, as for the ellipse noise (its own: stream 1), so a world
        # scans with the same noise alone as in any batch
        self.world_noise = _WorldNoise(names, np.full(n_worlds, _ir.N_SENSORS), _ir.N_SENSORS,
                                       seed, width=1, stream=(1,))
        self.all_worlds = np.arange(n_worlds)
        self.scans = 0
        self.next_time = 0.0
        self.obstacles = np.tile(PAD_ELLIPSE, (n_worlds, max_tracks, 1))
        self.valid = np.zeros((n_worlds, max_tracks), dtype=bool)
        self.ranges = np.full((n_worlds, _ir.N_SENSORS), np.inf)   # latest scan, for R11

    def __call__(self, t, pose, true_obstacles, true_valid, running):
        if t + 1e-9 < self.next_time:
            return self.obstacles, self.valid
        self.next_time = t + self.period
        from ellipse_nav.core.tracking import unexplained
        normal = self.world_noise.draw(self.scans, self.all_worlds)[..., 0].astype(float)
        self.scans += 1
        sc = _ir.scan(pose, true_obstacles, true_valid, noise=self.noise, normal=normal,
                      box=self.arena)
        self.ranges = sc.ranges
        pts = _ir.range_points(sc.sensor_xy, sc.sensor_heading, sc.ranges)
        for i in np.flatnonzero(running):
            ok = np.isfinite(pts[i, :, 0])
            if self.walls is not None and ok.any():
                ok[ok] = unexplained(pts[i][ok], self.walls[i])
            free = (sc.sensor_xy[i], sc.sensor_heading[i], sc.ranges[i])
            _ids, ell = self.trackers[i].update(t, pts[i][ok], sc.sensor_xy[i][ok], free)
            m = min(len(ell), self.max_tracks)
            self.obstacles[i] = PAD_ELLIPSE
            self.valid[i] = False
            if m:
                order = np.argsort(np.hypot(ell[:, 0] - pose[i, 0], ell[:, 1] - pose[i, 1]))[:m]
                self.obstacles[i, :m] = ell[order]
                self.valid[i, :m] = True
        return self.obstacles, self.valid


def check_settings(*, dt: float, t_max: float, perception: str, noise: tuple[float, float],
                   stuck_time: float, stuck_roam: float, stuck_progress: float = 0.02,
                   path_every: int = 0) -> None:
    """Refuse the settings :func:`simulate` cannot run with, before anything runs.

    Parameters
    ----------
    dt, t_max : float
        Control period and time limit [s], finite and > 0.
    perception : str
        ``'ellipse'`` or ``'ir'``.
    noise : (float, float)
        Ellipse-perception sigmas [m], [rad]: finite, >= 0.
    stuck_time, stuck_progress, stuck_roam : float
        The stuck rule [s], [m], [m]: ``stuck_time > 0``, ``stuck_progress >= 0``,
        ``stuck_roam > 0`` (``inf`` allowed).
    path_every : int
        >= 0.

    Raises
    ------
    SimulationError
        Naming the first bad setting and its value.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise SimulationError(f'dt must be > 0, got {dt}')
    if not (np.isfinite(t_max) and t_max > 0):
        raise SimulationError(f't_max must be > 0, got {t_max}')
    if perception not in ('ellipse', 'ir'):
        raise SimulationError(f"perception must be 'ellipse' or 'ir', got {perception!r}")
    sigma_pos, sigma_om = (float(x) for x in noise)
    if sigma_pos < 0 or sigma_om < 0 or not np.isfinite(sigma_pos + sigma_om):
        raise SimulationError(f'noise must be two finite values >= 0, got {noise}')
    if not (isinstance(path_every, (int, np.integer)) and not isinstance(path_every, bool)
            and path_every >= 0):
        raise SimulationError(f'path_every must be an integer >= 0, got {path_every!r}')
    if not (stuck_time > 0 and stuck_progress >= 0 and stuck_roam > 0):
        raise SimulationError(f'stuck_time and stuck_roam must be > 0 and stuck_progress >= 0, '
                              f'got {stuck_time}, {stuck_roam}, {stuck_progress}')


def simulate(worlds: Sequence[World] | StackedWorlds, method: Method, *, dt: float = 0.02,
             t_max: float = 200.0, perception: str = 'ellipse',
             noise: tuple[float, float] = (0.01, 0.05), seed: int | None = 0,
             record: bool = False, stuck_time: float = STUCK_TIME, stuck_progress: float = 0.02,
             stuck_roam: float = STUCK_ROAM,
             ir_noise: float = 0.05, ir_period: float = 0.1, max_tracks: int = 16,
             tracker_options: dict | None = None,
             progress: Callable[[float, int, int], None] | None = None,
             progress_every: float = 5.0, compact_below: float = 0.5,
             walls: bool = True, path_every: int = 0,
             on_end: Callable[[np.ndarray, SimResult], None] | None = None) -> SimResult:
    """Run ``method`` in every world until each has an outcome.

    Parameters
    ----------
    worlds : sequence of World, or StackedWorlds
        W worlds (padded with :func:`~ellipse_nav.core.world.stack_worlds`).
    method : Method
        Reset to W worlds here.
    dt : float
        Control period [s], > 0.
    t_max : float
        Time limit [s]; worlds still running then end with ``timeout``.
    perception : {'ellipse', 'ir'}
        ``'ellipse'``: the true ellipses with per-step Gaussian noise;
        ``'ir'``: simulated IR scans fitted by a tracker per world.
    walls : bool
        Every method also perceives the arena's four sides as flat wall
        ellipses (``navigator.arena_walls``), exactly, as a robot knows its
        room from a static map; they come after the obstacles. In the IR
        mode the sensors also see the sides (a room's walls reflect), and
        the tracker gets only the points the wall ellipses do not explain
        (within ``tracking.KNOWN_DISTANCE``), as ``ellipse_estimator`` does.
    noise : (float, float)
        Standard deviations of the ellipse-perception noise: position and
        semi-axes [m], omega [rad]. ``(0, 0)`` for perfect perception.
    seed : int or None
        Seed of the noise. Ellipse-perception noise is drawn per world from
        (seed, world name), so a world gets the same noise alone as in any
        batch; the IR mode's noise is shared by the batch.
    record : bool
        Keep the per-step :class:`Trace` (memory grows as T x W).
    path_every : int
        > 0: keep every world's path, one ``(x, y, mode)`` row every this
        many control steps, in ``SimResult.paths`` (about 20 bytes a row
        while the batch runs, 12 in the result); 0: none.
    stuck_time : float
        [s] A world that has made no progress for this long ends ``stuck``.
        Progress is coming ``stuck_progress`` closer to the target than ever
        before, or reaching new ground: a point at least ``stuck_roam`` from
        every landmark of the run (its start, then each new-ground point).
        A detour away from the target (as R12 plans) counts while it leads
        somewhere new; circling over ground already covered does not.
    stuck_progress : float
        [m], >= 0.
    stuck_roam : float
        [m], > 0 (``inf``: only the distance to the target counts).
    ir_noise : float
        Relative reading noise of the IR mode (see :func:`ir.scan`).
    ir_period : float
        [s] IR scan and tracker period in the IR mode.
    max_tracks : int
        Tracks passed to the method per world in the IR mode (nearest first).
    tracker_options : dict, optional
        Keyword arguments of :class:`~ellipse_nav.core.tracking.ObstacleTracker`.
    progress : callable(t, n_running, n_worlds), optional
        Called about every ``progress_every`` simulated seconds and at the end.
    progress_every : float
        [s] of simulated time.
    on_end : callable(idx, SimResult), optional
        Called about every ``progress_every`` simulated seconds with the
        worlds that have ended since the last call, and at the end with the
        rest: ``idx`` (int array) are their places in ``worlds``, the
        SimResult holds their final metrics and paths alone (no trace), the
        same values as the returned one. Every world is passed exactly once,
        so a caller can keep each result as soon as its world ends.
    compact_below : float
        When the method has a ``keep(mask)`` method (the benchmark's four
        methods do) and the fraction of still-running worlds in the
        batch falls to this, the batch is compacted: the method forgets the
        ended worlds and is stepped only for the running ones.

    Returns
    -------
    SimResult

    Raises
    ------
    SimulationError
        On a bad ``dt``, ``t_max``, ``perception``, ``noise``, stuck setting or
        ``path_every``.
    """
    check_settings(dt=dt, t_max=t_max, perception=perception, noise=noise,
                   stuck_time=stuck_time, stuck_progress=stuck_progress, stuck_roam=stuck_roam,
                   path_every=path_every)
    sw = worlds if isinstance(worlds, StackedWorlds) else stack_worlds(list(worlds))
    ir = None
    if perception == 'ir':
        ir = dict(period=ir_period, noise=ir_noise, max_tracks=max_tracks,
                  tracker_options=tracker_options or {})
    run = _Run(sw, method, t_max=t_max, noise=noise, seed=seed, stuck_time=stuck_time,
               stuck_progress=stuck_progress, stuck_roam=stuck_roam, walls=walls, ir=ir,
               record=record, path_every=path_every, on_end=on_end)
    running = run.check(0.0, np.ones(sw.n_worlds, dtype=bool))
    next_progress = progress_every
    t = 0.0
    for k in range(int(np.ceil(t_max / dt - 1e-9))):
        if not running.any():
            break
        running = run.step(k, dt, running, compact_below)
        t = (k + 1) * dt
        if t >= next_progress:
            if progress is not None:
                progress(t, int(running.sum()), sw.n_worlds)
            run.pass_ended(np.flatnonzero(~running & ~run.passed))
            next_progress += progress_every
    if progress is not None:
        progress(t, 0, sw.n_worlds)
    return run.finish(t, running)


class _Run:
    """The state of one :func:`simulate` call: poses, outcomes and metrics of W worlds.

    The keyword arguments are :func:`simulate`'s; ``ir`` holds the keyword
    arguments of :class:`_IRPerception` but for its arena, walls and RNG
    (None: ellipse perception, with per-world Gaussian noise).
    """

    def __init__(self, sw: StackedWorlds, method: Method, *, t_max: float,
                 noise: tuple[float, float], seed: int | None, stuck_time: float,
                 stuck_progress: float, stuck_roam: float, walls: bool, ir: dict[str, Any] | None,
                 record: bool, path_every: int,
                 on_end: Callable[[np.ndarray, SimResult], None] | None) -> None:
        n_w = sw.n_worlds
        self.sw, self.method, self.n_w, self.on_end = sw, method, n_w, on_end
        self.t_max, self.stuck_time, self.stuck_progress = t_max, stuck_time, stuck_progress
        self.sigma_pos, self.sigma_om = (float(x) for x in noise)
        self.world_noise = _WorldNoise(sw.names, sw.valid.sum(axis=1), sw.obstacles.shape[1],
                                       seed)
        self.obstacles = sw.obstacles.copy()
        self.velocities = sw.velocities.copy()
        self.any_moving = bool(np.any(self.velocities != 0.0))
        self.pose = sw.robot.copy()
        self.pose[:, 2] = wrap_angle(self.pose[:, 2])
        method.reset(n_w)
        self.wall_rows = None
        if walls:
            from ellipse_nav.core.navigator import arena_walls
            self.wall_rows = arena_walls(sw.arena)
        self.ir = None
        if ir is not None:
            self.ir = _IRPerception(sw.names, seed=seed,
                                    arena=sw.arena if walls else None, walls=self.wall_rows,
                                    **ir)
        self.outcome = np.full(n_w, RUNNING)
        self.t_end = np.full(n_w, np.nan)
        self.path_length = np.zeros(n_w)
        self.min_clear = np.full(n_w, np.inf)
        self.curv = np.zeros(n_w)
        self.ang_acc = np.zeros(n_w)
        self.compute = np.zeros(n_w)
        self.steps = np.zeros(n_w, dtype=int)
        self.w_prev = np.full(n_w, np.nan)
        self.best_dist = np.hypot(*(self.pose[:, :2] - sw.target).T)
        self.best_time = np.zeros(n_w)
        self.ground = _Ground(self.pose[:, :2], stuck_roam)
        self.rec = _Recorder(n_w, self.any_moving, ir is not None) if record else None
        self.path_every = path_every
        self.paths = _PathLog() if path_every else None
        self.passed = np.zeros(n_w, dtype=bool)   # worlds already handed to on_end
        self.live = np.arange(n_w)   # the worlds the method is stepped for (compacted)
        self.can_keep = callable(getattr(method, 'keep', None))
        self.range_scan = None       # navigator.RangeScan, for a method that uses the ranges
        if self.ir is not None and getattr(method, 'uses_ranges', False):
            from ellipse_nav.core.navigator import RangeScan
            self.range_scan = RangeScan

    def check(self, t: float, running: np.ndarray) -> np.ndarray:
        """Outcome checks at time ``t`` [s] for the running worlds; the new running mask (W,)."""
        idx = np.flatnonzero(running)
        if idx.size == 0:
            return running
        sw = self.sw
        p = self.pose[idx, :2]
        d = nearest_distance(self.obstacles[idx], sw.valid[idx], p)
        clear = d - sw.robot_radius[idx]
        self.min_clear[idx] = np.minimum(self.min_clear[idx], clear)
        dist = np.hypot(p[:, 0] - sw.target[idx, 0], p[:, 1] - sw.target[idx, 1])
        improved = dist < self.best_dist[idx] - self.stuck_progress
        self.best_dist[idx] = np.where(improved, dist, self.best_dist[idx])
        moved = improved | self.ground.visit(idx, p)
        self.best_time[idx] = np.where(moved, t, self.best_time[idx])
        r, arena = sw.robot_radius[idx], sw.arena   # the disc leaves when it crosses a side
        out_arena = ((p[:, 0] - r < arena[idx, 0]) | (p[:, 0] + r > arena[idx, 1])
                     | (p[:, 1] - r < arena[idx, 2]) | (p[:, 1] + r > arena[idx, 3]))
        code = np.full(idx.size, RUNNING)
        code = np.where((code == RUNNING) & (t >= self.t_max - 1e-9), TIMEOUT, code)
        code = np.where(t - self.best_time[idx] >= self.stuck_time, STUCK, code)
        code = np.where(dist <= sw.target_radius[idx], REACHED, code)
        code = np.where(out_arena, LEFT_ARENA, code)
        code = np.where(clear < 0.0, COLLISION, code)
        ended = code != RUNNING
        self.outcome[idx[ended]] = code[ended]
        self.t_end[idx[ended]] = t
        new_running = running.copy()
        new_running[idx[ended]] = False
        return new_running

    def perceive(self, k: int, t: float, running: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """What the live worlds perceive at step ``k`` (time ``t`` [s]).

        Returns
        -------
        (perceived, pvalid, extra) : tuple
            Ellipses (L, M, 5), their mask (L, M) and the extra keyword
            arguments of ``method.step`` (the IR ranges, for a method that
            uses them).
        """
        live = self.live
        if self.ir is None:
            pvalid = self.sw.valid[live]
            perceived = _noisy(self.obstacles[live], pvalid, self.sigma_pos, self.sigma_om,
                               self.world_noise.draw(k, live))
        else:
            perceived, pvalid = self.ir(t, self.pose, self.obstacles, self.sw.valid, running)
            perceived, pvalid = perceived[live], pvalid[live]
        if self.wall_rows is not None:
            walls = self.wall_rows[live]
            perceived = np.concatenate([perceived, walls], axis=1)
            pvalid = np.concatenate([pvalid, np.ones(walls.shape[:2], bool)], axis=1)
        extra = {}
        if self.range_scan is not None:
            extra['ranges'] = self.range_scan(self.ir.ranges[live], _ir.SENSOR_HEADINGS,
                                                  _ir.MOUNT_RADIUS)
        return perceived, pvalid, extra

    def step(self, k: int, dt: float, running: np.ndarray, compact_below: float) -> np.ndarray:
        """Control step ``k``: perceive, command, move; the new running mask (W,)."""
        t = k * dt
        if self.can_keep and running[self.live].sum() <= compact_below * self.live.size:
            keep = running[self.live]
            self.method.keep(keep)
            self.live = self.live[keep]
        live = self.live
        perceived, pvalid, extra = self.perceive(k, t, running)
        tic = _time.perf_counter()
        out = self.method.step(self.pose[live], self.sw.target[live], perceived, pvalid, dt,
                               **extra)
        elapsed = _time.perf_counter() - tic
        v, w = np.zeros(self.n_w), np.zeros(self.n_w)
        v[live] = np.nan_to_num(np.asarray(out.v, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
        w[live] = np.nan_to_num(np.asarray(out.w, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
        v = np.where(running, v, 0.0)
        w = np.where(running, w, 0.0)
        self.compute[running] += elapsed / live.size
        if self.rec is not None:
            full_perceived = np.full((self.n_w,) + perceived.shape[1:], np.nan)
            full_perceived[live] = np.where(pvalid[..., None], perceived, np.nan)
            self.rec.add(t, self.pose, v, w, _expand(out, live, self.n_w), running,
                         self.obstacles, full_perceived)
        if self.paths is not None and k % self.path_every == 0:
            self.paths.add(live, running[live], self.pose[live], out.mode)
        self._move(v, w, dt, running)
        return self.check((k + 1) * dt, running)

    def _move(self, v: np.ndarray, w: np.ndarray, dt: float, running: np.ndarray) -> None:
        """Move the running robots by ``(v, w)`` (W,) for ``dt`` [s]; sum up their metrics."""
        new_pose = _kin.integrate(self.pose, v, w, dt)
        ds = np.hypot(new_pose[:, 0] - self.pose[:, 0], new_pose[:, 1] - self.pose[:, 1])
        self.path_length += np.where(running, ds, 0.0)
        self.curv += np.where(running, w * w / np.maximum(np.abs(v), _V_FLOOR) * dt, 0.0)
        dw = np.where(np.isnan(self.w_prev), 0.0, w - self.w_prev)
        self.ang_acc += np.where(running, dw * dw / dt, 0.0)
        self.w_prev = np.where(running, w, self.w_prev)
        self.steps += running
        self.pose = np.where(running[:, None], new_pose, self.pose)
        if self.any_moving:
            _advance_obstacles(self.obstacles, self.velocities, self.sw.arena, dt)

    def ended_result(self, idx: np.ndarray, trace: Trace | None = None) -> SimResult:
        """The SimResult of the ended worlds ``idx`` (their metrics are final)."""
        steps = self.steps[idx]
        return SimResult(names=[self.sw.names[i] for i in idx],
                         method=getattr(self.method, 'name', type(self.method).__name__),
                         outcome_code=self.outcome[idx], time=self.t_end[idx],
                         path_length=self.path_length[idx], min_clearance=self.min_clear[idx],
                         curvature_integral=self.curv[idx],
                         angular_acceleration_integral=self.ang_acc[idx],
                         compute_time=np.where(steps > 0,
                                               self.compute[idx] / np.maximum(steps, 1), 0.0),
                         steps=steps, final_pose=self.pose[idx], trace=trace,
                         perception='ellipse' if self.ir is None else 'ir',
                         paths=self.paths.take(idx, self.pose[idx])
                         if self.paths is not None else None)

    def pass_ended(self, idx: np.ndarray) -> None:
        """Hand the ended worlds ``idx`` to ``on_end`` (each world once)."""
        if self.on_end is not None and idx.size:
            self.passed[idx] = True
            self.on_end(idx, self.ended_result(idx))

    def finish(self, t: float, running: np.ndarray) -> SimResult:
        """End the worlds still running at ``t`` [s] as timeouts; the whole SimResult."""
        if running.any():  # only when t_max is not a multiple of dt
            self.outcome[running] = TIMEOUT
            self.t_end[running] = t
        if self.rec is not None:
            self.rec.add(t, self.pose, np.full(self.n_w, np.nan), np.full(self.n_w, np.nan),
                         None, running, self.obstacles, self.rec.last_perceived)
        self.pass_ended(np.flatnonzero(~self.passed))
        return self.ended_result(np.arange(self.n_w),
                                 self.rec.finish() if self.rec is not None else None)


def _expand(out: MethodOutput, live: np.ndarray, n_w: int) -> MethodOutput:
    """A live-batch MethodOutput spread back to all W worlds (-1 / NaN / 0 elsewhere)."""
    if live.size == n_w:
        return out

    def spread(x, fill, dtype):
        full = np.full(n_w, fill, dtype=dtype)
        if x is not None:
            full[live] = np.asarray(x)
        return full
    return MethodOutput(v=spread(out.v, np.nan, float), w=spread(out.w, np.nan, float),
                        mode=spread(out.mode, -1, int), active=spread(out.active, -1, int),
                        v1=spread(out.v1, np.nan, float), v2=spread(out.v2, np.nan, float),
                        direction=spread(out.direction, 0, int))


class _PathLog:
    """Rows ``(x, y, mode)`` of the running worlds, kept as blocks until :meth:`finish`.

    Blocks are added in step order, so a stable sort by world keeps each
    world's rows in step order.
    """

    def __init__(self) -> None:
        self.world, self.rows = [], []

    def add(self, idx: np.ndarray, keep: np.ndarray, pose: np.ndarray,
            mode: np.ndarray) -> None:
        """Log the rows of one step (after those of every earlier step).

        Parameters
        ----------
        idx : numpy.ndarray of int, shape (n,)
            World index of each row.
        keep : numpy.ndarray of bool, shape (n,)
            The rows to log (the worlds still running).
        pose : numpy.ndarray, shape (n, 3)
            ``(x, y, theta)`` [m, m, rad].
        mode : numpy.ndarray of int, shape (n,)
            Controller mode code.
        """
        keep = np.asarray(keep, bool)
        block = np.empty((int(keep.sum()), 3), np.float32)
        block[:, :2] = pose[keep, :2]
        block[:, 2] = np.asarray(mode)[keep]
        self.world.append(np.asarray(idx)[keep])
        self.rows.append(block)

    def take(self, idx: np.ndarray, final_pose: np.ndarray) -> list:
        """The paths of the ended worlds ``idx``: their rows, then the final pose with mode -1.

        Parameters
        ----------
        idx : numpy.ndarray of int, shape (n,)
            Worlds that log no more rows, in increasing order.
        final_pose : numpy.ndarray, shape (n, 3)
            Their final ``(x, y, theta)`` [m, m, rad].

        Returns
        -------
        list of numpy.ndarray
            Per world of ``idx``, float32 rows ``(x, y, mode)``, shape (T_i, 3).
        """
        if len(self.world) > 1:                   # one block from now on: each take scans it once
            self.world, self.rows = [np.concatenate(self.world)], [np.concatenate(self.rows)]
        world = self.world[0] if self.world else np.zeros(0, int)
        rows = self.rows[0] if self.rows else np.zeros((0, 3), np.float32)
        mine = np.flatnonzero(np.isin(world, idx))
        mine = mine[np.argsort(world[mine], kind='stable')]
        bounds = np.searchsorted(world[mine], np.append(idx, np.iinfo(np.int64).max))
        last = np.empty((len(idx), 1, 3), np.float32)
        last[:, 0, :2] = final_pose[:, :2]
        last[:, 0, 2] = -1
        return [np.concatenate([rows[mine[a:b]], end]) for a, b, end in
                zip(bounds[:-1], bounds[1:], last)]


class _Recorder:
    def __init__(self, n_w, any_moving, keep_perceived):
        self.n_w = n_w
        self.any_moving = any_moving
        self.keep_perceived = keep_perceived
        self.last_perceived = None
        self.rows = {k: [] for k in ('t', 'pose', 'v', 'w', 'mode', 'active', 'direction',
                                     'v1', 'v2', 'running', 'obstacles', 'perceived')}

    def add(self, t, pose, v, w, out, running, obstacles, perceived):
        r = self.rows
        nan = np.full(self.n_w, np.nan)
        none = np.full(self.n_w, -1)
        r['t'].append(t)
        r['pose'].append(pose.copy())
        r['v'].append(np.where(running, v, np.nan))
        r['w'].append(np.where(running, w, np.nan))
        if out is None:
            r['mode'].append(none)
            r['active'].append(none)
            r['direction'].append(np.zeros(self.n_w, int))
            r['v1'].append(nan)
            r['v2'].append(nan)
        else:
            r['mode'].append(np.where(running, np.asarray(out.mode, dtype=int), -1))
            r['active'].append(np.where(running, np.asarray(out.active, dtype=int), -1))
            d = out.direction if out.direction is not None else np.zeros(self.n_w, int)
            r['direction'].append(np.where(running, np.asarray(d, dtype=int), 0))
            r['v1'].append(np.where(running, np.asarray(out.v1, dtype=float), np.nan))
            r['v2'].append(np.where(running, np.asarray(out.v2, dtype=float), np.nan))
        r['running'].append(running.copy())
        if self.any_moving:
            r['obstacles'].append(obstacles.copy())
        if self.keep_perceived:
            self.last_perceived = np.array(perceived, dtype=float)
            r['perceived'].append(self.last_perceived)

    def finish(self) -> Trace:
        r = {k: np.array(v) for k, v in self.rows.items() if k not in ('obstacles', 'perceived')}
        obs = np.array(self.rows['obstacles']) if self.any_moving else None
        per = np.array(self.rows['perceived']) if self.keep_perceived else None
        return Trace(obstacles=obs, perceived=per, **r)
