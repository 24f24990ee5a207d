"""The Khepera III serial worker: a thread that owns the port, never the executor.

:class:`SerialLink` opens the port (pyserial, timeouts), stops the wheels
first thing after every (re)connection, reads the firmware version (``B``)
for the units, then runs the cycle ``D`` (wheel speeds) -> ``R`` (encoders)
-> ``N`` (IR) at ``rate_hz`` with one request in flight and a timeout per
request. The ROS side talks to it only through :meth:`SerialLink.set_twist`
(a lock), the :attr:`SerialLink.samples` queue and :meth:`SerialLink.stats`.

Faults: no twist within ``cmd_timeout`` -> ``D,l0,l0``; the port missing or
vanishing (or ``reconnect_after_timeouts`` requests in a row unanswered) ->
close, retry with exponential backoff, log each state change once (a hung-up
pty's ``termios.error`` counts as a lost port; any other error of the worker is
logged and handled the same way, so the thread never dies); on
:meth:`SerialLink.stop` the wheels are stopped before the port closes.
"""
from __future__ import annotations

import ctypes
import math
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import serial

from ellipse_nav.core import khepera as k3

try:
    import termios
    _TERMIOS_ERRORS: tuple[type[Exception], ...] = (termios.error,)
except ImportError:         # not POSIX: pyserial does not use termios there
    _TERMIOS_ERRORS = ()

LINK_ERRORS: tuple[type[Exception], ...] = (serial.SerialException, OSError, *_TERMIOS_ERRORS)
"""What a lost or hung-up port raises: ``termios.error`` (tcflush, tcsetattr on a
pty whose other side just closed) is not an ``OSError``."""


@dataclass(frozen=True)
class LinkConfig:
    """Settings of the serial worker (all from the bridge's parameters)."""

    port: str
    baud: int = 115200
    rate_hz: float = 50.0
    request_timeout: float = 0.05       # s, per request
    backoff_min: float = 0.1            # s
    backoff_max: float = 2.0            # s
    reconnect_after_timeouts: int = 10
    units_override: k3.Units | None = None
    legacy_units: k3.Units = k3.UNITS_LEGACY
    modern_units: k3.Units = k3.UNITS_MODERN
    read_ir: bool = True


@dataclass(frozen=True)
class DriveConfig:
    """How a twist becomes wheel speeds (may change at run time)."""

    wheel_base: float = k3.WHEEL_BASE
    max_speed: int = k3.MAX_SPEED_UNITS
    dead_band: int = k3.DEAD_BAND_UNITS
    cmd_timeout: float = 0.5


@dataclass(frozen=True)
class Sample:
    """One reply delivered to the executor.

    ``kind``: ``'r'`` (encoders), ``'n'`` (IR), ``'connected'`` (values =
    firmware version, revision; a new odometry baseline is needed) or
    ``'disconnected'``. ``t`` is ``time.monotonic()`` when the reply arrived.
    """

    kind: str
    t: float
    values: tuple = ()
    units: k3.Units | None = None


@dataclass
class LinkStats:
    """Counters and latencies for /diagnostics (a snapshot)."""

    state: str = 'starting'
    firmware: str = 'unknown'
    connects: int = 0
    protocol_errors: int = 0
    rejected: int = 0
    timeouts: int = 0
    stale_replies: int = 0
    io_errors: int = 0
    cycles: int = 0
    stops_sent: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    last_error: str = ''
    latencies: list = field(default_factory=list)   # s, recent round trips (one request)
    cycle_durations: list = field(default_factory=list)  # s, recent D + R + N exchanges
    cycle_rate: float = 0.0                           # Hz, over the last 100 cycles
    cycle_stamps: list = field(default_factory=list)  # monotonic ends of recent cycles


