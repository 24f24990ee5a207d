"""Worlds (docs ``benchmark.md`` format): validate, format, save, batch.

A world is an arena, a robot (pose and radius), a circular target and
elliptic obstacles ``(h, k, A, B, omega)`` with optional constant
velocities. The core may import only numpy and the standard library, so
reading YAML files is done outside it, by :mod:`ellipse_nav.world_files`,
which hands the parsed data to :func:`world_from_dict` here; writing needs
no parser (:func:`dump_world`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ellipse_nav.core import ellipse as _ellipse

__all__ = [
    'WorldError', 'World', 'StackedWorlds', 'world_from_dict',
    'world_to_dict', 'dump_world', 'save_world', 'stack_worlds',
    'PAD_ELLIPSE',
]

#: Placeholder row for padded obstacle slots (always masked by ``valid``).
PAD_ELLIPSE = np.array([1.0e6, 1.0e6, 1.0, 1.0, 0.0])

_TOP_KEYS = {'name', 'arena', 'robot', 'target', 'obstacles'}
_ROBOT_KEYS = {'x', 'y', 'theta', 'radius'}
_TARGET_KEYS = {'x', 'y', 'radius'}
_OBSTACLE_KEYS = {'x', 'y', 'A', 'B', 'omega', 'vx', 'vy'}
_OBSTACLE_OPTIONAL = {'vx': 0.0, 'vy': 0.0}


class WorldError(ValueError):
    """A world file or world dictionary is invalid.

    The message names the source (file path or ``<dict>``), the field (for
    example ``obstacles[3].B``) and the reason.

    Attributes
    ----------
    source : str
        File path or ``'<dict>'``.
    field : str
        Dotted/indexed field name, ``''`` for the whole document.
    reason : str
        What is wrong.
    """

    def __init__(self, source: str, field_name: str, reason: str):
        self.source = source
        self.field = field_name
        self.reason = reason
        where = f'{source}: {field_name}' if field_name else source
        super().__init__(f'{where}: {reason}')


# --------------------------------------------------------------------------
# The world
# --------------------------------------------------------------------------

@dataclass
class World:
    """One world (benchmark.md).

    Attributes
    ----------
    name : str
    arena : numpy.ndarray, shape (4,)
        ``xmin, xmax, ymin, ymax`` [m].
    robot : numpy.ndarray, shape (3,)
        Start pose ``x, y, theta`` [m, m, rad].
    robot_radius : float
        Enclosing radius R_R [m].
    target : numpy.ndarray, shape (2,)
        Target centre [m].
    target_radius : float
        R_T [m].
    obstacles : numpy.ndarray, shape (N, 5)
        ``h, k, A, B, omega`` at t = 0 [m, m, m, m, rad].
    velocities : numpy.ndarray, shape (N, 2)
        Constant obstacle velocities ``vx, vy`` [m/s] (zero for static ones).
    """

    name: str
    arena: np.ndarray
    robot: np.ndarray
    robot_radius: float
    target: np.ndarray
    target_radius: float
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    velocities: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles N."""
        return int(self.obstacles.shape[0])

    @property
    def moving(self) -> bool:
        """True if any obstacle has a non-zero velocity."""
        return bool(np.any(self.velocities != 0.0))


@dataclass
class StackedWorlds:
    """W worlds as padded arrays for batched simulation.

    Attributes
    ----------
    names : list of str, length W
    arena : numpy.ndarray, shape (W, 4)
    robot : numpy.ndarray, shape (W, 3)
    robot_radius : numpy.ndarray, shape (W,)
    target : numpy.ndarray, shape (W, 2)
    target_radius : numpy.ndarray, shape (W,)
    obstacles : numpy.ndarray, shape (W, N, 5)
        Padded slots hold :data:`PAD_ELLIPSE`.
    valid : numpy.ndarray of bool, shape (W, N)
    velocities : numpy.ndarray, shape (W, N, 2)
        Zero in padded slots.
    """

    names: list
    arena: np.ndarray
    robot: np.ndarray
    robot_radius: np.ndarray
    target: np.ndarray
    target_radius: np.ndarray
    obstacles: np.ndarray
    valid: np.ndarray
    velocities: np.ndarray

    @property
    def n_worlds(self) -> int:
        """Number of worlds W."""
        return int(self.arena.shape[0])


