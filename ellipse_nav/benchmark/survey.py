"""Run methods over worlds in chunks and stream the results.

Per chunk of worlds: the oracle decides solvability (cached by world hash in
``DIR/oracle_cache.jsonl``), then every method runs on the whole chunk in
one batched :func:`ellipse_nav.core.simulation.simulate` call, and one JSON
line per (world, method) is appended to ``DIR/results.jsonl`` as soon as
the simulation passes the world's end on (about every 5 s of simulated
time), after a first line with the run's options (``{"meta": ...}``):
after Ctrl-C the file keeps every run it had received (a run that ended
less than one hand-over before, or that was still on its way from a worker,
is lost), and ``benchmark report`` can report on them (:func:`iter_jsonl`
merges a world's lines). The path of
every run that did not reach its target is saved as
``DIR/paths/METHOD/NNNNN-WORLD.npy`` (:data:`PATH_EVERY`), named in its
record's ``path_file``, for the failure gallery and for anyone looking into
a failure: the exact run, no replay. Memory is
bounded by the chunk size, not by the number of worlds; ``results.json`` is
assembled from the JSONL file at the end, again streaming. A batch steps
until its last world ends, and its last few worlds cost nearly as much a
step as many, so each extra chunk adds such a tail: 1000 worlds took 176 s
of simulation in chunks of 250 and 98 s in one (2 jobs, 2026-12-20).

With ``jobs > 1`` each chunk is split into ``jobs`` contiguous batches run
in worker processes (the oracle too); the runs are written as they end and
read back in world order. A world's result does not depend on its batch
(its perception noise, ellipse or IR, is a stream of its own from the seed
and its name), so any ``chunk`` and ``jobs`` give the same results.
"""
from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import os
import queue as _queue
import resource
import shutil
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence, TextIO

import numpy as np

from ellipse_nav.benchmark import oracle as _oracle
from ellipse_nav.benchmark.baselines import (ApfMethod, ApfParams, DwaMethod, DwaParams,
                                             WithReplan)
from ellipse_nav.benchmark.worlds import chunks, digest
from ellipse_nav.core import control
from ellipse_nav.core.planner import ReplanOptions
from ellipse_nav.core.simulation import (STUCK_ROAM, STUCK_TIME, CircularMethod, EllipticMethod,
                                         check_settings, simulate)

METHODS = ('elliptic', 'circular', 'apf', 'dwa')
FIELDS = ('outcome', 'sim_outcome', 'time', 'path_length', 'shortest', 'path_ratio',
          'min_clearance', 'curvature_integral', 'angular_acceleration_integral',
          'compute_time_per_step', 'steps')
PATH_EVERY = 5
"""Control steps between the saved rows of a failed run's path (0.1 s at dt = 0.02 s)."""


def make_method(name: str, gains: control.NavGains | None = None, replan: bool = True,
                robot: Sequence[float] | None = None):
    """Build a method by name (``elliptic``, ``circular``, ``apf``, ``dwa``).

    ``replan``: R12 (:mod:`ellipse_nav.core.planner`) with its default options
    for every method (the baselines follow its sub-targets:
    :class:`~ellipse_nav.benchmark.baselines.WithReplan`); False gives each
    its reactive layer alone.
    ``robot``: ``(robot_radius, target_radius)`` [m] of the worlds, for
    default gains fitted to them (:func:`robot_gains`); ignored with ``gains``.
    """
    gains = robot_gains(robot) if gains is None else gains
    options = ReplanOptions() if replan else None
    if name == 'elliptic':
        return EllipticMethod(gains, options)
    if name == 'circular':
        return CircularMethod(gains, options)
    if name in ('apf', 'dwa'):
        method = ApfMethod(gains) if name == 'apf' else DwaMethod(gains)
        return method if options is None else WithReplan(method, options, gains.robot_radius)
    raise ValueError(f'unknown method {name!r}; choose from {", ".join(METHODS)}')


def method_parameters(gains: control.NavGains | None = None, replan: bool = True) -> dict:
    """Every method's parameters, for the report."""
    gains = control.NavGains() if gains is None else gains
    g = dataclasses.asdict(gains)
    g['replan'] = dataclasses.asdict(ReplanOptions()) if replan else False
    apf, dwa = dataclasses.asdict(ApfParams()), dataclasses.asdict(DwaParams())
    apf['replan'] = dwa['replan'] = g['replan']
    return {'elliptic': g, 'circular': g, 'apf': apf, 'dwa': dwa, 'robot limits (all)':
            {k: g[k] for k in ('v_nominal', 'max_wheel_speed', 'wheel_base', 'robot_radius')}}


