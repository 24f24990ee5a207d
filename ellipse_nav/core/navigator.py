"""One control step of the method for a batch of robots.

Algorithm 1 picks the controller and the obstacle, Algorithm 2 the orbit and
its direction, then the attraction law (eqs 3-4) or the orientation law on
the limit cycle (eqs 6-12) gives ``(v, w)``, saturated to the wheels while
keeping curvature. The node ``navigation_controller`` and the simulator both
call :func:`navigation_step`, so the robot and the benchmark run the same code.

Deviations from the paper, each switchable by a :class:`NavGains` flag (all
False gives the paper's Algorithms 1-2 literally; the arena walls are given
by the caller, e.g. the simulator, as obstacles):

- R1 ``switch_direction``: direction memory per obstacle; on a switch to
  another obstacle the robot keeps its current sense of rotation round it.
- R2 ``merge_conflicts`` (conflicts.py): neighbours closer than
  ``2 (R_R + Margin)`` to the avoided obstacle are enclosed with it.
- R3 ``handover`` (selection.py): an obstacle closer than
  ``handover_distance`` is a candidate of Algorithm 1 even if unconstrained.
  (The paper's rule makes an obstacle whose ellipse of influence holds the
  robot constrained when the target is outside that ellipse; R3 adds the
  sliver between the grown ellipse and the true ``R_R + Margin``
  neighbourhood of flat obstacles, and the case of a robot and a target
  both inside it, where the segment may run through the obstacle.)
- R4 ``wall_direction``: round a wall (A > ``merge_max_axis``) the orbit
  always runs along the wall towards its middle: at a corner the robot turns
  away from it instead of following the orbit round the wall's end, out of
  the arena (failure (b)).
- R5 ``true_clearance``: the orbit's ellipse grows the semi-axes by the
  ``s`` that keeps a TRUE distance ``R_R + Margin`` from the obstacle
  (:func:`clearance_growth`); ``A + R_R + Margin`` cuts closer between the
  vertices of a flat ellipse (0.115 m nominal, 0.089 m actual for
  A = 0.4, B = 0.05), which gave grazing collisions.
- R6 ``conflict_direction`` (off by default, measured worse): on a switch
  between two obstacles with an impassable gap the previous rotation sense
  is kept.
- R7 ``slow_turns``: in avoidance ``v = v_nominal max(cos theta_e,
  slow_turn_floor)`` instead of the constant ``v_nominal`` of eq 12 (the
  Lyapunov argument for theta_e holds for any v > 0): the robot turns onto
  the orbit before it drifts across it.
- R8 ``wall_side`` (off by default, measured worse): round an obstacle
  that leaves an impassable gap to a wall, go on the side away from it.
- R9 ``guard``: a speed barrier (:func:`guard_command`): the robot closes
  on no perceived obstacle faster than ``guard_rate`` times its clearance
  above ``guard_clearance``, so it never comes closer than that.
- R10 ``escape``: a robot that R9 holds for ``escape_time`` reverses its
  orbit (:func:`escape_direction`).
- R11 ``range_guard``: R9's barrier on the raw readings of the range
  sensors too, when the caller has them (:class:`RangeScan`,
  :func:`range_guard_command`), so that an obstacle perception misplaces
  still stops the robot.
- R13 ``path_direction``: a robot that follows an R12 plan (the caller
  passes ``guide``) orbits the avoided obstacle in the sense whose field
  at the robot leads closer to the plan's way (:func:`path_direction`),
  except while R10 turns it round; R1's remembered sense and R4's wall
  sense, set before the plan, led it round the wrong side.
- R14 ``close_target`` (:func:`algorithm_1`): while the target is closer
  than ``R_R + Margin`` to an obstacle (which then keeps the robot on its
  orbit, out of reach of the target), the robot is attracted to the target
  as soon as the straight way to 0.9 ``R_T`` of it keeps R9's clearance
  plus ``selection.APPROACH_SLACK`` from such obstacles and misses the
  others' ellipses of influence; once attracted it stays so while that
  way keeps R9's clearance less 1 cm (``selection.APPROACH_KEEP``: with
  one threshold the perception noise made the mode chatter).

Measured on survey worlds 0-99 (seed 0, 97 solvable) when each rule was
added (mu = 1), reached / collision / left_arena / stuck: paper 33/65/1/1,
+R1 52/47/1/0, +R2 66/25/9/0, +R3 64/27/9/0, +R4 68/31/1/0, +R5 70/28/2/0,
+R7 73/25/2/0; R6 on 41/51/3/5, R8 on 64/29/0/7. With the final code: mu = 1
70/29/1/0, mu = 3 (default) 87/12/0/0 (one of the 12 in an unsolvable
world); R9 (default) 86/0/0/14, failures in the 3 unsolvable worlds
included (held out on worlds 100-199: 81/0/0/19 against 82/15/1/2 without
it); R10 (default) 90/0/0/10 (held out: 90/0/0/10; R10 without its hold on
the obstacle while turning round: 87/0/0/13 and 83/0/0/17). R11 acts only
with raw ranges (the IR mode): one job, IR, 65/0/0/35 against 63/13/0/24
without it.

Cost: Algorithm 1 ranks candidates by cheap lower bounds and runs Eberly on
the ``selection.N_EXACT`` best only (exactly the same choice, proven or
recomputed in full); R2 tests only the ``conflicts.N_CANDIDATES`` nearest
bounding circles per pass. With an :class:`ObstacleCache` (the node, whose
obstacles change far less often than its poses) R2's passes and R5's growth
run once per obstacle set and avoided obstacle, for the same result.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ellipse_nav.core import conflicts, control, ellipse, limit_cycle, selection
from ellipse_nav.core.control import NavGains
from ellipse_nav.core.geometry import norm2, rotate_vectors, stack_last, to_frame, wrap_angle

MODE_ATTRACTION = 0
MODE_AVOIDANCE = 1
MODE_REACHED = 2
MODE_NAMES = {MODE_ATTRACTION: 'attraction', MODE_AVOIDANCE: 'avoidance',
              MODE_REACHED: 'reached'}


@dataclass
class NavMemory:
    """What the method remembers between steps (Algorithm 2's direction memory).

    Attributes
    ----------
    direction : numpy.ndarray of int8, shape (W,)
        Direction of the orbit followed at the previous step, 0 if none.
    avoiding : numpy.ndarray of bool, shape (W,)
        Whether obstacle avoidance was active at the previous step.
    obstacle_xy : numpy.ndarray, shape (W, 2)
        Centre of the obstacle avoided at the previous step (NaN if none);
        obstacles are recognised by position, not by index, so that a
        tracker may renumber them.
    obstacle : numpy.ndarray, shape (W, 5)
        The whole ellipse avoided at the previous step (NaN rows if none),
        for R6's conflict test on a switch.
    active_xy : numpy.ndarray, shape (W, 2)
        Centre of the obstacle Algorithm 1 chose at the previous step, before
        any merging (NaN if none), for R10.
    held : numpy.ndarray, shape (W,)
        How long R9's barrier has held the robot in avoidance without a
        break [s], for R10's escape.
    locked : numpy.ndarray, shape (W,)
        Time left [s] during which R10 keeps the avoided obstacle whatever
        the distances (after a reversal, while the robot turns round).
    attracted : numpy.ndarray of bool, shape (W,)
        Whether the previous step navigated in attraction (not reached, not
        a fresh or reset memory), for R14's hysteresis.
    """

    direction: np.ndarray
    avoiding: np.ndarray
    obstacle_xy: np.ndarray
    obstacle: np.ndarray | None = None
    active_xy: np.ndarray | None = None
    held: np.ndarray | None = None
    locked: np.ndarray | None = None
    attracted: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.direction.shape[0]
        if self.obstacle is None:
            self.obstacle = np.full((n, 5), np.nan)
        if self.active_xy is None:
            self.active_xy = np.full((n, 2), np.nan)
        if self.held is None:
            self.held = np.zeros(n)
        if self.locked is None:
            self.locked = np.zeros(n)
        if self.attracted is None:
            self.attracted = np.zeros(n, dtype=bool)

    @classmethod
    def empty(cls, n_robots: int) -> 'NavMemory':
        """Return the memory of ``n_robots`` robots that have not moved yet."""
        return cls(np.zeros(n_robots, dtype=np.int8), np.zeros(n_robots, dtype=bool),
                   np.full((n_robots, 2), np.nan))

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the direction (all robots, or those where ``mask`` is True)."""
        if mask is None:
            mask = np.ones_like(self.avoiding)
        self.direction[mask] = limit_cycle.NO_DIRECTION
        self.avoiding[mask] = False
        self.obstacle_xy[mask] = np.nan
        self.obstacle[mask] = np.nan
        self.active_xy[mask] = np.nan
        self.held[mask] = 0.0
        self.locked[mask] = 0.0
        self.attracted[mask] = False


@dataclass(frozen=True)
class RangeScan:
    """The latest raw readings of the robot's range sensors, for R11.

    Attributes
    ----------
    ranges : numpy.ndarray, shape (W, S)
        Distance from each sensor to what it sees [m]; ``+inf`` (or NaN) for
        nothing in range or no fresh reading, ``-inf`` for too close (REP-117).
    headings : numpy.ndarray, shape (S,)
        Sensor axes in the robot frame [rad] (0 = forward, positive = left).
    mount_radius : float
        Distance of the sensors from the robot centre [m].
    """

    ranges: np.ndarray
    headings: np.ndarray
    mount_radius: float

    def __post_init__(self) -> None:
        ranges = np.asarray(self.ranges, dtype=float)
        headings = np.asarray(self.headings, dtype=float)
        if headings.ndim != 1 or not np.all(np.isfinite(headings)):
            raise ValueError(f'RangeScan headings must be finite, shape (S,), got {headings}')
        if ranges.ndim != 2 or ranges.shape[1] != headings.size:
            raise ValueError(f'RangeScan ranges must have shape (W, {headings.size}), '
                             f'got {ranges.shape}')
        if not (np.isfinite(self.mount_radius) and self.mount_radius >= 0.0):
            raise ValueError(f'RangeScan mount_radius must be >= 0, got {self.mount_radius}')
        object.__setattr__(self, 'ranges', ranges)
        object.__setattr__(self, 'headings', headings)


@dataclass(frozen=True)
class NavOutput:
    """Command and telemetry of one step, arrays of shape (W,) unless noted.

    Attributes
    ----------
    v, w : numpy.ndarray
        Saturated command [m/s], [rad/s]; zero when reached.
    mode : numpy.ndarray of int
        ``MODE_ATTRACTION``, ``MODE_AVOIDANCE`` or ``MODE_REACHED``.
    active : numpy.ndarray of int
        Index of the closest constrained obstacle, -1 when none.
    direction : numpy.ndarray of int8
        Orbit direction (+1 clockwise, -1 counter-clockwise, 0 none).
    repulsive : numpy.ndarray of bool
        Algorithm 2's phase (meaningful in avoidance only).
    v1 : numpy.ndarray
        ``V1 = d^2 / 2`` of the attraction controller [m^2] (always defined).
    v2 : numpy.ndarray
        ``V2 = theta_e^2 / 2`` [rad^2]; NaN when not avoiding.
    theta_d : numpy.ndarray
        Desired heading on the limit cycle [rad]; NaN when not avoiding.
    limit_cycle : numpy.ndarray, shape (W, 5)
        The orbit followed ``(h, k, A'_lc, B'_lc, omega)``; NaN rows when none.
    selection : selection.Selection
        Algorithm 1's full result.
    """

    v: np.ndarray
    w: np.ndarray
    mode: np.ndarray
    active: np.ndarray
    direction: np.ndarray
    repulsive: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    theta_d: np.ndarray
    limit_cycle: np.ndarray
    selection: selection.Selection


_PADDING = np.array([1e9, 1e9, 1.0, 1.0, 0.0])
"""Stand-in for padding rows and for "no obstacle", so the geometry never sees NaN."""


def _pick(obstacles: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Row ``active[w]`` of ``obstacles[w]`` (a harmless row where ``active < 0``)."""
    if obstacles.shape[1] == 0:
        return np.tile([0.0, 0.0, 1.0, 1.0, 0.0], (obstacles.shape[0], 1))
    rows = obstacles[np.arange(obstacles.shape[0]), np.maximum(active, 0)]
    return np.where((active >= 0)[:, None], rows, [0.0, 0.0, 1.0, 1.0, 0.0])


SAME_OBSTACLE = 0.1
"""Two avoided obstacles whose centres are closer than this are the same one [m]."""

TANGENTIAL = np.sin(np.radians(15.0))
"""R1: below this |sin| between heading and radius, the motion has no clear sense."""


def previous_direction(pose: np.ndarray, obstacle: np.ndarray, gains: NavGains,
                       memory: NavMemory) -> tuple[np.ndarray, np.ndarray]:
    """The direction Algorithm 2 must keep, and where it must keep one.

    Paper: the previous direction is kept whenever avoidance was already
    active. Deviation R1 (``gains.switch_direction``): it is kept while the
    avoided obstacle is the same; on a switch to another obstacle, the
    robot's current sense of rotation around the new one is kept (a smooth
    hand-over, no U-turn), unless the robot heads nearly straight at or away
    from its centre, where the fresh choice of Algorithm 2 (sign of y_O) is
    made.

    Returns
    -------
    (direction, keep) : tuple of numpy.ndarray, shape (W,)
    """
    if not gains.switch_direction:
        return memory.direction, memory.avoiding
    offset = pose[:, :2] - obstacle[:, :2]
    same = memory.avoiding & (np.hypot(*(obstacle[:, :2] - memory.obstacle_xy).T) < SAME_OBSTACLE)
    cross = offset[:, 0] * np.sin(pose[:, 2]) - offset[:, 1] * np.cos(pose[:, 2])
    tangential = np.abs(cross) >= TANGENTIAL * np.hypot(*offset.T)
    motion = np.where(cross > 0.0, limit_cycle.COUNTER_CLOCKWISE, limit_cycle.CLOCKWISE)
    switched = memory.avoiding & ~same & tangential
    direction = np.where(same, memory.direction, np.where(switched, motion, 0))
    conflict = conflicting_switch(obstacle, gains, memory) & ~same
    direction = np.where(conflict, memory.direction, direction)
    return direction.astype(np.int8), same | switched | conflict


def keep_avoided(robot_xy: np.ndarray, obstacles: np.ndarray, valid: np.ndarray,
                 sel: selection.Selection, gains: NavGains,
                 memory: NavMemory) -> selection.Selection:
    """R10: while a robot turns round after a reversal, Algorithm 1 keeps its obstacle.

    Where ``memory.locked`` is running, the obstacle chosen at the previous
    step (recognised by its centre, within ``SAME_OBSTACLE``: a tracker may
    renumber) stays the active one as long as it is still a candidate
    (constrained, or within R3's hand-over distance), however close the
    other obstacle of the wedge is. Without it, perception noise between two
    nearly equidistant obstacles hands the robot to the neighbour, whose
    orbit (R1 keeps the sense of the motion, still into the wedge) undoes
    the reversal.

    Parameters
    ----------
    robot_xy : numpy.ndarray, shape (W, 2)
        Robot positions [m].
    obstacles : numpy.ndarray, shape (W, N, 5)
        Padded obstacles ``(h, k, A, B, omega)`` [m, m, m, m, rad] (invalid
        rows are far away).
    valid : numpy.ndarray of bool, shape (W, N)
    sel : selection.Selection
        Algorithm 1's choice.
    gains : NavGains
    memory : NavMemory

    Returns
    -------
    selection.Selection
        ``sel`` with ``active`` (and the exact distance of a kept obstacle) changed.
    """
    prev = np.flatnonzero((memory.locked > 0.0) & memory.avoiding & sel.avoiding
                          & np.isfinite(memory.active_xy[:, 0]))
    if prev.size == 0 or obstacles.shape[1] == 0:
        return sel
    off = obstacles[prev, :, :2] - memory.active_xy[prev, None, :]
    apart = np.where(valid[prev], norm2(off[..., 0], off[..., 1]), np.inf)
    col = np.argmin(apart, axis=1)
    moved = (apart[np.arange(prev.size), col] < SAME_OBSTACLE) & (col != sel.active[prev])
    rows, col = prev[moved], col[moved]
    if rows.size == 0:
        return sel
    d = ellipse.distance_only(obstacles[rows, col], robot_xy[rows])
    keep = sel.constrained[rows, col] | (gains.handover & (d < gains.handover_distance))
    active, distance = sel.active.copy(), sel.distance.copy()
    active[rows[keep]] = col[keep]
    distance[rows, col] = d
    return selection.Selection(sel.constrained, distance, active)


def _hold_left(memory: NavMemory, chosen: np.ndarray, in_avoidance: np.ndarray,
               flipped: np.ndarray, dt: float, gains: NavGains) -> np.ndarray:
    """R10: time left of the hold on the avoided obstacle after this step [s], shape (W,).

    A reversal starts a hold of ``escape_time``; it runs down by ``dt`` and
    lapses at once when avoidance ends or Algorithm 1 chose another obstacle
    than the held one (``chosen``, the row picked this step, against
    ``memory.active_xy``, the previous step's).
    """
    off = chosen[:, :2] - memory.active_xy
    same = norm2(off[:, 0], off[:, 1]) < SAME_OBSTACLE                  # False where NaN
    left = np.where(in_avoidance & same, np.maximum(memory.locked - dt, 0.0), 0.0)
    return np.where(flipped, gains.escape_time, left)


def escape_direction(direction: np.ndarray, v_command: np.ndarray, v_guarded: np.ndarray,
                     in_avoidance: np.ndarray, dt: float, gains: NavGains,
                     memory: NavMemory) -> tuple[np.ndarray, np.ndarray]:
    """R10: the direction to remember, reversed where R9's barrier has held the robot.

    A robot on an orbit that R9's barrier holds (it lets through less than
    ``escape_scale`` of the commanded forward speed) is driving into a dead
    end: a neighbour too close to the orbit, usually a wedge between two
    obstacles that R2 could not enclose because the robot was already
    between them. ``memory.held`` counts the time held without a break, and
    at ``escape_time`` the orbit's direction is reversed: the robot turns
    round and leaves the way it came. (A count that a step let through only
    decreases, instead of resetting, measured worse: survey worlds 0-199,
    179 against 180 reached of 196 solvable.)

    Parameters
    ----------
    direction : numpy.ndarray of int8, shape (W,)
        This step's orbit direction.
    v_command, v_guarded : numpy.ndarray, shape (W,)
        Forward speed before and after R9 [m/s].
    in_avoidance : numpy.ndarray of bool, shape (W,)
    dt : float
        Step [s], > 0.
    gains : NavGains
    memory : NavMemory
        ``held`` is updated in place.

    Returns
    -------
    (direction, flipped) : tuple of numpy.ndarray, shape (W,)
        The direction for the next step's memory, and where it was reversed.
    """
    blocked = in_avoidance & (np.abs(v_guarded) < gains.escape_scale * np.abs(v_command))
    held = np.where(blocked, memory.held + dt, 0.0)
    flipped = held >= gains.escape_time * (1.0 - 1e-9)
    memory.held[:] = np.where(flipped, 0.0, held)
    return np.where(flipped, -direction, direction).astype(np.int8), flipped


def conflicting_switch(obstacle: np.ndarray, gains: NavGains, memory: NavMemory) -> np.ndarray:
    """R6: is this step a switch between two obstacles that leave no passable gap?

    Between two convex bodies closer than ``2 (R_R + Margin)`` (a wedge, an
    obstacle against a wall), only keeping the ROTATION SENSE of the
    previous orbit (the paper's rule) leads out of the junction; R1's
    motion sense and R4's wall direction may lead into it.

    Returns
    -------
    numpy.ndarray of bool, shape (W,)
    """
    if not gains.conflict_direction:
        return np.zeros(obstacle.shape[0], dtype=bool)
    prev = memory.obstacle
    known = memory.avoiding & np.isfinite(prev).all(axis=1) & (memory.direction != 0)
    if not known.any():
        return known
    idx = np.flatnonzero(known)
    gap = conflicts.gap_estimate(prev[idx], obstacle[idx, None, :])[:, 0]
    gap = np.minimum(gap, conflicts.gap_estimate(obstacle[idx], prev[idx, None, :])[:, 0])
    moved = np.hypot(*(obstacle[idx, :2] - prev[idx, :2]).T) >= SAME_OBSTACLE
    out = np.zeros(obstacle.shape[0], dtype=bool)
    out[idx] = moved & (gap < 2.0 * gains.influence_growth)
    return out


def wall_direction(robot_xy: np.ndarray, wall: np.ndarray) -> np.ndarray:
    """R4: the direction whose motion on a wall's orbit leads towards the wall's middle.

    In the wall's frame the field's rotation moves the robot along x with
    the sign of ``d y``; towards the middle is ``-sign(x)``, hence
    ``d = -sign(x y)`` (0, no preference, exactly at the middle or on the axis).

    Parameters
    ----------
    robot_xy : numpy.ndarray, shape (W, 2)
    wall : numpy.ndarray, shape (W, 5)

    Returns
    -------
    numpy.ndarray of int8, shape (W,)
    """
    local = to_frame(robot_xy, wall[:, :2], wall[:, 4])
    return (-np.sign(local[:, 0] * local[:, 1])).astype(np.int8)


CLEARANCE_SAMPLES = 12
"""R5: points per quadrant of the influence ellipse at which the clearance is checked."""

CLEARANCE_ROUNDS = 3
"""R5: fixed-point rounds of the growth correction."""


def clearance_growth(obstacle: np.ndarray, clearance: float) -> np.ndarray:
    """R5: the growth ``s`` of both semi-axes so that the ellipse keeps ``clearance``.

    ``(A + s, B + s)`` with ``s = R_R + Margin`` (the paper's ellipse of
    influence) comes closer than ``s`` to an elongated obstacle between its
    vertices. Here ``s`` is raised until the smallest true (Eberly) distance
    from the grown ellipse's sampled quadrant to the obstacle is
    ``clearance``: ``s <- s + clearance - d_min``, a few rounds. For
    ``A / B <= 8`` (the survey's obstacles) the clearance is kept within
    0.2 mm; for much flatter ellipses (walls) the sampled quadrant misses
    the minimum near the tips and a few mm are lost there.

    Parameters
    ----------
    obstacle : numpy.ndarray, shape (W, 5)
    clearance : float
        [m], > 0.

    Returns
    -------
    numpy.ndarray, shape (W,)
        ``s >= clearance`` [m] (= clearance for circles).
    """
    a, b = obstacle[:, 2:3], obstacle[:, 3:4]
    t = 0.5 * np.pi * np.linspace(0.0, 1.0, CLEARANCE_SAMPLES) ** 2     # dense at the tip
    s = np.full((obstacle.shape[0], 1), float(clearance))
    for _ in range(CLEARANCE_ROUNDS):
        pts = np.stack([(a + s) * np.cos(t), (b + s) * np.sin(t)], -1)
        d_min = ellipse.distance_local(a, b, pts).min(axis=1, keepdims=True)
        s = np.maximum(s + clearance - d_min, clearance)
    return s[:, 0]


WALL_COLUMNS = 4
"""R8: walls looked at per robot (the largest semi-major axes)."""


def away_from_walls(robot_xy: np.ndarray, avoided: np.ndarray, obstacles: np.ndarray,
                    valid: np.ndarray, gains: NavGains) -> np.ndarray:
    """R8: the direction round ``avoided`` that passes on the side away from a wall.

    When the avoided ellipse leaves less than ``2 (R_R + Margin)`` to a wall,
    the gap is impassable; the rotation whose velocity at the robot points
    away from that wall (``d = -sign(r_y n_x - r_x n_y)``, ``r`` the robot
    relative to the centre, ``n`` the wall's normal towards it) goes round
    the free side. 0 where no wall is that close or the motion is radial.

    Returns
    -------
    numpy.ndarray of int8, shape (W,)
    """
    w, n = valid.shape
    out = np.zeros(w, dtype=np.int8)
    big = np.where(valid, obstacles[..., 2], -np.inf)
    k = min(WALL_COLUMNS, n)
    if k == 0:
        return out
    cols = np.argpartition(-big, k - 1, axis=1)[:, :k]
    rows = np.arange(w)[:, None]
    walls = obstacles[rows, cols]
    is_wall = big[rows, cols] > gains.merge_max_axis
    if not is_wall.any():
        return out
    gap = np.where(is_wall, conflicts.gap_estimate(avoided, walls), np.inf)
    j = np.argmin(gap, axis=1)
    close = gap[np.arange(w), j] < 2.0 * gains.influence_growth
    wall = walls[np.arange(w), j]
    minor = np.stack([-np.sin(wall[:, 4]), np.cos(wall[:, 4])], -1)
    side = np.sign(np.sum((wall[:, :2] - avoided[:, :2]) * minor, axis=-1))
    normal = minor * side[:, None]
    r = robot_xy - avoided[:, :2]
    cross = r[:, 1] * normal[:, 0] - r[:, 0] * normal[:, 1]
    tangential = np.abs(cross) >= TANGENTIAL * np.hypot(*r.T)
    return np.where(close & tangential, -np.sign(cross), 0).astype(np.int8)


def path_direction(local_xy: np.ndarray, a: np.ndarray, b: np.ndarray, mu: float,
                   omega: np.ndarray, guide: np.ndarray, direction: np.ndarray,
                   hysteresis: float = 0.0) -> np.ndarray:
    """R13: the orbit direction whose field at the robot leads closer to the plan's way.

    Parameters
    ----------
    local_xy : numpy.ndarray, shape (W, 2)
        Robot positions in the avoided obstacle's frame [m].
    a, b : numpy.ndarray, shape (W,)
        The orbit's semi-axes (Algorithm 2's phase applied) [m].
    mu : float
        The limit cycle's convergence gain [1/s], > 0.
    omega : numpy.ndarray, shape (W,)
        The obstacle's orientation [rad].
    guide : numpy.ndarray, shape (W, 2)
        World vector from the robot along its plan (to R12's sub-target)
        [m]; NaN rows have no plan.
    direction : numpy.ndarray of int8, shape (W,)
        The direction chosen otherwise, kept where there is no plan or the
        two senses lead about equally close to it. In ``avoidance_command``
        it is this step's choice of R1, Algorithm 2 and R4: the sense in
        use on the same obstacle, but R4's on a wall and Algorithm 2's
        fresh guess on a new obstacle (never 0 there).
    hysteresis : float
        How much better the other sense must lead before it replaces
        ``direction``: the difference of the cosines of the angles its
        field and ``direction``'s field make with ``guide``, in [0, 2]
        (0: the better sense, ties aside; 2 or more: never). A direction
        of 0 takes the better sense.

    Returns
    -------
    numpy.ndarray of int8, shape (W,)
        +1 clockwise, -1 counter-clockwise: the sense whose limit-cycle
        field at the robot (the heading the robot would be given) makes
        the smaller angle with ``guide``, where it beats ``direction`` by
        more than ``hysteresis``.
    """
    out = np.array(direction, dtype=np.int8)
    rows = np.flatnonzero(np.isfinite(guide).all(axis=1))
    if rows.size == 0:
        return out
    toward = rotate_vectors(guide[rows], -omega[rows])
    score = []
    for sense in (limit_cycle.CLOCKWISE, limit_cycle.COUNTER_CLOCKWISE):
        f = limit_cycle.field(local_xy[rows], a[rows], b[rows],
                              np.full(rows.size, sense, np.int8), mu)
        score.append(np.sum(f * toward, axis=-1) / np.maximum(norm2(f[:, 0], f[:, 1]), 1e-12))
    cw, ccw = score
    # a tie (1e-3) or, against a sense in use, a lead of no more than the hysteresis keeps it
    in_use = np.inf if hysteresis >= 2.0 else max(float(hysteresis), 1e-3)   # 2: never, rounding
    band = np.where(out[rows] == 0, 1e-3, in_use)
    clear = np.abs(cw - ccw) > band * norm2(toward[:, 0], toward[:, 1])
    out[rows[clear]] = np.where(cw > ccw, limit_cycle.CLOCKWISE,
                                limit_cycle.COUNTER_CLOCKWISE)[clear]
    return out


def avoidance_command(pose: np.ndarray, target_xy: np.ndarray, obstacle: np.ndarray,
                      gains: NavGains, memory: NavMemory, wall: np.ndarray | None = None,
                      growth: np.ndarray | None = None,
                      guide: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Algorithm 2 and the orientation law for each robot's avoided obstacle.

    Parameters
    ----------
    pose : numpy.ndarray, shape (W, 3)
    target_xy : numpy.ndarray, shape (W, 2)
    obstacle : numpy.ndarray, shape (W, 5)
        The obstacle each robot avoids (its true-size ellipse).
    gains : NavGains
    memory : NavMemory
        Direction memory of the previous step (read only here).
    wall : numpy.ndarray of bool, shape (W,), optional
        Robots whose avoided obstacle is a wall (R4 sets their direction).
    growth : numpy.ndarray, shape (W,), optional
        R5's :func:`clearance_growth` of ``obstacle`` if already known [m].
    guide : numpy.ndarray, shape (W, 2), optional
        R13's way along each robot's plan [m] (NaN rows: no plan).

    Returns
    -------
    (v, w, theta_e, theta_d, direction, repulsive, orbit) : tuple
        Unsaturated command, heading error and set point [rad], direction,
        phase, and the orbit ``(W, 5)``.
    """
    if not gains.true_clearance:
        growth = gains.influence_growth
    elif growth is None:
        growth = clearance_growth(obstacle, gains.influence_growth)[:, None]
    else:
        growth = np.asarray(growth, dtype=float).reshape(-1, 1)
    influence = np.concatenate(
        [obstacle[:, :2], obstacle[:, 2:4] + growth, obstacle[:, 4:]], axis=1)
    kept, keep = previous_direction(pose, obstacle, gains, memory)
    a, b, direction, repulsive = limit_cycle.algorithm2(
        pose[:, :2], target_xy, influence, gains.xi, kept, keep)
    if gains.wall_direction and wall is not None and wall.any():
        along = wall_direction(pose[:, :2], obstacle)
        free = wall & (along != 0) & ~conflicting_switch(obstacle, gains, memory)
        direction = np.where(free, along, direction).astype(np.int8)
    omega = obstacle[:, 4]
    local = to_frame(pose[:, :2], obstacle[:, :2], omega)
    if gains.path_direction and guide is not None:
        # R13 after R1, R4 and Algorithm 2, but not while R10 turns a held robot round
        guided = path_direction(local, a, b, gains.mu, omega, guide, direction,
                                gains.path_direction_hysteresis)
        direction = np.where(memory.locked > 0.0, direction, guided).astype(np.int8)
    heading = stack_last(np.cos(pose[:, 2]), np.sin(pose[:, 2])) * gains.v_nominal
    local_vel = rotate_vectors(heading, -omega)
    theta_local, theta_d_dot = limit_cycle.heading_and_rate(
        local, local_vel, a, b, direction, gains.mu)
    theta_d = wrap_angle(theta_local + omega)
    v, w, theta_e = control.orientation(pose, theta_d, theta_d_dot, gains)
    if gains.slow_turns:
        # R7: v = v_nominal max(cos theta_e, floor); theta_d' scales with the speed
        scale = np.maximum(np.cos(theta_e), gains.slow_turn_floor)
        v = v * scale
        w = theta_d_dot * scale + gains.kp * theta_e
    orbit = stack_last(obstacle[:, 0], obstacle[:, 1], a, b, omega)
    return v, w, theta_e, theta_d, direction, repulsive, orbit


GUARD_TANGENT = 1e-9
"""R9: a closing speed this small [m/s] is motion along the tangent (rounding), never limited."""


def guard_command(pose: np.ndarray, v: np.ndarray, w: np.ndarray, obstacles: np.ndarray,
                  distance: np.ndarray, gains: NavGains) -> tuple[np.ndarray, np.ndarray]:
    """R9: a speed barrier; no perceived obstacle is approached faster than its clearance allows.

    For every obstacle, with ``c`` the clearance of the robot disc (exact
    Eberly distance minus ``R_R``) and ``n`` its outward normal at the
    closest point, the closing speed ``-v (n . heading)`` may not exceed
    ``guard_rate * max(c - guard_clearance, 0)`` (a discrete control-barrier
    filter: ``c`` decays at most exponentially towards ``guard_clearance``).
    ``v`` is scaled down to the tightest of these limits; ``w`` is left to
    the nominal controller, which keeps turning the robot onto its orbit.
    Below ``guard_clearance`` the robot moves only away or along the tangent.
    The guarantee holds for a step ``dt <= 1 / guard_rate`` (the margin
    shrinks by at most ``1 - guard_rate dt`` a step; the node refuses a
    ``guard_rate`` above its ``control_rate``).

    Parameters
    ----------
    pose : numpy.ndarray, shape (W, 3)
        Axle-centre poses ``(x, y, theta)`` [m, m, rad].
    v, w : numpy.ndarray, shape (W,)
        Saturated command [m/s], [rad/s].
    obstacles : numpy.ndarray, shape (W, N, 5)
        Perceived ellipses ``(h, k, A, B, omega)`` (padding rows far away).
    distance : numpy.ndarray, shape (W, N)
        Robot-centre distances ``D_RO`` of Algorithm 1 [m]: lower bounds
        where not exact, so they only pick the obstacles to check exactly
        (those where the limit can bind: ``c < guard_clearance + |v| / guard_rate``).
    gains : NavGains

    Returns
    -------
    (v, w) : tuple of numpy.ndarray, shape (W,)
        ``|v|`` never above the input's, same sign; ``w`` unchanged.
    """
    if distance.shape[1] == 0:
        return v, w
    bound = np.where(np.isnan(distance), -np.inf, distance)      # NaN: check it exactly
    reach = gains.guard_clearance + np.abs(v) / gains.guard_rate
    rows, cols = np.nonzero(bound - gains.robot_radius < reach[:, None])
    if rows.size == 0:
        return v, w
    d, q = ellipse.distance(obstacles[rows, cols], pose[rows, :2])
    known = np.isfinite(d)
    rows, d, q = rows[known], d[known], q[known]
    normal = (pose[rows, :2] - q) * np.sign(d)[:, None]        # outwards from the obstacle
    normal /= np.maximum(norm2(normal[:, 0], normal[:, 1]), 1e-12)[:, None]
    heading = stack_last(np.cos(pose[rows, 2]), np.sin(pose[rows, 2]))
    closing = -np.sum(normal * heading, axis=1) * v[rows]       # [m/s], > 0 towards it
    allowed = gains.guard_rate * np.maximum(d - gains.robot_radius - gains.guard_clearance, 0.0)
    factor = np.where(closing > allowed + GUARD_TANGENT, allowed / np.maximum(closing, 1e-12), 1.0)
    scale = np.ones_like(v)
    np.minimum.at(scale, rows, factor)
    return v * scale, w


def range_guard_command(v: np.ndarray, scan: RangeScan, gains: NavGains) -> np.ndarray:
    """R11: R9's barrier on raw range readings; the forward speed is scaled down to fit.

    A sensor at heading ``phi`` that sees something at range ``r`` puts it
    at a disc clearance ``c = r + mount_radius - R_R`` along its axis, which
    the robot closes at ``v cos(phi)``; as in R9 that may not exceed
    ``guard_rate * max(c - guard_clearance, 0)``. Turning is left free (it
    does not change the distance to the robot's centre), so the robot can
    still turn away. The reading is taken as a point on the sensor's axis:
    exact for a surface facing the sensor, optimistic for a slanted one
    (the nearest point of a wall at 45 deg is closer than the reading), and
    blind between the cones; it adds to R9, which brakes on the fitted
    ellipses. A reading is held until the next one: the guarantee needs
    ``guard_rate`` times the reading's age <= 1 (the node refuses a
    ``range_timeout`` above ``1 / guard_rate``).

    Parameters
    ----------
    v : numpy.ndarray, shape (W,)
        Forward speed [m/s].
    scan : RangeScan
        ``ranges`` of shape (W, S).
    gains : NavGains

    Returns
    -------
    numpy.ndarray, shape (W,)
        ``|v|`` never above the input's, same sign.

    Raises
    ------
    ValueError
        If ``scan`` holds another number of robots than ``v``.
    """
    if scan.ranges.shape[0] != v.shape[0]:
        raise ValueError(f'RangeScan holds {scan.ranges.shape[0]} robots, the step '
                         f'{v.shape[0]}')
    if v.size == 0:
        return v
    ranges = scan.ranges
    ranges = np.where(ranges == -np.inf, 0.0, ranges)        # REP-117: -inf is too close
    seen = np.isfinite(ranges)
    if not seen.any():
        return v
    clearance = np.where(seen, ranges, np.inf) + scan.mount_radius - gains.robot_radius
    closing = np.cos(np.asarray(scan.headings, dtype=float))[None, :] * v[:, None]
    allowed = gains.guard_rate * np.maximum(clearance - gains.guard_clearance, 0.0)
    factor = np.where(seen & (closing > allowed + GUARD_TANGENT),
                      allowed / np.maximum(closing, 1e-12), 1.0)
    return v * factor.min(axis=1)


def arena_walls(arena: np.ndarray, thickness: float = 0.05,
                corner_gap: float = 0.01) -> np.ndarray:
    """The four walls of a rectangular arena as flat ellipses outside it.

    Each wall ellipse (semi-minor axis ``thickness``) is centred outside the
    arena so that its inner edge touches the middle of its side; its
    semi-major axis is chosen so that at the arena's corners the edge is
    ``corner_gap`` outside the side, so a wall never reaches into the arena.

    Parameters
    ----------
    arena : array_like, shape (..., 4)
        ``xmin, xmax, ymin, ymax`` [m].
    thickness : float
        [m], > corner_gap.
    corner_gap : float
        [m], > 0.

    Returns
    -------
    numpy.ndarray, shape (..., 4, 5)
        Bottom, top, left, right walls ``(h, k, A, B, omega)``.
    """
    arena = np.asarray(arena, dtype=float)
    x0, x1, y0, y1 = (arena[..., i] for i in range(4))
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    # inner edge at half-length h: -B + B sqrt(1 - (h/A)^2) = -corner_gap
    stretch = 1.0 / np.sqrt(1.0 - (1.0 - corner_gap / thickness) ** 2)
    ax, ay = 0.5 * (x1 - x0) * stretch, 0.5 * (y1 - y0) * stretch
    b = np.full_like(cx, thickness)
    zero, up = np.zeros_like(cx), np.full_like(cx, 0.5 * np.pi)
    walls = [np.stack([cx, y0 - b, ax, b, zero], -1), np.stack([cx, y1 + b, ax, b, zero], -1),
             np.stack([x0 - b, cy, ay, b, up], -1), np.stack([x1 + b, cy, ay, b, up], -1)]
    return np.stack(walls, -2)


class ObstacleCache:
    """Obstacle-only work of past steps (R2's passes, R5's growth), kept for the next.

    For obstacles that stay the same over many steps (a node between two
    obstacle messages): :func:`navigation_step` given a cache returns
    exactly what it returns without one, and computes R2's merge passes and
    R5's growth only the first time an obstacle is the avoided one; later
    steps only replay the tests that depend on the robot. Make a new cache
    when the obstacles or the gains change (:meth:`matches` tells).

    Parameters
    ----------
    obstacles : array_like, shape (W, N, 5)
    valid : array_like of bool, shape (W, N)
    gains : NavGains
    """

    def __init__(self, obstacles: np.ndarray, valid: np.ndarray, gains: NavGains) -> None:
        valid = np.atleast_2d(np.asarray(valid, dtype=bool))
        self.obstacles, self.valid = _padded(obstacles, valid, valid.shape)
        self.key = _cache_key(gains)
        w, n = self.valid.shape
        passes = conflicts.PASSES
        self._stages = np.tile(_PADDING, (w, n, passes + 1, 1))   # harmless until known
        self._grew = np.zeros((w, n, passes), dtype=bool)
        self._known = np.zeros((w, n), dtype=bool)
        self._growth = np.full((w, n, passes + 1), np.nan)

    def matches(self, obstacles: np.ndarray, valid: np.ndarray, gains: NavGains) -> bool:
        """Was this made for these (padded) obstacles and these gains?"""
        return (self.key == _cache_key(gains) and self.valid.shape == valid.shape
                and np.array_equal(self.valid, valid)
                and np.array_equal(self.obstacles, obstacles, equal_nan=True))

    def merge(self, active: np.ndarray, gains: NavGains) -> tuple[np.ndarray, np.ndarray]:
        """R2's passes for each world's avoided obstacle, shapes (W, PASSES + 1, 5), (W, PASSES)."""
        if self.valid.shape[1] == 0:
            raise ValueError('no obstacles: nothing to merge')
        rows = np.arange(self.valid.shape[0])
        col = np.maximum(active, 0)
        todo = np.flatnonzero((active >= 0) & ~self._known[rows, col])
        if todo.size:
            cols = col[todo]
            if gains.merge_conflicts and self.valid.shape[1] > 1:
                stages, grew = conflicts.merge_stages(
                    self.obstacles, self.valid, 2.0 * gains.influence_growth,
                    _mergeable(self.obstacles, gains),
                    todo, cols)
            else:
                stages = np.repeat(self.obstacles[todo, cols][:, None], conflicts.PASSES + 1, 1)
                grew = np.zeros((todo.size, conflicts.PASSES), dtype=bool)
            self._stages[todo, cols], self._grew[todo, cols] = stages, grew
            self._known[todo, cols] = True
        return self._stages[rows, col], self._grew[rows, col]

    def growth(self, active: np.ndarray, stage: np.ndarray, gains: NavGains) -> np.ndarray:
        """R5's :func:`clearance_growth` of each world's avoided ellipse, shape (W,) [m]."""
        if self.valid.shape[1] == 0:
            raise ValueError('no obstacles: no growth')
        rows = np.arange(self.valid.shape[0])
        col = np.maximum(active, 0)
        todo = np.flatnonzero((active >= 0) & np.isnan(self._growth[rows, col, stage]))
        if todo.size:
            self._growth[todo, col[todo], stage[todo]] = clearance_growth(
                self._stages[todo, col[todo], stage[todo]], gains.influence_growth)
        return np.where(active >= 0, self._growth[rows, col, stage], gains.influence_growth)


def _mergeable(obstacles: np.ndarray, gains: NavGains) -> np.ndarray:
    """Obstacles R2 may enclose, shape (W, N): walls (``A > merge_max_axis``) never are."""
    return obstacles[..., 2] <= gains.merge_max_axis


def _cache_key(gains: NavGains) -> tuple:
    """The gains the obstacle-only work depends on."""
    return (gains.influence_growth, gains.merge_max_axis, gains.merge_conflicts,
            gains.true_clearance)


def _padded(obstacles, valid, shape):
    """Obstacles ``(W, N, 5)`` with invalid rows replaced by ``_PADDING``, and ``valid`` ``(W, N)``."""
    obstacles = np.asarray(obstacles, dtype=float).reshape(shape[0], -1, 5)
    valid = np.asarray(valid, dtype=bool).reshape(obstacles.shape[:2])
    return np.where(valid[..., None], obstacles, _PADDING), valid


def _avoided(obstacles, valid, sel, pose, target_xy, gains, cache):
    """The ellipse each robot avoids (R2 applied), and its R5 growth when cached."""
    if not np.any(sel.active >= 0):           # no robot avoids: nothing to merge or grow
        return np.tile(_PADDING, (pose.shape[0], 1)), None
    cached = gains.merge_conflicts or gains.true_clearance    # otherwise nothing to reuse
    if cache is not None and cached and obstacles.shape[1] > 0:
        stages, grew = cache.merge(sel.active, gains)
        avoided, stage = conflicts.merge_from_stages(stages, grew, sel.active, pose[:, :2],
                                                     target_xy, gains.influence_growth)
        growth = cache.growth(sel.active, stage, gains) if gains.true_clearance else None
    else:
        if gains.merge_conflicts and obstacles.shape[1] > 1:
            avoided, _ = conflicts.merge_neighbours(
                obstacles, valid, sel.active, pose[:, :2], target_xy, gains.influence_growth,
                2.0 * gains.influence_growth, _mergeable(obstacles, gains))
        else:
            avoided = _pick(obstacles, sel.active)
        growth = None
        if gains.true_clearance:          # R5 for the avoiding robots only
            growth = np.full(pose.shape[0], gains.influence_growth)
            rows = np.flatnonzero(sel.active >= 0)
            growth[rows] = clearance_growth(avoided[rows], gains.influence_growth)
    return np.where((sel.active >= 0)[:, None], avoided, _PADDING), growth


def _avoidance(pose, target_xy, avoided, gains, memory, wall, growth, guide, obstacles, valid):
    """:func:`avoidance_command` of avoiding robots, with R8's side (``gains.wall_side``)."""
    out = avoidance_command(pose, target_xy, avoided, gains, memory, wall, growth, guide)
    if not gains.wall_side:
        return out
    side = away_from_walls(pose[:, :2], avoided, obstacles, valid, gains)
    flip = ~wall & (side != 0) & (side != out[4])
    if not flip.any():
        return out
    memory_flip = NavMemory(np.where(flip, side, memory.direction).astype(np.int8),
                            memory.avoiding | flip, np.where(flip[:, None],
                            avoided[:, :2], memory.obstacle_xy), memory.obstacle)
    again = avoidance_command(pose, target_xy, avoided, gains, memory_flip, wall, growth)
    out = [np.where(flip[:, None] if x.ndim == 2 else flip, x, y) for x, y in zip(again, out)]
    out[4] = out[4].astype(np.int8)
    return tuple(out)


def _not_avoiding(w: int) -> list:
    """What :func:`_avoiding_rows` gives ``w`` robots that avoid nothing (every use masks it)."""
    return [np.zeros(w), np.zeros(w), np.zeros(w), np.zeros(w),
            np.full(w, limit_cycle.NO_DIRECTION, dtype=np.int8), np.zeros(w, dtype=bool),
            np.full((w, 5), np.nan)]


def _avoiding_rows(avoiding, pose, target_xy, avoided, gains, memory, wall, growth, guide,
                   obstacles, valid):
    """:func:`_avoidance` of the robots where ``avoiding`` (W,) only, the rest filled.

    The same values where ``avoiding`` as computing every row; without the
    work for robots in attraction (one robot in the node, part of a batch).
    """
    rows = np.flatnonzero(avoiding)
    if rows.size == avoiding.shape[0]:
        return _avoidance(pose, target_xy, avoided, gains, memory, wall, growth, guide,
                          obstacles, valid)
    w = avoiding.shape[0]
    full = _not_avoiding(w)
    if rows.size == 0:
        return tuple(full)
    sub = _avoidance(pose[rows], target_xy[rows], avoided[rows], gains, _memory_rows(memory, rows),
                     wall[rows], None if growth is None else growth[rows],
                     None if guide is None else guide[rows], obstacles[rows], valid[rows])
    for x, y in zip(full, sub):
        x[rows] = y
    return tuple(full)


def _memory_rows(memory: NavMemory, rows: np.ndarray) -> NavMemory:
    """A copy of ``memory`` for robots ``rows`` only (read by :func:`avoidance_command`)."""
    return NavMemory(**{f.name: getattr(memory, f.name)[rows]
                        for f in fields(memory)})


def _command(v: np.ndarray, w: np.ndarray, reached: np.ndarray, pose: np.ndarray,
             obstacles: np.ndarray, sel: selection.Selection, gains: NavGains,
             ranges: RangeScan | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chosen law's ``(v, w)`` (W,) saturated, through R9 and R11, zero once reached.

    Returns
    -------
    (v_command, v, w) : tuple of numpy.ndarray, shape (W,)
        The saturated speed before the guards [m/s], and the command [m/s], [rad/s].
    """
    v, w, _ = control.saturate(v, w, gains)
    v_command = v
    if gains.guard:
        v, w = guard_command(pose, v, w, obstacles, sel.distance, gains)
        if gains.range_guard and ranges is not None:
            v = range_guard_command(v, ranges, gains)
    return v_command, np.where(reached, 0.0, v), np.where(reached, 0.0, w)


def _remember(memory: NavMemory, direction: np.ndarray, v_command: np.ndarray, v: np.ndarray,
              in_avoidance: np.ndarray, in_attraction: np.ndarray, chosen: np.ndarray,
              avoided: np.ndarray, gains: NavGains, escape_dt: float | None) -> None:
    """Store this step's direction, R10's holding state and the avoided obstacles in ``memory``.

    ``escape_dt`` is the step period [s] when R10 runs, else None (its state
    is cleared); ``in_attraction`` (W,) is kept for R14's hysteresis.
    """
    if escape_dt is not None:
        memory.direction[:], flipped = escape_direction(direction, v_command, v, in_avoidance,
                                                        escape_dt, gains, memory)
        memory.locked[:] = _hold_left(memory, chosen, in_avoidance, flipped, escape_dt, gains)
    else:
        memory.direction[:] = direction
        memory.held[:] = 0.0
        memory.locked[:] = 0.0
    memory.active_xy[:] = np.where(in_avoidance[:, None], chosen[:, :2], np.nan)
    memory.avoiding[:] = in_avoidance
    memory.attracted[:] = in_attraction
    memory.obstacle_xy[:] = np.where(in_avoidance[:, None], avoided[:, :2], np.nan)
    memory.obstacle[:] = np.where(in_avoidance[:, None], avoided, np.nan)


def algorithm_1(robot_xy: np.ndarray, target_xy: np.ndarray, obstacles: np.ndarray,
                valid: np.ndarray, gains: NavGains,
                attracted: np.ndarray | None = None) -> selection.Selection:
    """Algorithm 1 with the gains' R3 and R14, as :func:`navigation_step` runs it.

    Parameters
    ----------
    robot_xy, target_xy : array_like, shape (W, 2)
        Axle centres and targets [m].
    obstacles : array_like, shape (W, N, 5)
        Perceived ellipses ``(h, k, A, B, omega)`` [m, m, m, m, rad] (true
        size, ``A >= B``).
    valid : array_like of bool, shape (W, N)
    gains : NavGains
    attracted : array_like of bool, shape (W,), optional
        R14's hysteresis: the robots attracted at the previous step keep
        their final approach while it keeps R9's clearance plus
        ``selection.APPROACH_KEEP`` (< 0); the others take it only with
        ``selection.APPROACH_SLACK`` more. None: none was.

    Returns
    -------
    selection.Selection
    """
    sel = selection.select(robot_xy, target_xy, obstacles, valid, gains.influence_growth,
                           gains.handover_distance if gains.handover else None)
    if not gains.close_target or not np.any(sel.active >= 0):
        return sel
    rows = np.flatnonzero(sel.active >= 0)
    robot_xy = np.asarray(robot_xy, dtype=float)[rows]
    target_xy = np.asarray(target_xy, dtype=float)[rows]
    obstacles, valid = np.asarray(obstacles, dtype=float)[rows], np.asarray(valid, bool)[rows]
    holds = selection.holds_target(obstacles, valid, target_xy, gains.influence_growth)
    some = np.flatnonzero(holds.any(axis=1))
    if some.size == 0:
        return sel
    kept = np.zeros(some.size, bool) if attracted is None else \
        np.asarray(attracted, dtype=bool)[rows[some]]
    free = _close_target(robot_xy[some], target_xy[some], obstacles[some], valid[some],
                         holds[some], sel.constrained[rows[some]], sel.distance[rows[some]],
                         gains, kept)
    active = sel.active.copy()
    active[rows[some[free]]] = -1
    return selection.Selection(sel.constrained, sel.distance, active)


def _close_target(robot_xy: np.ndarray, target_xy: np.ndarray, obstacles: np.ndarray,
                  valid: np.ndarray, holds: np.ndarray, constrained: np.ndarray,
                  d_ro: np.ndarray, gains: NavGains, kept: np.ndarray) -> np.ndarray:
    """R14 for robots whose target an obstacle holds: may each go straight to it?

    The way must keep ``R_R + guard_clearance`` plus
    ``selection.APPROACH_SLACK`` (``APPROACH_KEEP`` where ``kept``: already
    on it) from the obstacles that hold the target and miss the others'
    ellipses of influence, and R3 must not hand over to one of the others.

    Parameters
    ----------
    robot_xy, target_xy : numpy.ndarray, shape (W, 2)
        [m].
    obstacles : numpy.ndarray, shape (W, N, 5)
        ``(h, k, A, B, omega)`` [m, m, m, m, rad].
    valid, holds, constrained : numpy.ndarray of bool, shape (W, N)
        Real rows; those within ``R_R + Margin`` of the target; Algorithm 1's.
    d_ro : numpy.ndarray, shape (W, N)
        ``Selection.distance`` [m] (exact for the ranked candidates).
    gains : NavGains
    kept : numpy.ndarray of bool, shape (W,)
        Robots attracted at the previous step.

    Returns
    -------
    numpy.ndarray of bool, shape (W,)
    """
    clearance = gains.robot_radius + gains.guard_clearance \
        + np.where(kept, selection.APPROACH_KEEP, selection.APPROACH_SLACK)
    free = selection.final_approach(obstacles, valid, holds, robot_xy, target_xy,
                                    gains.influence_growth, clearance, gains.target_radius)
    if gains.handover:
        other = valid & ~holds & ~constrained & (d_ro < gains.handover_distance)
        free &= ~other.any(axis=1)
    return free


def navigation_step(pose: np.ndarray, target_xy: np.ndarray, obstacles: np.ndarray,
                    valid: np.ndarray, gains: NavGains, memory: NavMemory,
                    cache: ObstacleCache | None = None,
                    dt: float | None = None, ranges: RangeScan | None = None,
                    guide: np.ndarray | None = None) -> NavOutput:
    """Compute one control step of the method for ``W`` robots.

    Parameters
    ----------
    pose : array_like, shape (W, 3)
        Axle-centre poses ``(x, y, theta)`` [m, m, rad].
    target_xy : array_like, shape (W, 2)
        Target centres [m]; the target radius is ``gains.target_radius``.
    obstacles : array_like, shape (W, N, 5)
        Perceived obstacle ellipses (true size: the ellipse of influence is
        made here).
    valid : array_like of bool, shape (W, N)
        Which obstacle rows are real.
    gains : NavGains
    memory : NavMemory
        Updated in place with this step's direction and controller.
    cache : ObstacleCache, optional
        Made for these obstacles and gains (updated in place): the same
        result, faster when the obstacles stay the same over steps.
    dt : float, optional
        Step period [s] (the time since the previous step), > 0; R10
        (``gains.escape``) counts holding time with it and is off without it.
    ranges : RangeScan, optional
        The latest raw range readings: R11 (``gains.range_guard``, with R9)
        applies R9's barrier to them too; R10 counts that as held as well.
    guide : array_like, shape (W, 2), optional
        Where each robot's plan leads from where it is (R12's sub-target
        minus the position, :meth:`planner.Replanner.guides`) [m], NaN rows
        for robots without a plan: R13 (``gains.path_direction``) orbits
        the avoided obstacle in the sense that follows it.

    Returns
    -------
    NavOutput

    Raises
    ------
    ValueError
        If ``cache`` was made for other obstacles or gains.
    """
    pose = np.asarray(pose, dtype=float).reshape(-1, 3)
    target_xy = np.broadcast_to(np.asarray(target_xy, dtype=float), (pose.shape[0], 2))
    if guide is not None:
        guide = np.broadcast_to(np.asarray(guide, dtype=float), (pose.shape[0], 2))
    obstacles, valid = _padded(obstacles, valid, pose.shape)
    if cache is not None and not cache.matches(obstacles, valid, gains):
        raise ValueError('the obstacle cache was made for other obstacles or gains: '
                         'make a new ObstacleCache')

    sel = algorithm_1(pose[:, :2], target_xy, obstacles, valid, gains,
                      attracted=memory.attracted)
    escape = gains.escape and gains.guard and dt is not None      # R10 needs R9 and dt
    if escape and memory.locked.any():
        sel = keep_avoided(pose[:, :2], obstacles, valid, sel, gains, memory)
    avoiding = sel.avoiding
    v_att, w_att = control.attraction(pose, target_xy, gains)
    # walls (longer than merge_max_axis) are avoided on their own, never enclosed
    avoided, growth = _avoided(obstacles, valid, sel, pose, target_xy, gains, cache)
    chosen = _pick(obstacles, sel.active)                  # Algorithm 1's, before R2
    wall = (sel.active >= 0) & (chosen[:, 2] > gains.merge_max_axis)
    v_av, w_av, theta_e, theta_d, direction, repulsive, orbit = _avoiding_rows(
        avoiding, pose, target_xy, avoided, gains, memory, wall, growth, guide, obstacles,
        valid)

    reached = np.hypot(*(pose[:, :2] - target_xy).T) <= gains.target_radius
    v_command, v, w = _command(np.where(avoiding, v_av, v_att), np.where(avoiding, w_av, w_att),
                               reached, pose, obstacles, sel, gains, ranges)
    mode = np.where(reached, MODE_REACHED, np.where(avoiding, MODE_AVOIDANCE, MODE_ATTRACTION))
    in_avoidance = avoiding & ~reached
    direction = np.where(in_avoidance, direction, limit_cycle.NO_DIRECTION).astype(np.int8)
    _remember(memory, direction, v_command, v, in_avoidance, ~avoiding & ~reached, chosen,
              avoided, gains, dt if escape else None)
    nan = np.full(pose.shape[0], np.nan)
    return NavOutput(
        v=v, w=w, mode=mode, active=np.where(reached, -1, sel.active), direction=direction,
        repulsive=in_avoidance & repulsive,
        v1=control.lyapunov_attraction(pose, target_xy, gains.l1),
        v2=np.where(in_avoidance, control.lyapunov_avoidance(theta_e), nan),
        theta_d=np.where(in_avoidance, theta_d, nan),
        limit_cycle=np.where(in_avoidance[:, None], orbit, np.nan),
        selection=sel)