def stack_worlds(worlds: Sequence[World], n_obstacles: int | None = None) -> StackedWorlds:
    """Stack worlds into padded arrays (pure, no copies of the inputs kept).

    Parameters
    ----------
    worlds : sequence of World, length W >= 1
    n_obstacles : int, optional
        Pad to this many obstacle slots (default: the largest N).

    Returns
    -------
    StackedWorlds

    Raises
    ------
    ValueError
        If ``worlds`` is empty or ``n_obstacles`` is smaller than some N.
    """
    worlds = list(worlds)
    if not worlds:
        raise ValueError('stack_worlds: need at least one world')
    n_max = max(w.n_obstacles for w in worlds)
    n = n_max if n_obstacles is None else int(n_obstacles)
    if n < n_max:
        raise ValueError(f'stack_worlds: n_obstacles={n} < largest obstacle count {n_max}')
    w_count = len(worlds)
    obstacles = np.tile(PAD_ELLIPSE, (w_count, n, 1))
    valid = np.zeros((w_count, n), dtype=bool)
    velocities = np.zeros((w_count, n, 2))
    for i, w in enumerate(worlds):
        m = w.n_obstacles
        obstacles[i, :m] = w.obstacles
        valid[i, :m] = True
        velocities[i, :m] = w.velocities
    return StackedWorlds(
        names=[w.name for w in worlds],
        arena=np.array([w.arena for w in worlds], dtype=float),
        robot=np.array([w.robot for w in worlds], dtype=float),
        robot_radius=np.array([w.robot_radius for w in worlds], dtype=float),
        target=np.array([w.target for w in worlds], dtype=float),
        target_radius=np.array([w.target_radius for w in worlds], dtype=float),
        obstacles=obstacles, valid=valid, velocities=velocities)


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------