def robot_gains(robot: Sequence[float] | None) -> control.NavGains:
    """Default gains, fitted to ``robot = (robot_radius, target_radius)`` [m] if given.

    As ``simulate --world`` does (:meth:`NavGains.fitted`): R_R and R_T are
    the world's, and ``l1``, ``xi`` and R3's distance are lowered to fit them.
    """
    if robot is None:
        return control.NavGains()
    r_r, r_t = (float(x) for x in robot)
    return control.NavGains.fitted(robot_radius=r_r, target_radius=r_t,
                                   margin=control.NavGains().margin)


def world_robot(worlds: Sequence) -> tuple[float, float] | None:
    """The ``(robot_radius, target_radius)`` the methods need for ``worlds`` [m].

    None where every world has the defaults' (the survey's robot). Worlds
    with different robots cannot share one batch's gains.

    Raises
    ------
    ValueError
        If the worlds do not all have the same robot and target radius.
    """
    robots = {(float(w.robot_radius), float(w.target_radius)) for w in worlds}
    if len(robots) > 1:
        names = ', '.join(f'{w.name} ({w.robot_radius}, {w.target_radius})' for w in worlds[:6])
        raise ValueError(f'the worlds have different robot or target radii ({names}, ...): '
                         f'run each robot size on its own')
    return robot_option(*robots.pop()) if robots else None


def robot_option(robot_radius: float, target_radius: float) -> tuple[float, float] | None:
    """``SurveyOptions.robot`` for one robot.

    Parameters
    ----------
    robot_radius, target_radius : float
        R_R and R_T [m].

    Returns
    -------
    tuple of float or None
        ``(robot_radius, target_radius)``; None for the defaults' own robot.
    """
    d = control.NavGains()
    if (robot_radius, target_radius) == (d.robot_radius, d.target_radius):
        return None
    return float(robot_radius), float(target_radius)


@dataclasses.dataclass
class SurveyOptions:
    """How to run (every field but ``dt``, ``margin`` and ``robot`` is a CLI flag).

    ``robot`` is ``(robot_radius, target_radius)`` [m] when the worlds' robot is
    not the survey's (``benchmark run`` sets it from the files, see
    :func:`world_robot`): the methods' gains are then fitted to it.

    ``margin`` is the oracle's extra clearance of its ``margin_status``
    verdict, the "tight" label [m]: 0.06, the navigator's Margin when the
    survey was fixed, 1 cm more than ``NavGains().margin`` (0.05) now; kept so
    that verdicts (and cached ones) stay comparable.
    """

    methods: tuple = ('elliptic',)
    perception: str = 'ellipse'
    noise: tuple = (0.01, 0.05)
    seed: int = 0
    chunk: int = 1000
    dt: float = 0.02
    t_max: float = 200.0
    stuck_time: float = STUCK_TIME
    stuck_roam: float = STUCK_ROAM
    oracle_h: float = 0.02
    margin: float = 0.06
    jobs: int = 1
    replan: bool = True
    robot: tuple | None = None

    def check(self) -> None:
        """Refuse options the survey would fail on later, before it touches its directory.

        Raises
        ------
        ValueError
            Naming the first bad option and its value (a ``SimulationError``
            for the simulator's settings).
        """
        bad = [m for m in self.methods if m not in METHODS]
        if not self.methods or bad:
            raise ValueError(f'unknown method(s) {bad or list(self.methods)}; choose from '
                             f'{", ".join(METHODS)}')
        check_settings(dt=self.dt, t_max=self.t_max, perception=self.perception,
                       noise=self.noise, stuck_time=self.stuck_time,
                       stuck_roam=self.stuck_roam, path_every=PATH_EVERY)
        if not (math.isfinite(self.oracle_h) and self.oracle_h > 0):
            raise ValueError(f'the oracle grid pitch must be finite and > 0, got {self.oracle_h}')
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f'the oracle margin must be finite and >= 0, got {self.margin}')
        for name in ('chunk', 'jobs'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f'{name} must be an integer >= 1, got {value!r}')


class Progress:
    """A one-line progress bar with ETA on a stream (stderr)."""

    def __init__(self, total: int, stream: TextIO = sys.stderr, width: int = 28):
        self.total, self.stream, self.width = max(total, 1), stream, width
        self.start = time.perf_counter()
        self.done = 0.0
        self.tty = stream.isatty()
        self._last = 0.0

    def show(self, done: float, note: str = '', force: bool = False) -> None:
        """Draw progress ``done`` of ``total`` units (fractions allowed)."""
        self.done = done
        now = time.perf_counter()
        if not force and now - self._last < (0.2 if self.tty else 5.0):
            return
        self._last = now
        elapsed = now - self.start
        frac = min(done / self.total, 1.0)
        eta = elapsed * (1 - frac) / frac if frac > 0 else math.nan
        bar = '#' * int(self.width * frac) + '.' * (self.width - int(self.width * frac))
        line = (f'[{bar}] {frac * 100:5.1f}% {elapsed:6.1f}s elapsed, ETA '
                f'{eta:6.1f}s  {note}' if math.isfinite(eta) else
                f'[{bar}] {frac * 100:5.1f}% {elapsed:6.1f}s elapsed  {note}')
        self.stream.write(('\r' + line.ljust(110)) if self.tty else line + '\n')
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


