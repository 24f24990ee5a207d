"""Baselines on the same worlds: artificial potential fields and a dynamic window.

Both implement the ``Method`` interface of docs/design.md (``reset``,
``step(pose, target, obstacles, valid, dt) -> MethodOutput``), vectorised
over worlds and obstacles, with the robot limits of ``NavGains`` (nominal
speed, wheel-speed saturation keeping curvature). Clearances use the true
point-ellipse distance to the *perceived* ellipses, minus R_R.

- :class:`ApfMethod`: Khatib (1986) attractive + FIRAS repulsive potential,
  the gradient direction tracked by a heading controller. Its known weakness
  (a local minimum in a U-shaped trap) is kept: it is the point of the
  comparison, not a bug to hide.
- :class:`DwaMethod`: Fox, Burgard, Thrun (1997) dynamic window over
  unicycle velocity and acceleration limits: sampled ``(v, w)`` arcs,
  admissible if collision-free and stoppable, scored by goal progress,
  clearance and speed (the nav2 DWB critics in spirit).
- :class:`WithReplan`: either of them steered to R12's sub-targets, the grid
  path the limit-cycle methods plan when a robot stalls (as a local planner
  runs under a global one in nav2), so that every method has the same
  fallback and the comparison is of the reactive layers.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ellipse_nav.core.grid import point_ellipse_distance
from ellipse_nav.core import control, kinematics, selection
from ellipse_nav.core.geometry import wrap_angle
from ellipse_nav.core.simulation import MODE_ATTRACTION, MODE_AVOIDANCE, MethodOutput


def _nan(n: int) -> np.ndarray:
    return np.full(n, np.nan)


def _lyapunov_v1(pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    d = pose[:, :2] - target
    return 0.5 * np.sum(d * d, axis=-1)


@dataclasses.dataclass(frozen=True)
class ApfParams:
    """Tuning of :class:`ApfMethod` (listed in the report).

    Attributes
    ----------
    k_att : float
        Attractive gain [1/s]; the conic part beyond ``d_star`` has constant
        magnitude ``k_att d_star``.
    d_star : float
        Quadratic-to-conic switch distance [m].
    k_rep : float
        FIRAS repulsive gain [m^3/s].
    rho0 : float
        Influence distance of an obstacle (clearance beyond R_R) [m].
    kp : float
        Heading gain [1/s].
    k_v : float
        Speed slope near the target [1/s]: ``v <= k_v * distance``.
    """

    k_att: float = 1.0
    d_star: float = 1.0
    k_rep: float = 0.0005
    rho0: float = 0.2
    kp: float = 4.0
    k_v: float = 1.0


class ApfMethod:
    """Artificial potential fields (Khatib 1986) for a batch of worlds.

    Parameters
    ----------
    gains : control.NavGains, optional
        Robot limits (v_nominal, wheel speeds, radius).
    params : ApfParams, optional
    """

    name = 'apf'

    def __init__(self, gains: control.NavGains | None = None, params: ApfParams | None = None):
        self.gains = control.NavGains() if gains is None else gains
        self.params = ApfParams() if params is None else params

    def reset(self, n_worlds: int) -> None:
        """APF has no memory."""

    def keep(self, mask: np.ndarray) -> None:
        """Later steps get only the worlds where ``mask`` (W,) is True; APF has nothing to drop."""

    def force(self, pose: np.ndarray, target: np.ndarray, obstacles: np.ndarray,
              valid: np.ndarray) -> tuple:
        """Return the total force ``(W, 2)`` and the index of the strongest repeller (W,)."""
        p, g = self.params, self.gains
        xy = pose[:, :2]
        err = xy - target
        d = np.maximum(np.linalg.norm(err, axis=-1), 1e-9)
        scale = np.where(d <= p.d_star, p.k_att, p.k_att * p.d_star / d)
        f_att = -scale[:, None] * err
        dist, q = point_ellipse_distance(obstacles, xy[:, None, :], iterations=4)
        rho = np.maximum(dist - g.robot_radius, 1e-3)
        away = xy[:, None, :] - q
        norm = np.maximum(np.linalg.norm(away, axis=-1), 1e-9)
        # Inside a (perceived) ellipse the closest-point direction points
        # inwards: flip it so the force still pushes out.
        n = away / norm[..., None] * np.where(dist < 0, -1.0, 1.0)[..., None]
        mag = np.where(valid & (rho < p.rho0), p.k_rep * (1.0 / rho - 1.0 / p.rho0) / rho ** 2, 0.0)
        f_rep = np.sum(mag[..., None] * n, axis=1)
        if mag.shape[1] == 0:
            return f_att, np.full(xy.shape[0], -1)
        strongest = np.where(mag.max(axis=1) > 0, np.argmax(mag, axis=1), -1)
        return f_att + f_rep, strongest

    def step(self, pose, target, obstacles, valid, dt) -> MethodOutput:
        """One control step (see the module docstring)."""
        p, g = self.params, self.gains
        f, active = self.force(pose, target, obstacles, valid)
        theta_d = np.arctan2(f[:, 1], f[:, 0])
        theta_e = wrap_angle(theta_d - pose[:, 2])
        dist = np.linalg.norm(pose[:, :2] - target, axis=-1)
        v = np.minimum(g.v_nominal, p.k_v * dist) * np.maximum(np.cos(theta_e), 0.0)
        w = p.kp * theta_e
        v, w, _ = control.saturate(v, w, g)
        n = pose.shape[0]
        mode = np.where(active >= 0, MODE_AVOIDANCE, MODE_ATTRACTION)
        return MethodOutput(v=v, w=w, mode=mode, active=active, v1=_lyapunov_v1(pose, target),
                            v2=0.5 * theta_e ** 2, direction=np.zeros(n, dtype=int))


@dataclasses.dataclass(frozen=True)
class DwaParams:
    """Tuning of :class:`DwaMethod` (listed in the report).

    Attributes
    ----------
    period : float
        Replanning period [s] (commands are held in between; 10 Hz like a
        typical ROS local planner).
    horizon : float
        Forward-simulation time of each arc [s].
    n_t : int
        Points checked along each arc.
    n_v, n_w : int
        Samples of the window in v and w.
    acc_v, acc_w : float
        Acceleration limits [m/s^2], [rad/s^2].
    w_max : float
        Largest yaw rate considered [rad/s].
    k_obstacles : int
        Obstacles checked per world (nearest by :func:`selection.lower_bound`).
    w_goal, w_clear, w_speed, w_heading : float
        Critic weights: distance from the arc end to the target [1/m],
        clearance (capped at ``clear_cap``) [1/m], speed [s/m], heading error
        at the arc end [1/rad].
    clear_cap : float
        [m]
    safety : float
        Arcs whose clearance drops below this are inadmissible unless they
        do not get closer [m]; about 3 sigma of the perceived distance
        (position and semi-axis noise of 1 cm each: about 1.4 cm).
    escape_gain : float
        Within ``safety`` an arc is admissible only if its clearance stays
        at least this much above the current one all along [m], or it turns
        in place (v = 0). With a value below 0 (0.1 mm before), noisy
        draws let the robot creep into an obstacle in a reported world; at
        2 mm it still touches a long flat one it drives along
        (docs/experiments.md).

    ``w_speed`` and ``safety`` were chosen on 100 worlds of seed 2, not on
    the worlds reported; ``escape_gain`` was added after a collision in a
    reported world (78 of seed 0), and costs 3 of them reached there.
    """

    period: float = 0.1
    horizon: float = 1.5
    n_t: int = 15
    n_v: int = 5
    n_w: int = 11
    acc_v: float = 0.5
    acc_w: float = 4.0
    w_max: float = 3.0
    k_obstacles: int = 8
    w_goal: float = 1.0
    w_clear: float = 2.0
    w_speed: float = 3.0
    w_heading: float = 0.05
    clear_cap: float = 0.3
    safety: float = 0.04
    escape_gain: float = 0.002


class DwaMethod:
    """Dynamic window approach over unicycle limits, for a batch of worlds.

    Parameters
    ----------
    gains : control.NavGains, optional
        Robot limits (v_nominal is the largest speed sampled).
    params : DwaParams, optional
    """

    name = 'dwa'

    def __init__(self, gains: control.NavGains | None = None, params: DwaParams | None = None):
        self.gains = control.NavGains() if gains is None else gains
        self.params = DwaParams() if params is None else params
        self.reset(0)

    def reset(self, n_worlds: int) -> None:
        """Forget the held commands."""
        self.v = np.zeros(n_worlds)
        self.w = np.zeros(n_worlds)
        self.since = np.full(n_worlds, np.inf)

    def keep(self, mask: np.ndarray) -> None:
        """Forget the worlds where ``mask`` (W,) is False; later steps get only the others."""
        m = np.asarray(mask, dtype=bool)
        self.v, self.w, self.since = self.v[m], self.w[m], self.since[m]

    def _nearest(self, pose, obstacles, valid):
        """The ``k_obstacles`` obstacles nearest the robot, by a lower bound of the distance.

        The bound (:func:`selection.lower_bound`) is tight for flat ellipses:
        the centre distance minus ``A`` ranked the arena's four walls
        (``A`` about 4 m) first wherever the robot was, so they took half of
        the eight places.
        """
        k = min(self.params.k_obstacles, obstacles.shape[1])
        gap = np.where(valid, selection.lower_bound(obstacles, pose[:, None, :2]), np.inf)
        idx = np.argsort(gap, axis=1)[:, :k]
        sel = np.take_along_axis(obstacles, idx[..., None], axis=1)
        return sel, np.take_along_axis(valid, idx, axis=1)

    def plan(self, pose, target, obstacles, valid, held=None) -> tuple:
        """Choose ``(v, w)`` for every world (W,) from the dynamic window.

        ``held``: the commands ``(v, w)`` (each (W,)) the window is centred
        on, by default every world's held command.
        """
        p, g = self.params, self.gains
        n = pose.shape[0]
        v_held, w_held = (self.v, self.w) if held is None else held
        dv, dw = p.acc_v * p.period, p.acc_w * p.period
        sv = np.linspace(-1.0, 1.0, p.n_v)
        sw = np.linspace(-1.0, 1.0, p.n_w)
        v = np.clip(v_held[:, None] + dv * sv[None, :], 0.0, g.v_nominal)          # (W, n_v)
        w = np.clip(w_held[:, None] + dw * sw[None, :], -p.w_max, p.w_max)        # (W, n_w)
        v = np.repeat(v, p.n_w, axis=1)
        w = np.tile(w, (1, p.n_v))                                                 # (W, S)
        v, w, _ = control.saturate(v, w, g, v_cap=g.v_nominal)
        sel, sel_valid = self._nearest(pose, obstacles, valid)                     # (W, K, 5)
        s = v.shape[1]
        cur = np.broadcast_to(pose[:, None, :], (n, s, 3))
        d0, _ = point_ellipse_distance(sel, pose[:, None, :2], iterations=3)
        clear_now = np.where(sel_valid, d0, np.inf).min(axis=-1, initial=np.inf) - g.robot_radius
        clear = np.full((n, s), np.inf)
        step = p.horizon / p.n_t
        for _ in range(p.n_t):
            cur = kinematics.integrate(cur, v, w, step)
            d, _ = point_ellipse_distance(sel[:, None, :, :], cur[:, :, None, :2], iterations=3)
            d = np.where(sel_valid[:, None, :], d, np.inf).min(axis=-1, initial=np.inf) \
                - g.robot_radius
            clear = np.minimum(clear, d)
        goal = np.linalg.norm(cur[..., :2] - target[:, None, :], axis=-1)
        bearing = np.arctan2(target[:, None, 1] - cur[..., 1], target[:, None, 0] - cur[..., 0])
        heading = np.abs(wrap_angle(bearing - cur[..., 2]))
        stoppable = v <= np.sqrt(2.0 * p.acc_v * np.maximum(clear, 0.0))
        # Admissible: keeps the safety distance and can stop in time; once
        # inside the safety distance (noise, a turn), an arc that gains
        # escape_gain all along, or a turn in place, so the robot can back out.
        escaping = (clear > 0.0) & ((clear >= clear_now[:, None] + p.escape_gain) | (v == 0.0))
        ok = ((clear > p.safety) | escaping) & stoppable
        cost = (p.w_goal * goal - p.w_clear * np.minimum(clear, p.clear_cap)
                - p.w_speed * v + p.w_heading * heading)
        cost = np.where(ok, cost, np.inf)
        best = np.argmin(cost, axis=1)
        rows = np.arange(n)
        v_best, w_best = v[rows, best], w[rows, best]
        none = ~np.isfinite(cost[rows, best])
        # No admissible arc: stop and turn towards the target (recovery).
        turn = np.sign(wrap_angle(np.arctan2(target[:, 1] - pose[:, 1], target[:, 0] - pose[:, 0])
                                  - pose[:, 2]))
        turn = np.where(turn == 0, 1.0, turn)
        v_best = np.where(none, 0.0, v_best)
        w_best = np.where(none, np.clip(w_held + dw * turn, -p.w_max, p.w_max), w_best)
        return v_best, w_best, none

    def step(self, pose, target, obstacles, valid, dt) -> MethodOutput:
        """Replan every ``period`` seconds, hold the command in between."""
        n = pose.shape[0]
        if self.v.shape[0] != n:
            self.reset(n)
        self.since += dt
        due = self.since >= self.params.period - 1e-9
        mode = np.full(n, MODE_ATTRACTION)
        if due.any():
            idx = np.flatnonzero(due)
            v, w, none = self.plan(pose[idx], target[idx], obstacles[idx], valid[idx],
                                   (self.v[idx], self.w[idx]))
            self.v[idx], self.w[idx] = v, w
            self.since[idx] = 0.0
            mode[idx[none]] = MODE_AVOIDANCE
        return MethodOutput(v=self.v.copy(), w=self.w.copy(), mode=mode,
                            active=np.full(n, -1), v1=_lyapunov_v1(pose, target), v2=_nan(n),
                            direction=np.zeros(n, dtype=int))


class WithReplan:
    """A method steered to R12's sub-targets (:class:`~ellipse_nav.core.planner.Replanner`).

    When the robot stalls (no progress for ``options.after`` seconds) a grid
    path to the target is planned on the perceived obstacles and the target
    the method sees moves along it, exactly as for the limit-cycle methods;
    until then the method sees the true target and behaves as it does alone.

    Parameters
    ----------
    method : ApfMethod or DwaMethod
    options : planner.ReplanOptions
    robot_radius : float
        R_R [m].
    """

    def __init__(self, method, options, robot_radius: float):
        self.method, self.options, self.robot_radius = method, options, float(robot_radius)
        self.name = method.name
        self.replanner = None

    def reset(self, n_worlds: int) -> None:
        """Forget the method's memory and every plan."""
        from ellipse_nav.core import planner
        self.method.reset(n_worlds)
        self.replanner = planner.Replanner(n_worlds, self.options, self.robot_radius)

    def keep(self, mask: np.ndarray) -> None:
        """Forget the worlds where ``mask`` (W,) is False."""
        self.method.keep(mask)
        if self.replanner is not None:
            self.replanner.keep(np.asarray(mask, dtype=bool))

    def step(self, pose, target, obstacles, valid, dt) -> MethodOutput:
        """The method's step towards this step's sub-target (the target without a plan)."""
        if self.replanner is None or self.replanner.best.shape[0] != pose.shape[0]:
            self.reset(pose.shape[0])
        sub = self.replanner.sub_targets(pose, target, obstacles, valid, dt)
        return self.method.step(pose, sub, obstacles, valid, dt)