class SerialLink:
    """Threaded Khepera III serial worker; see the module docstring.

    Parameters
    ----------
    config : LinkConfig
    drive : DriveConfig
    log : callable
        ``log(level, message)`` with level ``'info'``, ``'warn'`` or ``'error'``;
        called from the worker thread (rclpy loggers are thread-safe).
    """

    def __init__(self, config: LinkConfig, drive: DriveConfig,
                 log: Callable[[str, str], None]):
        self.config = config
        self._drive = drive
        self._log = log
        self.samples: queue.Queue[Sample] = queue.Queue(maxsize=1000)
        self._lock = threading.Lock()
        self._twist = (0.0, 0.0)
        self._twist_time = -math.inf
        self._stats = LinkStats()
        self._latencies = deque(maxlen=3000)
        self._cycle_times = deque(maxlen=2000)
        self._cycle_durations = deque(maxlen=2000)
        self._stop = threading.Event()
        self._serial: serial.Serial | None = None
        self._framer = k3.LineFramer()
        self._units: k3.Units | None = None
        self._timeouts_in_row = 0
        self._announced: str | None = None     # the connect failure last warned of
        self._sent = (0, 0)
        self._t_reply = 0.0
        self._next_cycle = 0.0
        self._thread = threading.Thread(target=self._run, name='khepera_serial', daemon=True)

    # ------------------------------------------------------------ executor API
    def start(self) -> None:
        """Start the worker thread."""
        self._thread.start()

    def set_twist(self, v: float, w: float) -> None:
        """Set the wanted body velocity [m/s, rad/s]; must be finite (checked by the caller)."""
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f'twist must be finite, got ({v}, {w})')
        with self._lock:
            self._twist = (float(v), float(w))
            self._twist_time = time.monotonic()

    def halt(self) -> None:
        """Forget the current twist: the next cycle sends zero speeds."""
        with self._lock:
            self._twist, self._twist_time = (0.0, 0.0), -math.inf

    def set_drive(self, drive: DriveConfig) -> None:
        """Replace the drive settings (takes effect on the next cycle)."""
        with self._lock:
            self._drive = drive

    def stats(self) -> LinkStats:
        """Return a copy of the counters with the recent latencies."""
        with self._lock:
            s = LinkStats(**{k: v for k, v in vars(self._stats).items()})
            s.latencies = list(self._latencies)
            s.cycle_durations = list(self._cycle_durations)
            times = list(self._cycle_times)
        s.cycle_stamps = times
        times = times[-100:]
        if len(times) > 1 and times[-1] > times[0]:
            s.cycle_rate = (len(times) - 1) / (times[-1] - times[0])
        return s

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the wheels, close the port and join the worker."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    # ------------------------------------------------------------ worker
    def _count(self, name: str, error: str = '') -> None:
        with self._lock:
            setattr(self._stats, name, getattr(self._stats, name) + 1)
            if error:
                self._stats.last_error = error

    def _set_state(self, state: str) -> None:
        with self._lock:
            self._stats.state = state

    def _run(self) -> None:
        reduce_timer_slack()
        backoff = self.config.backoff_min
        while not self._stop.is_set():
            try:
                if self._serial is None and not self._open_link():
                    backoff = self._back_off(backoff)
                    continue
                self._cycle()
                backoff = self.config.backoff_min     # a whole cycle went through
            except LINK_ERRORS as exc:
                self._drop_link(f'serial I/O failed: {exc}')
            except _LinkLost as exc:
                self._drop_link(str(exc))
            except Exception as exc:  # noqa: BLE001 - a driver thread must not die
                self._drop_link(f'unexpected {type(exc).__name__}: {exc}')
                backoff = self._back_off(backoff)
        self._shutdown()

    def _open_link(self) -> bool:
        """Connect; on failure warn once per reason and outage, and return False.

        An unexpected error (e.g. a firmware reply no table knows) is also
        counted as an I/O error, so the diagnostics show it as ``last_error``.
        """
        try:
            error = self._connect()
        except Exception as exc:  # noqa: BLE001 - a driver thread must not die
            self._close()
            error = f'unexpected {type(exc).__name__}: {exc}'
            self._count('io_errors', error)
        if error is None:
            self._announced = None
            return True
        if error != self._announced:
            self._log('warn', f'cannot open {self.config.port} ({error}); retrying with '
                              f'backoff up to {self.config.backoff_max:.1f} s')
            self._announced = error
        self._set_state('disconnected')
        return False

    def _back_off(self, backoff: float) -> float:
        """Wait ``backoff`` [s] (or until stopped); return the next, doubled up to the max [s]."""
        self._stop.wait(backoff)
        return min(self.config.backoff_max, backoff * 2.0)

    def _connect(self) -> str | None:
        cfg = self.config
        try:
            ser = serial.Serial(cfg.port, cfg.baud, bytesize=8, parity='N', stopbits=1,
                                timeout=min(0.01, cfg.request_timeout), write_timeout=0.5,
                                xonxoff=False, rtscts=False, dsrdtr=False, exclusive=True)
        except (*LINK_ERRORS, ValueError) as exc:
            return str(exc)
        self._serial = ser
        self._framer.clear()
        self._timeouts_in_row = 0
        try:
            ser.reset_input_buffer()
            self._sent = (0, 0)
            if self._exchange(k3.encode_set_speed(0, 0), 'd', retries=3) is not None:
                self._count('stops_sent')                               # wheels first
            reply = self._exchange(k3.encode_command('B'), 'b', retries=3)
        except (*LINK_ERRORS, _LinkLost) as exc:
            self._close()
            return f'no answer after opening: {exc}'
        if reply is None:
            self._close()
            return 'opened, but the robot did not answer B'
        version, revision = reply.values
        self._units = cfg.units_override or k3.units_for_firmware(
            version, revision, legacy=cfg.legacy_units, modern=cfg.modern_units)
        with self._lock:
            self._stats.connects += 1
            self._stats.state = 'connected'
            # the cycle rate is this connection's: counted across an outage it was low
            self._cycle_times.clear()
            self._cycle_durations.clear()
            self._stats.firmware = f'{version}.{revision}'
            n = self._stats.connects
        self._push(Sample('connected', time.monotonic(), (version, revision), self._units))
        top = self._drive.max_speed / self._units.speed_per_mm_s / 1000.0
        self._log('info', f'{"re" if n > 1 else ""}connected to {cfg.port}: firmware '
                          f'{version}.{revision}, wheels stopped, '
                          f'{self._units.mm_per_pulse} mm/pulse, '
                          f'{self._units.speed_per_mm_s} units per mm/s: wheels capped at '
                          f'{self._drive.max_speed} units = {top:.3f} m/s (faster commands '
                          f'are scaled down, keeping the turning radius)')
        self._next_cycle = time.monotonic()
        return None

    def _drop_link(self, reason: str) -> None:
        self._count('io_errors', reason)
        self._log('error', f'lost {self.config.port}: {reason}; reconnecting')
        self._close()
        self._set_state('disconnected')
        self._push(Sample('disconnected', time.monotonic()))

    def _close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except LINK_ERRORS:
                pass
        self._serial = None

    def _shutdown(self) -> None:
        if self._serial is not None:
            try:
                reply = self._exchange(k3.encode_set_speed(0, 0), 'd', retries=3)
                if reply is not None:
                    self._count('stops_sent')
                self._log('info' if reply is not None else 'error',
                          'wheels stopped, closing the port' if reply is not None else
                          'the robot did not confirm the stop before the port closed')
            except (*LINK_ERRORS, _LinkLost) as exc:
                self._log('error', f'could not stop the wheels at shutdown: {exc}')
        else:
            self._log('warn', f'{self.config.port} not open at shutdown: no stop could be sent')
        self._close()
        self._set_state('closed')

    def _wheels(self) -> tuple[int, int]:
        with self._lock:
            (v, w), stamp, drive = self._twist, self._twist_time, self._drive
        if time.monotonic() - stamp > drive.cmd_timeout:
            return 0, 0
        left, right = k3.twist_to_wheels(v, w, drive.wheel_base, self._units.speed_per_mm_s)
        return k3.limit_wheels(left, right, drive.max_speed, drive.dead_band)

    def _cycle(self) -> None:
        period = 1.0 / self.config.rate_hz
        now = time.monotonic()
        if now < self._next_cycle:
            self._stop.wait(self._next_cycle - now)
            if self._stop.is_set():
                return
        self._next_cycle = max(self._next_cycle + period, time.monotonic() - period)
        t_start = time.monotonic()
        self._send_speeds(*self._wheels())
        self._stop_if_stale()
        reply = self._exchange(k3.encode_command('R'), 'r')
        if reply is not None:
            self._push(Sample('r', self._t_reply, reply.values, self._units))
        if self.config.read_ir:
            self._stop_if_stale()
            reply = self._exchange(k3.encode_command('N'), 'n')
            if reply is not None:
                self._push(Sample('n', self._t_reply, reply.values, self._units))
        with self._lock:
            self._stats.cycles += 1
            self._cycle_times.append(time.monotonic())
            self._cycle_durations.append(self._cycle_times[-1] - t_start)

    def _send_speeds(self, left: int, right: int) -> None:
        self._sent = (left, right)      # it went out, whether or not the reply comes back
        self._exchange(k3.encode_set_speed(left, right), 'd')

    def _stop_if_stale(self) -> None:
        """A stop (cmd_timeout, halt) does not wait for the next cycle: it goes out now."""
        if self._sent != (0, 0) and self._wheels() == (0, 0):
            self._send_speeds(0, 0)

    def _push(self, sample: Sample) -> None:
        try:
            self.samples.put_nowait(sample)
        except queue.Full:   # the executor is stalled: keep the newest data
            try:
                self.samples.get_nowait()
            except queue.Empty:
                pass
            self.samples.put_nowait(sample)

    def _discard_pending(self) -> None:
        ser = self._serial
        waiting = ser.in_waiting
        if waiting:
            for _ in self._framer.feed(ser.read(waiting)):
                self._count('stale_replies')
        if self._framer.pending:
            self._framer.clear()
            self._count('stale_replies')

    def _exchange(self, request: bytes, letter: str, retries: int = 1) -> k3.Reply | None:
        """Send one request, wait for its reply (one in flight); None after the timeouts."""
        for _ in range(retries):
            reply = self._request_once(request, letter)
            if reply is not None:
                self._timeouts_in_row = 0
                return reply
        self._timeouts_in_row += 1
        if self._timeouts_in_row >= self.config.reconnect_after_timeouts:
            raise _LinkLost(f'{self._timeouts_in_row} requests in a row unanswered')
        return None

    def _request_once(self, request: bytes, letter: str) -> k3.Reply | None:
        ser = self._serial
        self._discard_pending()
        t0 = time.monotonic()
        ser.write(request)
        with self._lock:
            self._stats.bytes_sent += len(request)
        # the allowance comes on top of the time the longest reply takes on the line
        line_time = (len(request) + k3.MAX_LINE) * 10.0 / self.config.baud
        deadline = t0 + line_time + self.config.request_timeout
        while True:
            chunk = ser.read(max(1, ser.in_waiting))
            now = time.monotonic()
            if chunk:
                with self._lock:
                    self._stats.bytes_received += len(chunk)
            if not chunk and ser.in_waiting == 0 and now >= deadline:
                self._count('timeouts', f'no reply to {request.strip()!r} within '
                                        f'{(deadline - t0) * 1e3:.0f} ms')
                return None
            for line in self._framer.feed(chunk):
                try:
                    reply = k3.parse_reply(line)
                except k3.ProtocolError as exc:
                    self._count('protocol_errors', str(exc))
                    continue
                if reply.is_error:
                    self._count('rejected', f'firmware rejected {request.strip()!r}')
                    return None
                if reply.letter != letter:
                    self._count('stale_replies')
                    continue
                self._t_reply = now
                with self._lock:
                    self._latencies.append(now - t0)
                return reply
            if now >= deadline + self.config.request_timeout:
                # a stream of bytes with no valid reply: treat as a timeout
                self._count('timeouts', f'no valid reply to {request.strip()!r}')
                return None


_PR_SET_TIMERSLACK = 29


def reduce_timer_slack(nanoseconds: int = 1000) -> bool:
    """Tighten the calling thread's timer slack (Linux; default 50 us) for byte pacing.

    Sleeps and select timeouts of a serial thread then overshoot by about
    20 us instead of 70 us. Returns False where it is not available.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, int(nanoseconds), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class _LinkLost(Exception):
    """The robot stopped answering: close and reconnect."""


def percentile_ms(latencies: list, q: float) -> float:
    """The q-th percentile of latencies [s] in milliseconds (nan if none)."""
    return float(np.percentile(latencies, q) * 1e3) if latencies else math.nan