class OracleCache:
    """Oracle verdicts keyed by world hash, persisted as JSONL.

    Only records of this grid pitch, margin and oracle version
    (:data:`ellipse_nav.benchmark.oracle.VERSION`) are used; others are recomputed.
    """

    def __init__(self, path: Path | None, h: float, margin: float):
        self.path, self.h, self.margin = path, h, margin
        self.batch = 50
        self.table: dict = {}
        if path is not None and path.exists():
            for line in path.read_text().splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue   # a torn last line after an interrupted run
                if rec.get('h') == h and rec.get('margin') == margin \
                        and rec.get('version', 1) == _oracle.VERSION:
                    self.table[rec['digest']] = rec
        self.seconds = 0.0

    def missing(self, worlds: list) -> list[int]:
        """Indices of the ``worlds`` without a stored verdict."""
        return [i for i, w in enumerate(worlds) if digest(w) not in self.table]

    def add(self, worlds: list, results: list) -> None:
        """Store (and append to the file) the oracle ``results`` of ``worlds``."""
        lines = []
        for world, res in zip(worlds, results):
            rec = {'digest': digest(world), 'h': self.h, 'margin': self.margin,
                   'version': _oracle.VERSION, **dataclasses.asdict(res)}
            rec['shortest'] = _num(rec['shortest'])
            self.table[rec['digest']] = rec
            lines.append(json.dumps(rec))
        if lines and self.path is not None:
            with self.path.open('a') as f:
                f.write('\n'.join(lines) + '\n')

    def get(self, worlds: list) -> list:
        """Verdicts for ``worlds`` (computing and storing the missing ones)."""
        todo = self.missing(worlds)
        if todo:
            tic = time.perf_counter()
            fresh = solve_oracle([worlds[i] for i in todo], self.h, self.margin, self.batch)
            self.seconds += time.perf_counter() - tic
            self.add([worlds[i] for i in todo], fresh)
        return [self.table[digest(w)] for w in worlds]


def batch_scaling(sizes: list[int], t_max: float, seed: int = 0,
                  name: str = 'elliptic') -> list[tuple[int, float, int, int]]:
    """Time ``t_max`` simulated seconds of the first N survey worlds, for each N in ``sizes``.

    The survey's cost per batch step is a fixed part (numpy calls whatever
    the batch size) plus a part per running world; this measures both. A
    short run of one world first warms the code up (imports, caches).

    Parameters
    ----------
    sizes : list of int
        Batch sizes N (> 0).
    t_max : float
        Simulated time per batch [s].
    seed : int
        Seed of the worlds (``survey_worlds``) and of the perception noise.
    name : str
        Method (``make_method``).

    Returns
    -------
    list of (N, wall [s], batch steps, robot steps)
    """
    from ellipse_nav.benchmark.worlds import survey_worlds
    worlds = list(survey_worlds(max(sizes), seed))
    simulate(worlds[:1], make_method(name), t_max=0.1, seed=seed)      # warm-up, not timed
    rows = []
    for n in sizes:
        tic = time.perf_counter()
        res = simulate(worlds[:n], make_method(name), t_max=t_max, seed=seed)
        rows.append((n, time.perf_counter() - tic, int(res.steps.max()), int(res.steps.sum())))
    return rows


def fit_step_cost(rows: list[tuple[int, float, int, int]]) -> tuple[float, float]:
    """Least-squares ``wall per batch step = fixed + per_world x running worlds``.

    Parameters
    ----------
    rows : list of (N, wall [s], batch steps, robot steps)
        As :func:`batch_scaling` returns them; the running worlds of a row
        are its robot steps over its batch steps.

    Returns
    -------
    (fixed, per_world) : tuple of float
        [s per batch step], [s per running world and batch step].

    Raises
    ------
    ValueError
        If fewer than two different numbers of running worlds are given.
    """
    worlds = np.array([r[3] / r[2] for r in rows])
    if np.unique(worlds).size < 2:
        raise ValueError('the fit needs at least two different batch sizes')
    per_step = np.array([r[1] / r[2] for r in rows])
    design = np.stack([np.ones_like(worlds), worlds], -1)
    (fixed, per_world), *_ = np.linalg.lstsq(design, per_step, rcond=None)
    return float(fixed), float(per_world)


