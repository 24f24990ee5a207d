"""Random survey worlds (benchmark.md defaults), written as world files.

Worlds are :class:`ellipse_nav.core.world.World` objects; reading, writing
and validating world files is ``ellipse_nav.core.world``'s job. World ``i``
of a survey depends only on ``(seed, i)``, so the first 10 worlds of a
1000-world survey are the 10-world survey, and any world can be replayed
from its file with ``benchmark run``.
"""
from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from ellipse_nav.core import ellipse as _ellipse
from ellipse_nav.core.world import World, WorldError, save_world
from ellipse_nav.world_files import load_world


@dataclasses.dataclass(frozen=True)
class SurveyConfig:
    """Parameters of the random survey worlds (benchmark.md defaults).

    Attributes
    ----------
    n_obstacles : int
    arena : tuple
        ``xmin, xmax, ymin, ymax`` [m].
    start_xy, target_xy : tuple
        [m]; the start heading is uniform in [-pi, pi).
    target_radius, robot_radius : float
        R_T, R_R [m].
    margin : float
        An obstacle closer than ``robot_radius + margin`` (true distance) to
        the start or the target is redrawn [m]. The spec asks for R_R +
        Margin and names no number: 0.06 was NavGains' default Margin when
        the survey was fixed (0.05 since); it stays, so that a seed still
        gives the same worlds.
    a_range : tuple
        ``A ~ U[a_range]`` [m].
    b_min : float
        ``B ~ U[b_min, A]`` [m].
    """

    n_obstacles: int = 40
    arena: tuple = (0.0, 5.0, 0.0, 5.0)
    start_xy: tuple = (0.5, 0.5)
    target_xy: tuple = (4.5, 4.5)
    target_radius: float = 0.05
    robot_radius: float = 0.065
    margin: float = 0.06
    a_range: tuple = (0.10, 0.40)
    b_min: float = 0.05

    def __post_init__(self):
        if self.n_obstacles < 0:
            raise ValueError(f'n_obstacles must be >= 0, got {self.n_obstacles}')
        numbers = (*self.arena, *self.start_xy, *self.target_xy, self.target_radius,
                   self.robot_radius, self.margin, *self.a_range, self.b_min)
        if not all(np.isfinite(numbers)):
            raise ValueError(f'survey values must be finite, got {numbers}')
        lo, hi = self.a_range
        if not 0.0 < self.b_min <= lo <= hi:
            raise ValueError(f'need 0 < b_min <= A_min <= A_max, got b_min {self.b_min}, '
                             f'A range {self.a_range}')
        if not (self.robot_radius > 0.0 and self.target_radius > 0.0 and self.margin >= 0.0):
            raise ValueError(f'need robot and target radius > 0 and margin >= 0, got '
                             f'{self.robot_radius}, {self.target_radius}, {self.margin}')
        xmin, xmax, ymin, ymax = self.arena
        r = self.robot_radius
        for what, (x, y) in (('start', self.start_xy), ('target', self.target_xy)):
            if not (xmin + r <= x <= xmax - r and ymin + r <= y <= ymax - r):
                raise ValueError(f'the {what} {(x, y)} must be inside the arena '
                                 f'{self.arena} by the robot radius {r}')


MAX_DRAW_ROUNDS = 1000
"""Rounds of candidate draws a world may take (the default survey needs 1-3): a keep-out
or arena that leaves no room is an error, not a hang."""


