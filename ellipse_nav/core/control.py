"""The two elementary control laws of the paper and their Lyapunov functions.

- Attraction to the target (eqs 3-5): position control of the body point
  ``P_t = (l1, 0)``, ``(v, w) = -K M^-1 (e_x, e_y)``; ``V1 = d^2 / 2``.
  (Eq 4 as printed puts dots on ``v`` and ``w``; that is a typo: the law
  gives the velocities themselves.)
- Orientation control (eqs 10-14): ``w = theta_d' + Kp theta_e`` at constant
  ``v``; ``V2 = theta_e^2 / 2``.

Both outputs go through :func:`saturate`, which scales ``v`` and ``w``
together, so the commanded path curvature ``w / v`` is kept while the wheel
speeds respect the Khepera III's limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ellipse_nav.core.geometry import stack_last, wrap_angle


class GainsError(ValueError):
    """A set of gains that the method cannot run with."""


@dataclass(frozen=True)
class NavGains:
    """Every tunable number of the method (frozen: rebuild to change).

    Attributes
    ----------
    mu : float
        Limit-cycle convergence rate (eqs 6-7) [1/s], > 0.
    margin : float
        Safety margin of the ellipse of influence [m], >= 0. 0.05 here (the
        simulator and the survey): with R9's barrier keeping the clearance,
        0.06 gave longer paths for no more worlds reached (README); the node
        graph's default is 0.08 (docs/usage.md).
    xi : float
        Shrink/grow of the orbit in the attractive/repulsive phase
        (Algorithm 2) [m], 0 <= xi < margin + robot_radius.
    k_att : float
        Attraction gain K (eq 4) [1/s], > 0.
    kp : float
        Orientation gain Kp (eq 12) [1/s], > 0.
    l1 : float
        Abscissa of the controlled point P_t (eq 3) [m], 0 < l1 <= target_radius.
    v_nominal : float
        Constant forward speed in avoidance, and the speed cap in
        attraction [m/s], > 0.
    robot_radius : float
        R_R, radius of the robot's enclosing circle [m], > 0.
    target_radius : float
        R_T, radius of the target circle [m], > 0.
    max_wheel_speed : float
        Largest wheel ground speed [m/s], > 0 (Khepera III: 0.298 regulated).
    wheel_base : float
        Distance between the wheels [m], > 0.
    switch_direction : bool
        Deviation R1 (README): the direction is remembered per obstacle; on
        a switch to another obstacle the robot keeps its current sense of
        rotation around the new one. False: the paper's rule (keep the
        direction as long as avoidance stays active, whatever the obstacle).
    merge_conflicts : bool
        Deviation R2 (README): the avoided obstacle is enclosed together
        with the neighbours that leave less than ``2 (R_R + Margin)`` between
        them, so the robot goes round the group instead of into the gap.
    merge_max_axis : float
        Obstacles with a semi-major axis above this are walls (arena sides,
        a static map): R2 never encloses them [m], > 0.
    handover : bool
        Deviation R3 (README): an obstacle closer than ``handover_distance``
        is a candidate of Algorithm 1 even when the robot-target segment
        does not cross its ellipse of influence, so the robot hands over to
        it (with R1's smooth direction) instead of running into it while it
        follows a farther obstacle's orbit. False: the paper.
    handover_distance : float
        ``D_RO`` below which R3 hands over [m], > 0 and, with ``handover``,
        at most ``R_R + Margin``: a circle's repulsive orbit lies at
        ``R_R + Margin + xi``, and a larger hand-over distance would keep the
        robot on it for ever. The default is the default ``R_R + Margin``.
    wall_direction : bool
        Deviation R4 (README): around a wall (semi-major axis above
        ``merge_max_axis``) the orbit direction always leads along the wall
        towards its middle, so at an arena corner the robot turns away
        from the corner instead of following the orbit round the wall's
        end, out of the arena. False: Algorithm 2 (and R1) choose it.
    true_clearance : bool
        Deviation R5 (README): the orbit's ellipse grows both semi-axes by
        ``s >= R_R + Margin`` chosen so that its TRUE distance to the
        obstacle is ``R_R + Margin`` everywhere (growing by ``R_R + Margin``
        cuts closer between the vertices of an elongated ellipse). False:
        the paper's ``A + R_R + Margin``, ``B + R_R + Margin``.
    conflict_direction : bool
        Deviation R6 (README): on a switch between two obstacles (or an
        obstacle and a wall) that leave less than ``2 (R_R + Margin)``
        between them, the previous rotation sense is kept (the paper's
        rule, meant to lead out of the wedge), overriding R1 and R4. Off by
        default: measured worse (41 % vs 71 % reached on survey worlds 0-99, at mu = 1).
    slow_turns : bool
        Deviation R7 (README): in avoidance the forward speed is
        ``v_nominal max(cos theta_e, slow_turn_floor)`` (eq 12 keeps it
        constant; its Lyapunov proof holds for any v > 0), so a robot with a
        large heading error turns onto the orbit before drifting across it.
    slow_turn_floor : float
        Smallest fraction of ``v_nominal`` R7 allows, in (0, 1].
    wall_side : bool
        Deviation R8 (README): round an obstacle that leaves an impassable
        gap (< ``2 (R_R + Margin)``) to a wall, the direction is the one
        that passes on the side away from the wall. Off by default:
        measured worse (64 % vs 73 % reached on survey worlds 0-99, at mu = 1).
    guard : bool
        Deviation R9 (README): a speed barrier; the robot closes on a
        perceived obstacle at most at ``guard_rate (c - guard_clearance)``
        for a disc clearance ``c``, so it never comes closer than
        ``guard_clearance`` (see ``navigator.guard_command``).
    guard_clearance : float
        R9's smallest clearance between the robot disc and a perceived
        obstacle [m], > 0; about three standard deviations of the
        perception noise.
    guard_rate : float
        R9's barrier rate [1/s], > 0: the larger, the later the braking.
    escape : bool
        Deviation R10 (README): a robot in avoidance that R9's barrier holds
        (it lets through less than ``escape_scale`` of the commanded forward
        speed) for ``escape_time`` without a break reverses
        its orbit direction and keeps the obstacle it avoids for
        ``escape_time`` whatever the distances: the orbit led into a dead
        end (a wedge between obstacles), the other way leads out. Needs R9
        and the step ``dt`` (``navigation_step(..., dt=)``).
    escape_time : float
        R10's holding time before the reversal, and the time the avoided
        obstacle is then kept [s], > 0.
    escape_scale : float
        R10: the barrier holds the robot when it lets through less than this
        fraction of the commanded speed, in (0, 1].
    range_guard : bool
        Deviation R11 (README): R9's barrier also on the raw range readings
        of the body sensors, when the caller passes them
        (``navigation_step(..., ranges=)``): an obstacle that perception
        places wrongly, or has not fitted yet, still stops the robot. Same
        ``guard_clearance`` and ``guard_rate``; needs R9.
    path_direction : bool
        Deviation R13 (README): a robot following an R12 plan
        (``navigation_step(..., guide=)``) orbits the avoided obstacle in
        the sense whose limit-cycle field at the robot leads closer to the
        plan's way, overriding R1, R4 and Algorithm 2's choice, but not
        R10's reversal while it holds (R8, off by default, still overrides
        it). False: the plan moves the target only, and the sense is chosen
        as without a plan.
    path_direction_hysteresis : float
        R13 replaces the sense in use only when the other one's field leads
        closer to the plan's way by more than this, as a difference of the
        cosines of the two fields' angles to it, in [0, 2]: with IR fits the
        plan's way and the fitted outline shift from scan to scan, and
        without it R13 flipped the sense about 4 times as often as without
        R13 (docs/experiments.md).
    close_target : bool
        Deviation R14 (README): while the target is closer than ``R_R +
        Margin`` to an obstacle, the robot is attracted to it as soon as the
        straight way to 0.9 ``R_T`` of it keeps ``guard_clearance`` plus
        ``selection.APPROACH_SLACK`` (1 cm) from such obstacles and misses
        the others' ellipses of influence, and stays so while the way keeps
        ``guard_clearance`` less 1 cm (``navigator.algorithm_1``). Without
        it such an obstacle stays constrained (or an R3 candidate) and its
        orbit keeps the robot out of reach of a target closer than about
        ``R_R + Margin + xi - R_T`` to it (more at a flat side). False: the
        paper (with R3).
    """

    mu: float = 3.0
    margin: float = 0.05
    xi: float = 0.01
    k_att: float = 1.0
    kp: float = 5.0
    l1: float = 0.04
    v_nominal: float = 0.2
    robot_radius: float = 0.065
    target_radius: float = 0.05
    max_wheel_speed: float = 0.298
    wheel_base: float = 0.0885
    switch_direction: bool = True
    merge_conflicts: bool = True
    merge_max_axis: float = 1.0
    handover: bool = True
    handover_distance: float = 0.115
    wall_direction: bool = True
    true_clearance: bool = True
    conflict_direction: bool = False
    slow_turns: bool = True
    slow_turn_floor: float = 0.3
    wall_side: bool = False
    guard: bool = True
    guard_clearance: float = 0.03
    guard_rate: float = 2.0
    escape: bool = True
    escape_time: float = 1.0
    escape_scale: float = 0.25
    range_guard: bool = True
    path_direction: bool = True
    path_direction_hysteresis: float = 1.0
    close_target: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in (bool, 'bool'):
                if not isinstance(value, bool):
                    raise GainsError(f'{f.name} must be true or false, got {value!r}')
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise GainsError(f'{f.name} must be a finite number, got {value!r}')
        positive = ('mu', 'k_att', 'kp', 'l1', 'v_nominal', 'robot_radius',
                    'target_radius', 'max_wheel_speed', 'wheel_base', 'merge_max_axis',
                    'handover_distance', 'slow_turn_floor', 'guard_clearance', 'guard_rate',
                    'escape_time', 'escape_scale')
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise GainsError(f'{name} must be > 0, got {getattr(self, name)}')
        if self.margin < 0.0:
            raise GainsError(f'margin must be >= 0, got {self.margin}')
        if self.escape_scale > 1.0:
            raise GainsError(f'escape_scale must be in (0, 1], got {self.escape_scale}')
        if self.slow_turn_floor > 1.0:
            raise GainsError(f'slow_turn_floor must be in (0, 1], got {self.slow_turn_floor}')
        if not 0.0 <= self.path_direction_hysteresis <= 2.0:
            raise GainsError(f'path_direction_hysteresis must be in [0, 2], got '
                             f'{self.path_direction_hysteresis}')
        if self.xi < 0.0:
            raise GainsError(f'xi must be >= 0, got {self.xi}')
        if self.xi >= self.margin + self.robot_radius:
            raise GainsError(f'xi={self.xi} must be < margin + robot_radius '
                             f'({self.margin + self.robot_radius:.6g}): the attractive orbit '
                             f'would cut into the obstacle')
        if self.handover and self.handover_distance > self.margin + self.robot_radius + 1e-12:
            raise GainsError(f'handover_distance={self.handover_distance} must be <= margin + '
                             f'robot_radius ({self.margin + self.robot_radius:.6g}) with handover on: '
                             f'the robot would never leave the orbit of a lone circle')
        if self.l1 > self.target_radius:
            raise GainsError(f'l1={self.l1} must be <= target_radius={self.target_radius} '
                             f'(eq 3: otherwise the axle centre may never enter the target)')
        if self.v_nominal > self.max_wheel_speed:
            raise GainsError(f'v_nominal={self.v_nominal} exceeds max_wheel_speed='
                             f'{self.max_wheel_speed}')

    @classmethod
    def fitted(cls, *, robot_radius: float, target_radius: float, margin: float,
               **overrides) -> 'NavGains':
        """The defaults, with the gains bounded by the robot, target and margin kept valid.

        ``l1 <= target_radius``, ``xi <= (margin + robot_radius) / 2`` and R3's
        ``handover_distance <= robot_radius + margin`` are lowered to fit; for a
        caller that sets only these three (a world's robot, a node that uses no
        other gain).

        Parameters
        ----------
        robot_radius, target_radius, margin : float
            [m].
        **overrides
            Any other fields, passed on unchanged.

        Raises
        ------
        GainsError
            If the values themselves are invalid.
        """
        d = cls()
        fit = {k: min(getattr(d, k), b)
               for k, b in fit_bounds(robot_radius, target_radius, margin).items()}
        return cls(**{**fit, **overrides, 'robot_radius': robot_radius,
                      'target_radius': target_radius, 'margin': margin})

    @property
    def influence_growth(self) -> float:
        """``R_R + Margin``: how much the ellipse of influence adds to each semi-axis [m]."""
        return self.robot_radius + self.margin


def fit_bounds(robot_radius: float, target_radius: float, margin: float) -> dict[str, float]:
    """The largest ``l1``, ``xi`` and ``handover_distance`` a robot, target and margin allow.

    ``l1 <= R_T`` (eq 3), ``xi <= (R_R + Margin) / 2`` and R3's
    ``handover_distance <= R_R + Margin``. A bound whose inputs are themselves
    invalid is left out, so that :class:`NavGains`' validation names the input.

    Parameters
    ----------
    robot_radius, target_radius, margin : float
        [m].

    Returns
    -------
    dict
        ``{name: upper bound}`` [m].
    """
    growth, bounds = float(margin) + float(robot_radius), {}
    if float(target_radius) > 0.0:
        bounds['l1'] = float(target_radius)
    if growth > 0.0 and float(margin) >= 0.0:
        bounds.update(xi=0.5 * growth, handover_distance=growth)
    return bounds


def controlled_point(pose: np.ndarray, l1: float) -> np.ndarray:
    """Position of ``P_t = (l1, 0)`` in the world frame.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
    l1 : float [m]

    Returns
    -------
    numpy.ndarray, shape (..., 2)
    """
    pose = np.asarray(pose, dtype=float)
    theta = pose[..., 2]
    return stack_last(pose[..., 0] + l1 * np.cos(theta), pose[..., 1] + l1 * np.sin(theta))


def attraction(pose: np.ndarray, target_xy: np.ndarray,
               gains: NavGains) -> tuple[np.ndarray, np.ndarray]:
    """Attraction to the target, eq 4: ``(v, w) = -K M^-1 (e_x, e_y)``, unsaturated.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        Axle-centre poses [m, m, rad].
    target_xy : array_like, shape (..., 2)
        Target centres [m].
    gains : NavGains

    Returns
    -------
    (v, w) : tuple of numpy.ndarray, shape (...)
        [m/s], [rad/s]. With it, ``P_t`` moves as ``-K e``: straight to the target.
    """
    pose = np.asarray(pose, dtype=float)
    e = controlled_point(pose, gains.l1) - np.asarray(target_xy, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    # M = [[c, -l1 s], [s, l1 c]], M^-1 = [[c, s], [-s / l1, c / l1]]
    v = -gains.k_att * (c * e[..., 0] + s * e[..., 1])
    w = -gains.k_att * (-s * e[..., 0] + c * e[..., 1]) / gains.l1
    return v, w


def orientation(pose: np.ndarray, theta_d: np.ndarray, theta_d_dot: np.ndarray,
                gains: NavGains) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orientation control, eq 12: ``w = theta_d' + Kp theta_e`` at ``v = v_nominal``.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
    theta_d : array_like, shape (...)
        Desired heading [rad] (eq 10).
    theta_d_dot : array_like, shape (...)
        Its time derivative along the robot's motion at ``v_nominal`` [rad/s].
    gains : NavGains

    Returns
    -------
    (v, w, theta_e) : tuple of numpy.ndarray, shape (...)
        Unsaturated command and the heading error (eq 11) wrapped to [-pi, pi).
    """
    theta = np.asarray(pose, dtype=float)[..., 2]
    theta_e = wrap_angle(np.asarray(theta_d, dtype=float) - theta)
    w = np.asarray(theta_d_dot, dtype=float) + gains.kp * theta_e
    v = np.full_like(w, gains.v_nominal)
    return v, w, theta_e