def solve_oracle(worlds: list, h: float, margin: float, batch: int = 50) -> list:
    """The oracle's verdicts, ``batch`` worlds at a time (bounded grid memory)."""
    out = []
    for k in range(0, len(worlds), batch):
        out += _oracle.solve(worlds[k:k + batch], h=h, margin=margin)
    return out


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def classify(sim_outcome: str, oracle_status: str) -> str:
    """Final outcome: a non-collision failure in a proven unsolvable world is ``no_path``."""
    if oracle_status == 'no_path' and sim_outcome not in ('reached', 'collision'):
        return 'no_path'
    return sim_outcome


@dataclasses.dataclass
class MethodTotals:
    """Streaming totals of one method (for the speed report)."""

    wall: float = 0.0
    robot_steps: int = 0
    sim_seconds: float = 0.0
    batch_steps: int = 0


_WORKER_QUEUE = None
"""Progress queue of a worker process (set by its initializer)."""


PARENT_CHECK = 0.5
"""How often a worker checks that the survey process still runs [s]."""


def _init_worker(progress_queue, parent: int) -> None:
    """Keep the progress queue; exit as soon as the survey process ``parent`` is gone.

    The queue's unsent messages are dropped when the worker exits instead of
    being waited for: a parent that stopped reading (Ctrl-C, a failed write)
    would otherwise leave the worker's exit blocked on a full pipe and the
    pool's shutdown hung. At a normal end nothing is lost (a batch's return
    value holds every run it sent); after Ctrl-C those runs are lost, as
    the interrupt message's count of what the file holds says.
    """
    global _WORKER_QUEUE
    _WORKER_QUEUE = progress_queue
    progress_queue.cancel_join_thread()
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True,
                     name='exit-with-parent').start()


def _exit_with_parent(parent: int) -> None:
    """Exit this worker when its parent dies (a killed survey must not leave its batches running).

    A running batch cannot be cancelled through the pool, and a parent
    killed by a signal never shuts it down: without this, its workers keep
    computing for minutes, orphaned.
    """
    while os.getppid() == parent:
        time.sleep(PARENT_CHECK)
    os._exit(1)


def _simulate_batch(batch: list, name: str, options: SurveyOptions, task: tuple | int = 0,
                    report: Callable | None = None, sink: Callable | None = None) -> tuple:
    """Run method ``name`` on ``batch``.

    Returns (metrics per world, robot steps, batch steps, peak kB, paths): the
    last maps the batch index of each world not reached to its path, shape
    (T, 3) float32 ``(x, y, mode)``.

    Progress (worlds ended) goes to ``report(task, n)``, and the runs that
    have ended, as soon as ``simulate`` passes them on (about every 5 s of
    simulated time), to ``sink(task, [(batch index, metrics, path or
    None), ...])``; in a worker both go to its queue (``task`` is then
    ``(call, batch)``, so the parent can drop late messages).
    """
    if _WORKER_QUEUE is not None and report is None:
        report = lambda k, n: _WORKER_QUEUE.put((k, 'progress', n))    # noqa: E731
        sink = lambda k, items: _WORKER_QUEUE.put((k, 'ended', items))  # noqa: E731

    def cb(t, n_running, n_worlds):
        if report is not None:
            report(task, n_worlds - n_running)

    def ended(idx, res):
        if sink is not None:
            sink(task, [(int(i), m, res.paths[j] if m['outcome'] != 'reached' else None)
                        for j, (i, m) in enumerate(zip(idx, map(res.metrics, range(len(idx)))))])
    res = simulate(batch, make_method(name, replan=options.replan, robot=options.robot),
                   dt=options.dt,
                   t_max=options.t_max, stuck_time=options.stuck_time,
                   stuck_roam=options.stuck_roam,
                   perception=options.perception, noise=tuple(options.noise), seed=options.seed,
                   progress=cb, path_every=PATH_EVERY, on_end=ended)
    metrics = [res.metrics(i) for i in range(len(batch))]
    paths = {i: res.paths[i] for i, m in enumerate(metrics) if m['outcome'] != 'reached'}
    return (metrics, int(res.steps.sum()), int(res.steps.max()) if len(batch) else 0,
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, paths)


def _oracle_batch(batch: list, options: SurveyOptions) -> tuple:
    """The oracle on ``batch`` in a worker; returns (verdicts, seconds)."""
    tic = time.perf_counter()
    return solve_oracle(batch, options.oracle_h, options.margin), time.perf_counter() - tic