def random_world(index: int, seed: int, config: SurveyConfig = SurveyConfig()) -> World:
    """Draw world ``index`` of the survey seeded by ``seed``.

    Obstacle centres are uniform in the arena, ``A ~ U[a_min, a_max]``,
    ``B ~ U[b_min, A]``, ``omega ~ U[-pi, pi)``; a draw whose true (Eberly)
    distance to the start or the target is below ``robot_radius + margin``
    is redrawn.

    Returns
    -------
    ellipse_nav.core.world.World
    """
    rng = np.random.default_rng([int(seed), int(index)])
    xmin, xmax, ymin, ymax = config.arena
    keep_out = np.array([config.start_xy, config.target_xy], dtype=float)
    clearance = config.robot_radius + config.margin
    rows: list = []
    for _ in range(MAX_DRAW_ROUNDS):
        if len(rows) >= config.n_obstacles:
            break
        m = 2 * (config.n_obstacles - len(rows)) + 4
        a = rng.uniform(*config.a_range, m)
        b = config.b_min + rng.uniform(0.0, 1.0, m) * (a - config.b_min)
        cand = np.stack([rng.uniform(xmin, xmax, m), rng.uniform(ymin, ymax, m), a, b,
                         rng.uniform(-np.pi, np.pi, m)], -1)
        d = _ellipse.distance_only(cand[:, None, :], keep_out[None, :, :])
        rows.extend(cand[np.all(d >= clearance, axis=1)][: config.n_obstacles - len(rows)])
    else:
        if len(rows) < config.n_obstacles:
            raise ValueError(f'only {len(rows)} of {config.n_obstacles} obstacles fit in the arena '
                             f'{config.arena} outside the keep-out of R_R + {config.margin} m '
                             f'round the start and the target ({MAX_DRAW_ROUNDS} rounds of draws)')
    obstacles = np.array(rows, dtype=float).reshape(-1, 5)
    return World(name=f'survey-s{seed}-{index:04d}', arena=np.array(config.arena, dtype=float),
                 robot=np.array([*config.start_xy, rng.uniform(-np.pi, np.pi)]),
                 robot_radius=float(config.robot_radius),
                 target=np.array(config.target_xy, dtype=float),
                 target_radius=float(config.target_radius), obstacles=obstacles,
                 velocities=np.zeros((len(obstacles), 2)))


def survey_worlds(n: int, seed: int, config: SurveyConfig = SurveyConfig()) -> Iterator[World]:
    """Yield worlds ``0 .. n-1`` of the survey, lazily (memory stays flat)."""
    for i in range(n):
        yield random_world(i, seed, config)


def digest(world: World) -> str:
    """Short hash of a world's geometry (used to cache oracle verdicts)."""
    h = hashlib.sha1()
    for arr in (world.arena, world.robot[:2], world.target, world.obstacles, world.velocities):
        h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    h.update(np.array([world.robot_radius, world.target_radius], dtype=float).tobytes())
    return h.hexdigest()[:16]


def world_paths(directory: Path | str) -> list:
    """Return the ``*.yaml`` world files of a directory, sorted by name.

    Raises
    ------
    WorldError
        If the directory does not exist or holds no world file.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise WorldError(str(directory), '', 'not a directory')
    paths = sorted(directory.glob('*.yaml'))
    if not paths:
        raise WorldError(str(directory), '', 'no *.yaml world files in this directory')
    return paths


def write_worlds(worlds: Iterable[World], directory: Path | str,
                 replace: str | None = None) -> Iterator[World]:
    """Save each world as ``DIR/<name>.yaml`` and pass it on (a streaming filter).

    ``replace``: a glob (e.g. ``'survey-*.yaml'``) of the files an earlier
    run left in ``DIR``, removed when the first world is asked for (so not
    by a run refused before it starts): a smaller survey in the directory
    of a larger one must not leave the larger one's extra worlds to replay.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if replace is not None:
        for stale in directory.glob(replace):
            stale.unlink()
    for world in worlds:
        save_world(world, directory / f'{world.name}.yaml')
        yield world


def read_worlds(paths: Iterable[Path | str]) -> Iterator[World]:
    """Load world files lazily (each validated by ``world_files.load_world``)."""
    for path in paths:
        yield load_world(path)


def chunks(items: Iterable, size: int) -> Iterator[list]:
    """Yield lists of at most ``size`` consecutive items."""
    buf: list = []
    for item in items:
        buf.append(item)
        if len(buf) == size:
            yield buf
            buf = []
    if buf:
        yield buf