def saturate(v: np.ndarray, w: np.ndarray, gains: NavGains,
             v_cap: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale ``(v, w)`` together so that the wheels and ``|v|`` stay within limits.

    The path curvature ``w / v`` is kept (the robot follows the same path,
    only slower), so a law's convergence direction is not changed.

    Parameters
    ----------
    v, w : array_like, shape (...)
        [m/s], [rad/s]. Non-finite values become a stop (0, 0).
    gains : NavGains
        ``max_wheel_speed`` and ``wheel_base``.
    v_cap : float, optional
        Largest ``|v|`` allowed [m/s]; default ``gains.v_nominal``.

    Returns
    -------
    (v, w, scale) : tuple of numpy.ndarray, shape (...)
        Scaled command and the factor in (0, 1] that was applied.
    """
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    finite = np.isfinite(v) & np.isfinite(w)
    v = np.where(finite, v, 0.0)
    w = np.where(finite, w, 0.0)
    cap = gains.v_nominal if v_cap is None else v_cap
    wheel = np.abs(v) + 0.5 * gains.wheel_base * np.abs(w)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        s_wheel = np.where(wheel > gains.max_wheel_speed, gains.max_wheel_speed / wheel, 1.0)
        s_v = np.where(np.abs(v) > cap, cap / np.abs(v), 1.0)
    scale = np.minimum(s_wheel, s_v)
    return v * scale, w * scale, scale


def lyapunov_attraction(pose: np.ndarray, target_xy: np.ndarray, l1: float) -> np.ndarray:
    """``V1 = d^2 / 2`` (eq 5), ``d`` the distance from ``P_t`` to the target [m^2]."""
    e = controlled_point(pose, l1) - np.asarray(target_xy, dtype=float)
    return 0.5 * np.sum(e * e, axis=-1)


def lyapunov_avoidance(theta_e: np.ndarray) -> np.ndarray:
    """``V2 = theta_e^2 / 2`` (eq 14) [rad^2]."""
    theta_e = np.asarray(theta_e, dtype=float)
    return 0.5 * theta_e * theta_e