def _split(chunk: list, parts: int) -> list[list]:
    """``chunk`` in ``parts`` contiguous, nearly equal batches (none empty)."""
    parts = max(1, min(parts, len(chunk)))
    bounds = np.linspace(0, len(chunk), parts + 1).round().astype(int)
    return [chunk[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


class _Runner:
    """Runs one method on one chunk, in this process or split over a worker pool."""

    def __init__(self, options: SurveyOptions, bar: Progress | None):
        self.options, self.bar = options, bar
        self.pool = None
        self.queue = None
        self.calls = 0
        self.peak_kb = 0
        if options.jobs > 1:
            ctx = multiprocessing.get_context('spawn')    # no fork of a process with threads
            self.queue = ctx.Queue()                     # handed to the workers at start
            self.pool = ProcessPoolExecutor(options.jobs, mp_context=ctx,
                                            initializer=_init_worker,
                                            initargs=(self.queue, os.getpid()))

    def close(self, cancel: bool = False) -> None:
        """Stop the workers (``cancel``: drop batches not started yet) and the queue."""
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=cancel)
        if self.queue is not None:
            self.queue.close()
            self.queue.join_thread()

    def oracle(self, cache: OracleCache, chunk: list) -> list:
        """Verdicts for ``chunk``, the missing ones computed over the pool."""
        if self.pool is None:
            return cache.get(chunk)
        todo = cache.missing(chunk)
        if todo:
            worlds = [chunk[i] for i in todo]
            batches = _split(worlds, self.options.jobs)
            results = list(self.pool.map(_oracle_batch, batches,
                                         [self.options] * len(batches)))
            cache.seconds += max(sec for _, sec in results)
            cache.add(worlds, [v for verdicts, _ in results for v in verdicts])
        return cache.get(chunk)

    def simulate(self, chunk: list, name: str, base: float, write: Callable) -> tuple:
        """Run ``name`` on ``chunk``; return ``(robot steps, batch steps)``.

        ``write(i, metrics, path)`` gets each world's run (chunk index ``i``,
        ``path`` None where it reached) as soon as it is known: when the
        simulation passes its ended worlds on, and at the latest when its
        batch returns (``write`` must ignore a second call for the same ``i``).
        """
        def show(done):
            if self.bar:
                self.bar.show(base + done, f'{name}: {int(done)} of {len(chunk)} worlds ended')
        if self.pool is None:
            out = [_simulate_batch(chunk, name, self.options, report=lambda _task, n: show(n),
                                   sink=lambda _task, items: [write(*it) for it in items])]
            starts = [0]
        else:
            out, starts = self._pooled(chunk, name, show, write)
        for start, (metrics, _steps, _batch, _kb, paths) in zip(starts, out):
            for i, m in enumerate(metrics):
                write(int(start) + i, m, paths.get(i))
        self.peak_kb = max([self.peak_kb] + [r[3] for r in out])
        return sum(r[1] for r in out), max(r[2] for r in out)

    def _pooled(self, chunk: list, name: str, show: Callable, write: Callable) -> tuple:
        """``chunk`` over the pool: the batches' returns in order and their chunk offsets."""
        batches = _split(chunk, self.options.jobs)
        starts = np.cumsum([0] + [len(b) for b in batches])
        self.calls += 1                 # a late message of an earlier call must not count here
        futures = {self.pool.submit(_simulate_batch, b, name, self.options, (self.calls, k)): k
                   for k, b in enumerate(batches)}
        ended = [0] * len(batches)
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            while True:
                try:
                    (call, task), kind, payload = self.queue.get_nowait()
                except _queue.Empty:
                    break
                if call != self.calls:
                    continue
                if kind == 'progress':
                    ended[task] = max(ended[task], payload)
                else:
                    for i, m, path in payload:
                        write(int(starts[task]) + i, m, path)
            show(sum(ended))
        return [f.result() for f in sorted(futures, key=futures.get)], starts[:-1]


class _Writer:
    """Appends one method's runs of one chunk to ``results.jsonl``, each once, as they end."""

    def __init__(self, stream: TextIO, out_dir: Path, options: SurveyOptions, name: str,
                 chunk: list, verdicts: list, first: int, world_files: Callable | None):
        self.stream, self.out_dir, self.options, self.name = stream, out_dir, options, name
        self.chunk, self.verdicts, self.first, self.world_files = chunk, verdicts, first, world_files
        self.done: set = set()

    def __call__(self, i: int, metrics: dict, path: np.ndarray | None) -> None:
        """Write the run of chunk world ``i`` (its failed ``path`` to ``paths/``), unless done."""
        if i in self.done:
            return
        self.done.add(i)
        world, verdict = self.chunk[i], self.verdicts[i]
        rec = _record(world, self.name, self.options, metrics, verdict)
        if path is not None:
            rec['path_file'] = _save_path(self.out_dir, self.name, self.first + i, world, path)
        self.stream.write(_world_line(world, verdict, [rec], self.world_files, self.first + i)
                          + '\n')
        self.stream.flush()


def _save_path(out_dir: Path, name: str, index: int, world, path: np.ndarray) -> str:
    """Write one failed run's path as ``paths/METHOD/NNNNN-WORLD.npy``.

    Parameters
    ----------
    out_dir : pathlib.Path
    name : str
        Method.
    index : int
        The world's place in the survey (keeps equal world names apart).
    world : World
    path : numpy.ndarray, shape (T, 3)
        float32 rows ``(x, y, mode)`` [m, m, mode code].

    Returns
    -------
    str
        The file name relative to ``out_dir``.
    """
    safe = ''.join(ch if ch.isalnum() or ch in '-_.' else '_' for ch in world.name)
    rel = f'paths/{name}/{index:05d}-{safe}.npy'
    np.save(out_dir / rel, path)
    return rel


def _record(world, name: str, options: SurveyOptions, m: dict, verdict: dict) -> dict:
    """One method's record of one world."""
    shortest = verdict['shortest']
    rec = {'world': world.name, 'method': name, 'perception': options.perception,
           'sim_outcome': m['outcome'], 'outcome': classify(m['outcome'], verdict['status'])}
    rec.update({k: m[k] for k in ('time', 'path_length', 'min_clearance', 'curvature_integral',
                                  'angular_acceleration_integral', 'compute_time_per_step',
                                  'steps')})
    rec['shortest'] = shortest
    rec['path_ratio'] = (m['path_length'] / shortest
                         if m['outcome'] == 'reached' and shortest else None)
    return rec


def _world_line(world, verdict: dict, recs: list, world_files: Callable | None,
                index: int) -> str:
    """The JSONL line of world ``index`` of the run with the records ``recs`` (methods)."""
    aspect = (_num(np.mean(world.obstacles[:, 3] / world.obstacles[:, 2]))
              if world.n_obstacles else None)
    return json.dumps({'index': index, 'world': world.name,
                       'file': world_files(world) if world_files else None,
                       'n_obstacles': int(world.n_obstacles), 'mean_aspect': aspect,
                       'oracle': {k: verdict[k] for k in ('status', 'margin_status', 'shortest',
                                                          'straight', 'grid')},
                       'methods': {r['method']: {k: r[k] for k in FIELDS + ('path_file',)
                                                 if k in r} for r in recs}})


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run`; ``str()`` says what its directory kept."""


def run(worlds: Iterable, options: SurveyOptions, out_dir: Path, *, n_total: int,
        progress: bool = True, world_files: Callable | None = None,
        stream: TextIO = sys.stderr, meta: dict | None = None) -> dict:
    """Run every method on every world, streaming to ``out_dir/results.jsonl``.

    Each run is appended as one line (:func:`iter_jsonl` merges a world's
    lines) soon after its world ends, so an interrupted run keeps the runs
    received by then.

    Parameters
    ----------
    worlds : iterable of World
        Consumed lazily, ``options.chunk`` at a time.
    options : SurveyOptions
        ``options.jobs > 1`` runs each chunk over that many worker processes.
        Checked (:meth:`SurveyOptions.check`) before ``out_dir`` is touched.
    out_dir : pathlib.Path
    n_total : int
        Number of worlds (for the progress bar).
    world_files : callable(World) -> str, optional
        File name recorded for each world (for replay).
    meta : dict, optional
        Written first, as the line ``{"meta": ...}`` (:func:`read_meta`), so
        that the results of an interrupted run can still be reported on.

    Returns
    -------
    dict
        Timing: per method wall time, robot steps, simulated seconds,
        the oracle time, the peak RSS of this process and of the largest
        worker, the number of jobs.

    Raises
    ------
    Interrupted
        On Ctrl-C once the former results are gone, saying what ``out_dir`` kept.
    """
    options.check()                  # a bad option must not cost the former results in out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    jsonl = out_dir / 'results.jsonl'
    jsonl.write_text('' if meta is None else json.dumps({'meta': meta}) + '\n')
    # a former run's results and paths would be mistaken for these
    (out_dir / 'results.json').unlink(missing_ok=True)
    if (out_dir / 'paths').exists():
        shutil.rmtree(out_dir / 'paths')
    for name in options.methods:
        (out_dir / 'paths' / name).mkdir(parents=True)
    cache = OracleCache(out_dir / 'oracle_cache.jsonl', options.oracle_h, options.margin)
    totals = {m: MethodTotals() for m in options.methods}
    bar = Progress(n_total * len(options.methods), stream) if progress else None
    runner = _Runner(options, bar)
    tic_all = time.perf_counter()
    try:
        with jsonl.open('a') as f:
            _run_chunks(worlds, options, out_dir, f, cache, runner, totals, world_files)
    except BaseException as exc:
        runner.close(cancel=True)
        if isinstance(exc, KeyboardInterrupt) and not isinstance(exc, Interrupted):
            raise Interrupted(kept(out_dir, options.methods)) from None
        raise
    runner.close()
    if bar:
        bar.close()
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {'wall': time.perf_counter() - tic_all, 'oracle_wall': cache.seconds,
            'peak_rss_mb': peak_kb / 1024.0, 'worker_peak_rss_mb': runner.peak_kb / 1024.0
            if options.jobs > 1 else None, 'jobs': options.jobs,
            'methods': {m: dataclasses.asdict(t) for m, t in totals.items()}}


def _run_chunks(worlds: Iterable, options: SurveyOptions, out_dir: Path, f: TextIO,
                cache: OracleCache, runner: _Runner, totals: dict,
                world_files: Callable | None) -> None:
    """The chunk loop of :func:`run`: oracle, then each method, its runs written to ``f``."""
    done = 0
    first = 0                                    # survey index of the chunk's first world
    for chunk in chunks(worlds, options.chunk):
        if runner.bar:
            runner.bar.show(done, f'oracle on {len(chunk)} worlds', force=True)
        verdicts = runner.oracle(cache, chunk)
        for name in options.methods:
            tic = time.perf_counter()
            write = _Writer(f, out_dir, options, name, chunk, verdicts, first, world_files)
            steps, batch_steps = runner.simulate(chunk, name, done, write)
            tot = totals[name]
            tot.wall += time.perf_counter() - tic
            tot.robot_steps += steps
            tot.sim_seconds += steps * options.dt
            tot.batch_steps += batch_steps
            done += len(chunk)
            if runner.bar:
                runner.bar.show(done, f'{name} done', force=True)
        first += len(chunk)


def read_meta(path: Path) -> dict | None:
    """The ``{"meta": ...}`` first line of a ``results.jsonl`` (None: none there)."""
    with path.open() as f:
        line = f.readline()
    try:
        rec = json.loads(line)
    except json.JSONDecodeError:
        return None
    return rec.get('meta') if isinstance(rec, dict) else None


def _lines(path: Path) -> Iterator[dict]:
    """The JSON lines of ``path``, the meta line left out; a torn last line is dropped.

    Raises
    ------
    ValueError
        A line before the last is not JSON.
    """
    torn = None
    with path.open() as f:
        for number, line in enumerate(f, start=1):
            if torn is not None:
                raise ValueError(f'{path}: line {torn} is not JSON')
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                torn = number          # only the last line may be torn (a killed run)
                continue
            if 'meta' not in rec:
                yield rec


def iter_jsonl(path: Path, methods: Iterable[str] | None = None) -> Iterator[dict]:
    """Stream the per-world records of a ``results.jsonl``, in world order.

    A world's runs are lines of their own (with ``index``, its place in the
    run), merged here; a world is yielded as soon as it has a run of every
    one of ``methods`` and every world before it is out, so memory holds
    about one chunk. Worlds without every method (an interrupted run), and
    all worlds when ``methods`` is None, come at the end, still in order.
    Lines without ``index`` (files written before runs were streamed) are
    whole worlds and are yielded as they come.
    """
    want = None if methods is None else list(methods)
    pending: dict = {}
    nxt = 0
    for rec in _lines(path):
        if 'index' not in rec:
            yield rec
            continue
        have = pending.setdefault(rec['index'], {**rec, 'methods': {}})
        have['methods'].update(rec['methods'])
        while want is not None and nxt in pending and set(want) <= set(pending[nxt]['methods']):
            world = pending.pop(nxt)
            yield {**world, 'methods': {m: world['methods'][m] for m in want}}
            nxt += 1
    for i in sorted(pending):
        world = pending.pop(i)
        order = want or list(world['methods'])
        yield {**world, 'methods': {m: world['methods'][m] for m in order
                                    if m in world['methods']}}


def kept(out_dir: Path, methods: Iterable[str]) -> str:
    """What ``out_dir/results.jsonl`` holds, in words (for the interrupt message)."""
    methods = list(methods)
    runs = worlds = whole = 0
    for rec in iter_jsonl(out_dir / 'results.jsonl', methods):
        worlds += 1
        runs += len(rec['methods'])
        whole += set(methods) <= set(rec['methods'])
    if runs == 0:
        return (f'no run had ended before the interrupt: {out_dir / "results.jsonl"} holds '
                f'none and results.json was not written; there is nothing to report on')
    return (f'{out_dir / "results.jsonl"} keeps the {runs} runs received before the '
            f'interrupt, in {worlds} worlds ({whole} with all {len(methods)} methods), and {out_dir / "paths"} the '
            f'paths of those that failed; results.json was not written: `benchmark report '
            f'{out_dir}` reports on what is there')


