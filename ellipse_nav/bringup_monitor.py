"""The mission monitor of ``bringup --until-goal`` / ``--record``.

A small rclpy node, spun in a thread of the ``bringup`` process with its own
context (no signal handlers: bringup owns SIGINT/SIGTERM). It listens to
``nav/mode`` (the navigator's own verdict: ``reached``), and in simulation to
the ground truth ``sim/pose`` and ``sim/obstacles`` of ``fake_khepera`` to
measure path length and clearance and to detect collisions (robot disc
touching a true obstacle, Eberly distance, within :data:`COLLISION_TOLERANCE`)
and ``left_arena`` (the disc touching a side of the world's arena, where
``fake_khepera`` holds it, as the benchmark's simulator names a run whose disc
crosses one). It also collects ``nav/step_time``, the controller's own
time per step, for the summary's ``step_ms``. With ``--record`` it streams
``trajectory.csv``, ``modes.csv`` and ``steps.csv`` as the mission goes (new
samples every second) and writes the plots at the end.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import threading
import time
from array import array
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64, String
from visualization_msgs.msg import MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import ellipse as ell

COLLISION_TOLERANCE = 0.003
"""[m] fake_khepera stops the robot's disc at the obstacle within one arena step
(0.3 m/s x 10 ms), so a contact shows as a clearance this small, not as a negative one."""

SAMPLE_EVERY = 2
"""Clearance and the record use every 2nd truth sample: at 0.3 m/s that is 6 mm apart,
and a contact lasts (the fake holds the disc at the obstacle), so none is missed."""

CSV_FIELDS = ('t', 'x', 'y', 'theta', 'est_x', 'est_y', 'est_theta', 'mode',
              'v_cmd', 'w_cmd', 'v1', 'v2', 'clearance')

FLUSH_PERIOD = 1.0
"""[s] how often ``--record`` appends the new samples to its CSV files: a bringup killed
outright loses at most about this much (a power cut also what the system had not yet
written to the disk; the monitor's thread does not wait for the disk)."""

RECORD_FILES = {'rows': ('trajectory.csv', CSV_FIELDS), 'modes': ('modes.csv', ('t', 'mode')),
                'steps': ('steps.csv', ('t', 'step_time'))}
"""The record's files: key, file name, header."""


def csv_text(rows: Sequence[Sequence[Any]]) -> str:
    """``rows`` as CSV text (one string, so a file gets it in one write)."""
    out = io.StringIO()
    csv.writer(out).writerows(rows)
    return out.getvalue()


class CsvStream:
    """One CSV file written as the mission goes: header at once, new rows on each write.

    Parameters
    ----------
    path : pathlib.Path
        Created (truncated) at once.
    header : sequence of str
        Column names.
    """

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.written = 0
        self._put(csv_text([header]))

    def _put(self, text: str) -> None:
        data = text.encode('utf-8')
        while data:                     # a regular file takes it in one go; a short write, loop
            data = data[os.write(self._fd, data):]

    def write(self, rows: Sequence[Sequence[Any]]) -> None:
        """Append ``rows`` (one write); ``written`` counts the rows so far.

        Raises OSError (disk full, ...); ``written`` then counts only what was
        written before.
        """
        if len(rows):
            self._put(csv_text(rows))
            self.written += len(rows)

    def intact(self) -> bool:
        """Is the file still at ``path`` (not removed or replaced since it was opened)?"""
        try:
            mine, there = os.fstat(self._fd), os.stat(self.path)
        except OSError:
            return False
        return mine.st_nlink > 0 and (mine.st_dev, mine.st_ino) == (there.st_dev, there.st_ino)

    def close(self) -> None:
        """Close the file (writing nothing more)."""
        os.close(self._fd)


def write_whole(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Write a CSV file whole, through a temporary file of its own renamed over ``path``.

    Raises OSError; the temporary file is removed then.
    """
    import tempfile
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=path.name + '.', suffix='.tmp', dir=path.parent)
    try:
        with open(fd, 'w', newline='', encoding='utf-8') as stream:
            stream.write(csv_text([header, *rows]))
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


MAX_STEP_SAMPLES = 1_000_000
"""Step times kept (16 MB; 4 hours at the 65 Hz a step follows each pose and the timer);
later ones are counted as ``dropped`` in the summary, not kept."""


def step_stats(seconds: Sequence[float], dropped: int = 0) -> dict[str, float | int] | None:
    """p50, p99 and max [ms] and the count of step times given in seconds; None if none.

    Percentiles are numpy's default (linear interpolation between samples).
    ``dropped`` (steps received past :data:`MAX_STEP_SAMPLES`) is reported as given.
    """
    ms = np.array(seconds, dtype=float) * 1e3     # a copy: no view may pin an array('d')
    if not ms.size:
        return None
    p50, p99 = np.percentile(ms, [50.0, 99.0])
    return {'p50': round(float(p50), 3), 'p99': round(float(p99), 3),
            'max': round(float(ms.max()), 3), 'n': int(ms.size), 'dropped': int(dropped)}


class MonitorNode(Node):
    """Collects the mission's truth and telemetry."""

    def __init__(self, ns: str, context: rclpy.Context, world: Any, sim: bool) -> None:
        super().__init__('bringup_monitor', namespace=ns, context=context)
        self.lock = threading.Lock()
        self.sim = sim
        self.robot_radius = float(world.robot_radius) if world is not None else 0.065
        self.arena = np.asarray(world.arena, dtype=float) if world is not None else None
        self.obstacles = np.asarray(world.obstacles, dtype=float).reshape(-1, 5) \
            if world is not None else np.zeros((0, 5))
        self.velocities = np.asarray(world.velocities, dtype=float).reshape(-1, 2) \
            if world is not None else np.zeros((0, 2))
        self.have_sim_obstacles = False
        self.mode = 'idle'
        self.modes_seen: list[tuple[float, str]] = []
        self.estimate = np.full(3, np.nan)
        self.cmd = np.zeros(2)
        self.v1 = math.nan
        self.v2 = math.nan
        self.rows: list[tuple] = []
        self.step_t = array('d')          # arrival [s] of each nav/step_time
        self.step_s = array('d')          # the controller's step [s]
        self.steps_dropped = 0
        self.steps_closed = False         # the summary is out: later steps are not the mission's
        self.path_length = 0.0
        self.min_clearance = math.inf
        self.last_truth: np.ndarray | None = None
        self._count = 0
        self.t0 = time.monotonic()
        self.moving_since: float | None = None
        self.reached_at: float | None = None
        self.collided_at: float | None = None
        self.left_at: float | None = None
        self.streams: dict[str, CsvStream] = {}
        self.stream_error: OSError | None = None
        self.record_lock = threading.Lock()
        self.create_timer(FLUSH_PERIOD, self.flush)
        self.create_subscription(String, 'nav/mode', self._on_mode, qos.EVENTS)
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos.SENSOR)
        self.create_subscription(Twist, 'cmd_vel', self._on_cmd, qos.PROBE)
        self.create_subscription(Float64, 'nav/lyapunov/attraction', self._on_v1, qos.PROBE)
        self.create_subscription(Float64, 'nav/lyapunov/avoidance', self._on_v2, qos.PROBE)
        self.create_subscription(Float64, 'nav/step_time', self._on_step, qos.RECORD)  # none lost
        self.perceived_raw: bytes | None = None
        if sim:
            self.create_subscription(PoseStamped, 'sim/pose', self._on_truth, qos.SENSOR)
            self.create_subscription(MarkerArray, 'sim/obstacles', self._on_sim_obstacles,
                                     qos.LATCHED)
        else:   # no truth on the robot: the plot draws what the estimator saw last
            self.create_subscription(MarkerArray, 'obstacles', self._on_perceived, qos.LATCHED,
                                     raw=True)

    def now(self) -> float:
        """Seconds since the monitor started [s]."""
        return time.monotonic() - self.t0

    def record_to(self, directory: Path) -> None:
        """From now on, stream the record into ``trajectory.csv``, ``modes.csv``, ``steps.csv``.

        Raises OSError if the directory or the files cannot be made.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        streams = {}
        try:
            for key, (name, header) in RECORD_FILES.items():
                streams[key] = CsvStream(directory / name, header)
        except OSError:
            for stream in streams.values():
                stream.close()
            raise
        self.streams = streams

    def _record_tables(self, since: dict[str, int] | None = None) -> dict[str, list]:
        """The record's rows by file key, from row ``since[key]`` on (all without ``since``)."""
        since = since or {}
        with self.lock:
            first = {k: since.get(k, 0) for k in RECORD_FILES}
            return {'rows': self.rows[first['rows']:],
                    'modes': self.modes_seen[first['modes']:],
                    'steps': list(zip(self.step_t[first['steps']:],
                                      self.step_s[first['steps']:]))}

    def flush(self) -> None:
        """Append what came since the last flush to the CSV files (none if not recording).

        A write that fails (disk full, ...) ends the streaming with one error
        in the log; the mission goes on, and :meth:`close_record` writes the
        files whole from memory.
        """
        if not self.streams or self.stream_error is not None:
            return
        with self.record_lock:          # close_record (main thread) waits for a write
            # copied under the lock, written outside it: a callback never waits for the file
            new = self._record_tables({k: s.written for k, s in self.streams.items()})
            for key, stream in self.streams.items():
                try:
                    stream.write(new[key])
                except OSError as exc:
                    self.stream_error = exc
                    print(f'[bringup] --record: writing {stream.path} failed ({exc}); the '
                          f'record is kept in memory and written at the end', file=sys.stderr,
                          flush=True)     # also from the final flush, after the node is gone
                    return

    def close_record(self, directory: Path) -> None:
        """Finish the files: append the rest, or write them whole; close the streams.

        Streams that never failed, on files still in place, get the rest
        appended. Otherwise (a failed write, a file or directory removed
        during the run, no streaming at all) each file is written whole from
        memory through a temporary file. Raises the first OSError, after
        trying every file.
        """
        with self.record_lock:
            streams, self.streams = self.streams, {}
        healthy = bool(streams) and self.stream_error is None \
            and all(s.intact() for s in streams.values())
        if healthy:
            self.streams = streams
            self.flush()
            self.streams = {}
            healthy = self.stream_error is None
        for stream in streams.values():
            try:
                stream.close()
            except OSError:
                pass
        if healthy:
            return
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tables, errors = self._record_tables(), []
        for key, (name, header) in RECORD_FILES.items():
            try:
                write_whole(directory / name, header, tables[key])
            except OSError as exc:
                errors.append(exc)
        if errors:
            raise errors[0]

    def _on_mode(self, msg: String) -> None:
        with self.lock:
            if msg.data != self.mode:
                self.modes_seen.append((self.now(), msg.data))
            self.mode = msg.data
            if msg.data != 'avoidance':
                self.v2 = math.nan       # the next avoidance phase starts without the last V2
            if msg.data in ('attraction', 'avoidance') and self.moving_since is None:
                self.moving_since = self.now()
            if msg.data == 'reached' and self.reached_at is None and self.moving_since is not None:
                self.reached_at = self.now()
            if not self.sim:
                self._sample(self.estimate)

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            pose = conversions.pose_stamped_to_array(msg)
        except ValueError:
            return
        with self.lock:
            self.estimate = pose
            if not self.sim:
                self._sample(pose)

    def _on_cmd(self, msg: Twist) -> None:
        with self.lock:
            self.cmd = conversions.twist_to_array(msg)

    def _on_v1(self, msg: Float64) -> None:
        self.v1 = float(msg.data)

    def _on_v2(self, msg: Float64) -> None:
        with self.lock:
            if self.mode == 'avoidance':   # a late V2 of the last phase must not open the next
                self.v2 = float(msg.data)

    def _on_step(self, msg: Float64) -> None:
        value = float(msg.data)
        if not (math.isfinite(value) and value >= 0.0):
            return
        with self.lock:
            if self.steps_closed:
                return
            if len(self.step_s) >= MAX_STEP_SAMPLES:
                self.steps_dropped += 1
                return
            self.step_t.append(self.now())
            self.step_s.append(value)

    def _on_perceived(self, raw: bytes) -> None:
        self.perceived_raw = raw           # kept as bytes: read once, for the plot

    def _on_sim_obstacles(self, msg: MarkerArray) -> None:
        ellipses, _ = conversions.marker_array_to_ellipses(msg)
        with self.lock:
            self.obstacles = ellipses
            self.velocities = np.zeros((len(ellipses), 2))
            self.have_sim_obstacles = True

    def _on_truth(self, msg: PoseStamped) -> None:
        try:
            pose = conversions.pose_stamped_to_array(msg)
        except ValueError:
            return
        with self.lock:
            self._sample(pose)

    def _sample(self, pose: np.ndarray) -> None:
        if not np.all(np.isfinite(pose)):
            return
        t = self.now()
        if self.last_truth is not None:
            self.path_length += float(np.hypot(*(pose[:2] - self.last_truth[:2])))
        self.last_truth = pose
        self._count += 1
        if self._count % SAMPLE_EVERY:
            return   # clearance and the record at half the 100 Hz truth rate
        clearance = math.nan
        if self.sim and len(self.obstacles):
            d = ell.distance_only(self.obstacles, pose[None, :2])
            clearance = float(np.min(d)) - self.robot_radius
            self.min_clearance = min(self.min_clearance, clearance)
            if clearance < COLLISION_TOLERANCE and self.collided_at is None:
                self.collided_at = t
        if self.sim and self.arena is not None and self.left_at is None:
            xmin, xmax, ymin, ymax = self.arena
            x, y = pose[0], pose[1]
            if min(x - xmin, xmax - x, y - ymin, ymax - y) - self.robot_radius \
                    < COLLISION_TOLERANCE:
                self.left_at = t
        # V2 is the avoidance controller's: published only while avoiding, NaN
        # elsewhere (as simulate records it), not the last value held
        v2 = self.v2 if self.mode == 'avoidance' else math.nan
        self.rows.append((t, *pose, *self.estimate, self.mode, *self.cmd,
                          self.v1, v2, clearance))


class MissionMonitor:
    """Runs :class:`MonitorNode` in a thread and reports the mission's outcome.

    Parameters
    ----------
    ns : str
        Namespace of the robot.
    world : ellipse_nav.core.world.World or None
        The simulated world (truth for clearance), None on the real robot.
    sim : bool
        Use ``sim/pose`` / ``sim/obstacles`` as the truth.
    goal : (x, y) or None
        Target override; the world target otherwise.
    influence : float or None
        R_R + Margin of the controller [m], for the plots' ellipses of
        influence (None: not drawn).
    robot : (float, float)
        R_R and R_T [m] for a real robot's plot (a world gives its own).
    """

    def __init__(self, ns: str, world: Any, sim: bool, goal: tuple[float, float] | None,
                 influence: float | None = None, robot: tuple[float, float] = (0.065, 0.05)
                 ) -> None:
        self.world = world
        self.influence = influence
        self.robot = robot
        self.goal = np.asarray(goal if goal is not None else
                               (world.target if world is not None else (math.nan, math.nan)),
                               dtype=float)
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = MonitorNode(ns, self.context, world, sim)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._summary_printed = False
        self.final_outcome = 'timeout'

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except (ExternalShutdownException, rclpy.executors.ShutdownException):
            pass
        except Exception as exc:  # noqa: BLE001 - report, never kill bringup
            print(f'[bringup] monitor stopped: {exc}', file=sys.stderr)

    def start(self) -> None:
        """Start spinning."""
        self._thread.start()

    @property
    def outcome(self) -> str | None:
        """The first of ``collision``, ``left_arena``, ``reached`` to happen, or None (running).

        bringup polls this every 50 ms: a contact after the target was
        reached is not the mission's outcome.
        """
        n = self.node
        with n.lock:
            events = [(t, name) for t, name in ((n.collided_at, 'collision'),
                                                (n.left_at, 'left_arena'),
                                                (n.reached_at, 'reached')) if t is not None]
        return min(events)[1] if events else None

    def summary(self, outcome: str, culprit: str | None = None) -> dict[str, Any]:
        """Return the one-line JSON report as a dict."""
        n = self.node
        with n.lock:
            end = {'collision': n.collided_at, 'left_arena': n.left_at}.get(outcome,
                                                                            n.reached_at)
            if end is None:
                end = n.now()
            start = n.moving_since if n.moving_since is not None else end
            final = n.last_truth
            out = {
                'outcome': outcome,
                'time': round(end - start, 3),
                'path_length': round(n.path_length, 4),
                'min_clearance': round(n.min_clearance, 4) if math.isfinite(n.min_clearance)
                else None,
                'final_distance': round(float(np.hypot(*(final[:2] - self.goal))), 4)
                if final is not None and np.all(np.isfinite(self.goal)) else None,
                'world': getattr(self.world, 'name', None),
                'step_ms': step_stats(n.step_s, n.steps_dropped),
            }
        if culprit is not None:
            out['culprit'] = culprit
        return out

    def print_summary(self, outcome: str, culprit: str | None = None) -> None:
        """Print the JSON line once (stdout, flushed)."""
        if self._summary_printed:
            return
        self._summary_printed = True
        self.final_outcome = outcome
        with self.node.lock:          # steps.csv then holds exactly the steps summarised
            self.node.steps_closed = True
        try:
            sys.stdout.write(json.dumps(self.summary(outcome, culprit)) + '\n')
            sys.stdout.flush()
        except (OSError, ValueError):   # a hung-up terminal (SIGHUP): nobody to tell
            pass

    def shutdown(self) -> None:
        """Stop spinning and release the context."""
        self.executor.shutdown(timeout_sec=1.0)
        try:
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)
        if self._thread.is_alive():
            self._thread.join(2.0)

    def record_to(self, directory: Path) -> None:
        """Stream the record into ``directory`` from now on (every :data:`FLUSH_PERIOD`).

        Call before :meth:`start`. Raises OSError if the files cannot be made.
        """
        self.node.record_to(directory)

    def record(self, directory: Path, log: Callable[[str], None]) -> None:
        """Write ``trajectory.csv``, ``modes.csv``, ``steps.csv`` whole, then the plots.

        Call after :meth:`shutdown`. A failure is logged, never raised: the
        mission's exit code stands.
        """
        directory = Path(directory)
        n = self.node
        try:
            n.close_record(directory)
        except OSError as exc:
            log(f'record not written: {exc}')
            return
        log(f'recorded {len(n.rows)} samples in {directory / "trajectory.csv"}')
        try:
            self._plot(directory)
        except Exception as exc:  # noqa: BLE001 - a plot must not lose the CSV
            log(f'plots not written: {exc}')

    def _perceived_world(self, rows: list) -> Any:
        """The real robot's plot world: the estimated path and the obstacles perceived last."""
        from ellipse_nav.bringup_plots import perceived_world
        obstacles, keys = np.zeros((0, 5)), []
        if self.node.perceived_raw is not None:
            try:
                obstacles, keys = conversions.raw_marker_array_to_ellipses(self.node.perceived_raw)
            except Exception as exc:  # noqa: BLE001 - a plot without obstacles, said so
                print(f'[bringup] the last obstacles message was not readable ({exc}): '
                      'plotted without obstacles', flush=True)
        return perceived_world(rows, obstacles, keys, self.goal, *self.robot)

    def _plot(self, directory: Path) -> None:
        from ellipse_nav.bringup_plots import write_plots
        with self.node.lock:
            rows = list(self.node.rows)
        if not rows:
            print('[bringup] no plots: no pose was recorded', flush=True)
            return
        world = self.world if self.world is not None else self._perceived_world(rows)
        for path in write_plots(directory, rows, world, self.goal, self.final_outcome,
                                influence=self.influence, truth=self.world is not None):
            print(f'[bringup] wrote {path}', flush=True)