def _number(src: str, name: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WorldError(src, name, f'must be a number, got {value!r}')
    try:
        x = float(value)
    except OverflowError:
        raise WorldError(src, name, f'must be finite, got an integer of {value.bit_length()} bits '
                                    '(beyond a float)') from None
    if not math.isfinite(x):
        raise WorldError(src, name, f'must be finite, got {x}')
    if positive and x <= 0.0:
        raise WorldError(src, name, f'must be > 0, got {x}')
    return x


def _mapping(src: str, name: str, value: Any, keys: set, optional: dict | None = None) -> dict:
    optional = optional or {}
    if not isinstance(value, dict):
        raise WorldError(src, name, f'must be a mapping with keys {sorted(keys)}, got {value!r}')
    for key in value:
        if key not in keys:
            allowed = ', '.join(sorted(keys))
            raise WorldError(src, f'{name}.{key}', f'unknown key (allowed: {allowed})')
    out = {}
    for key in sorted(keys):
        if key in value:
            out[key] = value[key]
        elif key in optional:
            out[key] = optional[key]
        else:
            raise WorldError(src, f'{name}.{key}', 'missing field')
    return out


def world_from_dict(data: Any, source: str = '<dict>') -> World:
    """Build and validate a :class:`World` from a parsed world document.

    Parameters
    ----------
    data : dict
        Keys ``name``, ``arena``, ``robot``, ``target``, ``obstacles``
        (benchmark.md).
    source : str
        Name used in error messages (the file path).

    Returns
    -------
    World

    Raises
    ------
    WorldError
        On unknown or missing keys, non-numbers, NaN/inf, non-positive sizes,
        ``B > A``, an empty arena, a start or target outside the arena, a
        robot disc that crosses a side of the arena, a target that the disc
        cannot reach without crossing one, the
        robot disc overlapping an obstacle at the start, or the target centre
        inside an obstacle. The message names source, field and reason.
    """
    src = source
    name = _top_level(src, data)
    arena = _arena(src, data['arena'])
    robot, robot_radius, target, target_radius = _start_and_target(src, data, arena)
    obstacles, velocities = _obstacles(src, data.get('obstacles', []))
    _check_clear(src, obstacles, robot, robot_radius, target)
    return World(name=name, arena=arena, robot=robot, robot_radius=robot_radius, target=target,
                 target_radius=target_radius, obstacles=obstacles, velocities=velocities)


def _top_level(src: str, data: Any) -> str:
    """Check the document's keys; return the world's name."""
    if not isinstance(data, dict):
        raise WorldError(src, '', f'a world must be a mapping, got {type(data).__name__}')
    for key in data:
        if key not in _TOP_KEYS:
            allowed = ', '.join(sorted(_TOP_KEYS))
            raise WorldError(src, str(key), f'unknown key (allowed: {allowed})')
    for key in ('arena', 'robot', 'target'):
        if key not in data:
            raise WorldError(src, key, 'missing field')
    name = data.get('name', Path(src).stem if src != '<dict>' else 'world')
    if not isinstance(name, (str, int, float)) or isinstance(name, bool):
        raise WorldError(src, 'name', f'must be a string, got {name!r}')
    return str(name)


def _arena(src: str, arena_raw: Any) -> np.ndarray:
    """``[xmin, xmax, ymin, ymax]`` [m], shape (4,), a non-empty box."""
    if not isinstance(arena_raw, (list, tuple)) or len(arena_raw) != 4:
        raise WorldError(src, 'arena', f'must be [xmin, xmax, ymin, ymax], got {arena_raw!r}')
    arena = np.array([_number(src, f'arena[{i}]', v) for i, v in enumerate(arena_raw)])
    if not (arena[0] < arena[1] and arena[2] < arena[3]):
        raise WorldError(src, 'arena', f'needs xmin < xmax and ymin < ymax, got {arena.tolist()}')
    return arena


def _start_and_target(src: str, data: dict, arena: np.ndarray
                      ) -> tuple[np.ndarray, float, np.ndarray, float]:
    """The robot pose (3,), its radius, the target centre (2,) and its radius.

    Both inside the arena, the robot's disc clear of its sides, and the
    target within reach of a disc that crosses no side.
    """
    rob = _mapping(src, 'robot', data['robot'], _ROBOT_KEYS)
    robot = np.array([_number(src, f'robot.{k}', rob[k]) for k in ('x', 'y', 'theta')])
    robot_radius = _number(src, 'robot.radius', rob['radius'], positive=True)
    tgt = _mapping(src, 'target', data['target'], _TARGET_KEYS)
    target = np.array([_number(src, f'target.{k}', tgt[k]) for k in ('x', 'y')])
    target_radius = _number(src, 'target.radius', tgt['radius'], positive=True)
    for label, xy in (('robot', robot[:2]), ('target', target)):
        if not (arena[0] < xy[0] < arena[1] and arena[2] < xy[1] < arena[3]):
            raise WorldError(src, label, f'position {xy.tolist()} is outside the arena '
                                         f'{arena.tolist()}')
    side = min(robot[0] - arena[0], arena[1] - robot[0], robot[1] - arena[2], arena[3] - robot[1])
    if side < robot_radius:
        raise WorldError(src, 'robot', f'the robot\'s disc (radius {robot_radius}) crosses a side '
                                       f'of the arena {arena.tolist()}: its centre is {side:.3g} m '
                                       'from it (the run would end left_arena at once)')
    # where the robot's centre may be without its disc crossing a side
    lo, hi = arena[[0, 2]] + robot_radius, arena[[1, 3]] - robot_radius
    gap = float(np.hypot(*np.maximum(np.maximum(lo - target, target - hi), 0.0)))
    if gap > target_radius:
        raise WorldError(src, 'target', f'unreachable within the arena: a robot disc (radius '
                                        f'{robot_radius}) that crosses no side gets no closer '
                                        f'than {gap:.3g} m to it, more than its radius '
                                        f'{target_radius}')
    return robot, robot_radius, target, target_radius


def _obstacles(src: str, obs_raw: Any) -> tuple[np.ndarray, np.ndarray]:
    """The obstacle ellipses (N, 5) and their velocities (N, 2) [m/s], checked."""
    if obs_raw is None:
        obs_raw = []
    if not isinstance(obs_raw, list):
        raise WorldError(src, 'obstacles', f'must be a list, got {obs_raw!r}')
    rows, vels = [], []
    for i, item in enumerate(obs_raw):
        fname = f'obstacles[{i}]'
        ob = _mapping(src, fname, item, _OBSTACLE_KEYS, _OBSTACLE_OPTIONAL)
        h = _number(src, f'{fname}.x', ob['x'])
        k = _number(src, f'{fname}.y', ob['y'])
        a = _number(src, f'{fname}.A', ob['A'], positive=True)
        b = _number(src, f'{fname}.B', ob['B'], positive=True)
        om = _number(src, f'{fname}.omega', ob['omega'])
        if b > a:
            raise WorldError(src, f'{fname}.B', f'B = {b} > A = {a}; A is the major semi-axis '
                                                 '(swap them and add pi/2 to omega)')
        rows.append([h, k, a, b, om])
        vels.append([_number(src, f'{fname}.vx', ob['vx']), _number(src, f'{fname}.vy', ob['vy'])])
    return np.array(rows, dtype=float).reshape(-1, 5), np.array(vels, dtype=float).reshape(-1, 2)


def _check_clear(src: str, obstacles: np.ndarray, robot: np.ndarray, robot_radius: float,
                 target: np.ndarray) -> None:
    """Raise if the robot's disc overlaps an obstacle at the start or the target is inside one."""
    if not len(obstacles):
        return
    d_start, _ = _ellipse.distance(obstacles, robot[None, :2])
    d_target, _ = _ellipse.distance(obstacles, target[None, :])
    for i in range(len(obstacles)):
        if d_start[i] < robot_radius:
            raise WorldError(src, f'obstacles[{i}]', (
                f'the robot disc at the start (radius {robot_radius}) overlaps this obstacle '
                f'(distance from the start to its boundary {d_start[i]:.4f} m)'))
        if d_target[i] <= 0.0:
            raise WorldError(src, f'obstacles[{i}]',
                             'the target centre is inside this obstacle')


def _fmt(x: float) -> str:
    return repr(float(x)) if x != int(x) or abs(x) >= 1e15 else f'{float(x):.1f}'


def world_to_dict(world: World) -> dict:
    """Return the world as a plain dictionary (the world-file schema)."""
    obstacles = []
    for row, vel in zip(world.obstacles, world.velocities):
        item = {'x': float(row[0]), 'y': float(row[1]), 'A': float(row[2]),
                'B': float(row[3]), 'omega': float(row[4])}
        if vel[0] != 0.0 or vel[1] != 0.0:
            item['vx'], item['vy'] = float(vel[0]), float(vel[1])
        obstacles.append(item)
    return {
        'name': world.name,
        'arena': [float(v) for v in world.arena],
        'robot': {'x': float(world.robot[0]), 'y': float(world.robot[1]),
                  'theta': float(world.robot[2]), 'radius': float(world.robot_radius)},
        'target': {'x': float(world.target[0]), 'y': float(world.target[1]),
                   'radius': float(world.target_radius)},
        'obstacles': obstacles,
    }


def _flow(d: dict) -> str:
    return '{' + ', '.join(f'{k}: {_fmt(v)}' for k, v in d.items()) + '}'


def dump_world(world: World) -> str:
    """Serialise a world to world-file YAML text (round-trips exactly)."""
    d = world_to_dict(world)
    name = d['name']
    quoted = '"' + name.replace('\\', '\\\\').replace('"', '\\"') + '"'
    lines = [f'name: {quoted}',
             'arena: [' + ', '.join(_fmt(v) for v in d['arena']) + ']',
             f'robot: {_flow(d["robot"])}',
             f'target: {_flow(d["target"])}']
    if d['obstacles']:
        lines.append('obstacles:')
        lines += [f'  - {_flow(o)}' for o in d['obstacles']]
    else:
        lines.append('obstacles: []')
    return '\n'.join(lines) + '\n'


def save_world(world: World, path: str | Path) -> Path:
    """Write ``world`` to ``path`` (parent directories created).

    Returns
    -------
    pathlib.Path
        The path written.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(dump_world(world), encoding='utf-8')
    return p


def iter_world_files(directory: str | Path) -> Iterable[Path]:
    """Yield the ``*.yaml`` files of ``directory`` in sorted order."""
    return sorted(Path(directory).glob('*.yaml'))