_OUTCOMES = ('reached', 'collision', 'left_arena', 'stuck', 'timeout', 'no_path')
_REACHED_METRICS = (('ratio', 'path_ratio'), ('curvature', 'curvature_integral'),
                    ('angacc', 'angular_acceleration_integral'), ('time', 'time'))


def summarise(records: Iterable[dict], methods: Iterable[str]) -> dict:
    """Streaming summary: outcome counts, success rates, means of the metrics."""
    methods = list(methods)
    s = {m: {'all': dict.fromkeys(_OUTCOMES, 0), 'solvable': dict.fromkeys(_OUTCOMES, 0),
             'ratio': [], 'clearance': [], 'curvature': [], 'angacc': [], 'time': [],
             'compute': [], 'tight_fail': 0} for m in methods}
    n = {'worlds': 0, 'path': 0, 'no_path': 0, 'marginal': 0, 'moving': 0, 'tight': 0}
    for rec in records:
        n['worlds'] += 1
        status = rec['oracle']['status']
        n[status] = n.get(status, 0) + 1
        tight = status == 'path' and rec['oracle']['margin_status'] != 'path'
        n['tight'] += tight
        for m in methods:
            if rec['methods'].get(m) is not None:
                _count(s[m], rec['methods'][m], status, tight)
    return {'counts': n, 'methods': {m: _method_summary(agg) for m, agg in s.items()}}


def _count(agg: dict, r: dict, status: str, tight: bool) -> None:
    """Add one method's result ``r`` in a world of oracle ``status`` to its tallies ``agg``."""
    agg['all'][r['outcome']] += 1
    if status == 'path':
        agg['solvable'][r['outcome']] += 1
        agg['tight_fail'] += tight and r['outcome'] != 'reached'
    if r['outcome'] == 'reached':
        for key, field in _REACHED_METRICS:
            if r[field] is not None:
                agg[key].append(r[field])
    if r['min_clearance'] is not None:
        agg['clearance'].append(r['min_clearance'])
    if r['compute_time_per_step'] is not None:
        agg['compute'].append(r['compute_time_per_step'])


def _method_summary(agg: dict) -> dict:
    """One method's rates and metric statistics from its tallies (None where nothing counts)."""
    total = sum(agg['all'].values())
    solv = sum(agg['solvable'].values())
    ratio = np.array(agg['ratio'])

    def stat(f, xs) -> float | None:
        """``f(xs)`` as a float, None for no values."""
        return float(f(xs)) if len(xs) else None
    return {
        'outcomes_all': agg['all'], 'outcomes_solvable': agg['solvable'],
        'success_all': agg['all']['reached'] / total if total else None,
        'success_solvable': agg['solvable']['reached'] / solv if solv else None,
        'collisions': agg['all']['collision'],
        'failures_in_tight_worlds': agg['tight_fail'],
        'path_ratio_mean': stat(np.mean, ratio),
        'path_ratio_median': stat(np.median, ratio),
        'path_ratio_p90': stat(lambda x: np.percentile(x, 90), ratio),
        'min_clearance': stat(np.min, agg['clearance']),
        'curvature_median': stat(np.median, agg['curvature']),
        'angacc_median': stat(np.median, agg['angacc']),
        'time_mean': stat(np.mean, agg['time']),
        'compute_per_step_mean': stat(np.mean, agg['compute']),
    }


def assemble(out_dir: Path, meta: dict) -> Path:
    """Write ``results.json`` (meta, summary, per-world records) from the JSONL, streaming."""
    jsonl = out_dir / 'results.jsonl'
    methods = meta['options']['methods']
    summary = summarise(iter_jsonl(jsonl, methods), methods)
    path = out_dir / 'results.json'
    part = out_dir / 'results.json.part'          # no torn results.json after a Ctrl-C here
    with part.open('w') as f:
        f.write('{\n"meta": ' + json.dumps(meta, indent=1) + ',\n"summary": '
                + json.dumps(summary, indent=1) + ',\n"worlds": [\n')
        first = True
        for rec in iter_jsonl(jsonl, methods):
            f.write(('' if first else ',\n') + json.dumps(rec))
            first = False
        f.write('\n]\n}\n')
    os.replace(part, path)
    return path
