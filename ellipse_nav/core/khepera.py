"""Khepera III serial protocol: codec, units, IR calibration, firmware model.

Pure numpy + stdlib (no ROS). The facts come from ``shared/khepera3.md``;
every hardware number has a named default here and is a ROS parameter in the
nodes that use it.

- :func:`encode_command` / :func:`parse_command`: requests (``D,l<l>,l<r>\\n``).
- :class:`LineFramer` + :func:`parse_reply`: replies, strict (letter, field
  count, integer ranges), ``$`` recognised, ``\\r\\n`` or ``\\n`` accepted,
  resynchronised at the next line ending after garbage or a partial line.
- Anything malformed raises :class:`ProtocolError` (a ``ValueError``) that
  carries the offending bytes; no other exception escapes the codec.
- The IR layout and calibration table are those of :mod:`ellipse_nav.core.ir`
  (one table for the driver, the fake robot and the simulator).
- :func:`twist_to_wheels`, :func:`wheels_to_twist`, :func:`limit_wheels`,
  :func:`encoder_delta`, :func:`integrate_odometry`.
- :class:`FirmwareModel`: the robot side, used by the fake Khepera (speed
  regulation with a first-order lag, dead band and limit; quantised 32-bit
  encoders; reply generation including ``$``).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ellipse_nav.core import ir as _ir

INT8 = (0, 255)
UINT16 = (0, 65535)
WORD = (-32768, 65535)   # a 16-bit word, printed signed or unsigned
INT16 = (-32768, 32767)
INT32 = (-2 ** 31, 2 ** 31 - 1)
UINT32 = (0, 2 ** 32 - 1)
ADC = (0, 4095)

#: Width prefix ('' = 8-bit, 'd' = 16-bit, 'l' = 32-bit) of each argument.
REQUEST_ARGS: dict[str, tuple[str, ...]] = {
    'B': (), 'C': ('', 'd'), 'D': ('l', 'l'), 'E': (), 'G': ('',),
    'I': ('l', 'l'), 'K': ('', ''), 'L': ('l', 'l'), 'M': (), 'N': (),
    'O': (), 'R': (), 'V': ('',), 'Z': (),
}
#: Commands whose arguments the KoreBot 2 serial server strips of their first character.
STRIPPED_COMMANDS = frozenset('DFIPLJH')
_PREFIX_RANGE = {'': INT8, 'd': INT16, 'l': INT32}

_US_FIELDS = (INT8,) + (INT16, INT16, UINT32) * 5 + (INT16,)
#: Reply letter -> range of each field. K-Team's serial server (kh3server) prints the
#: firmware version and the IR values as 16-bit words, unclamped (``%d`` of two bytes,
#: which a signed ``char`` would make negative): an IR value beyond the 12-bit ADC
#: (``ADC``) reads as saturated, a negative one as nothing seen; one out of the 12-bit
#: range lost the whole reply.
REPLY_FIELDS: dict[str, tuple[tuple[int, int], ...]] = {
    'b': (UINT16, UINT16), 'c': (), 'd': (), 'e': (INT32, INT32), 'g': _US_FIELDS,
    'i': (), 'k': (), 'l': (), 'm': (), 'n': (WORD,) * 11 + (UINT32,),
    'o': (WORD,) * 11 + (UINT32,), 'r': (INT32, INT32), 'v': (INT32,), 'z': (),
}
ERROR_REPLY = b'$\r\n'
MAX_LINE = 160  # bytes; longer than any reply (g is about 110)
_INT = re.compile(rb'[+-]?[0-9]{1,10}\Z')

#: IR value order in ``n``/``o`` replies (khepera3.md): the 9 body sensors, then the ground pair.
IR_NAMES = _ir.SENSOR_NAMES + ('ground_right', 'ground_left')
#: Headings of the 9 body sensors [deg], REP-103 (khepera3.md).
IR_HEADINGS_DEG = _ir.SENSOR_HEADINGS_DEG
IR_RADIUS = _ir.MOUNT_RADIUS  # m, sensor distance from the centre
#: Calibration table (distance [m], reading) from khepera3.md, white obstacle.
IR_TABLE_DISTANCES = _ir.DEFAULT_CALIBRATION.distances
IR_TABLE_READINGS = _ir.DEFAULT_CALIBRATION.readings

WHEEL_BASE = 0.0885          # m
WHEEL_DIAMETER = 0.041       # m
MAX_SPEED_UNITS = 43000      # regulated limit
OPEN_LOOP_MAX_UNITS = 48000
DEAD_BAND_UNITS = 2000


class ProtocolError(ValueError):
    """A malformed request or reply; ``data`` holds the offending bytes."""

    def __init__(self, message: str, data: bytes = b''):
        super().__init__(f'{message}: {bytes(data)!r}')
        self.data = bytes(data)


# --------------------------------------------------------------------------- units

@dataclass(frozen=True)
class Units:
    """Firmware units: ``mm_per_pulse`` [mm/pulse], ``speed_per_mm_s`` [units per mm/s]."""

    mm_per_pulse: float
    speed_per_mm_s: float

    def __post_init__(self):
        if not (self.mm_per_pulse > 0 and self.speed_per_mm_s > 0
                and math.isfinite(self.mm_per_pulse) and math.isfinite(self.speed_per_mm_s)):
            raise ValueError(f'units must be positive and finite, got {self}')


UNITS_LEGACY = Units(mm_per_pulse=0.047, speed_per_mm_s=144.01)    # firmware < 3.0
UNITS_MODERN = Units(mm_per_pulse=0.03068, speed_per_mm_s=218.72)  # firmware >= 3.0


def units_for_firmware(version: int, revision: int = 0, *, legacy: Units = UNITS_LEGACY,
                       modern: Units = UNITS_MODERN) -> Units:
    """Return the units of firmware ``version.revision`` (>= 3.0 is modern)."""
    return modern if (version, revision) >= (3, 0) else legacy


# --------------------------------------------------------------------------- codec

def _check_int(value, bounds: tuple[int, int], what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ProtocolError(f'{what} must be an integer, got {type(value).__name__} {value!r}',
                            str(value).encode(errors='replace'))
    if not bounds[0] <= int(value) <= bounds[1]:
        raise ProtocolError(f'{what}={value} outside [{bounds[0]}, {bounds[1]}]',
                            str(value).encode())
    return int(value)


def encode_command(letter: str, *args: int) -> bytes:
    """Encode one request line, with the width prefixes the firmware needs.

    Parameters
    ----------
    letter : str
        Upper-case command letter of :data:`REQUEST_ARGS`.
    *args : int
        Integer arguments, range-checked against their width.

    Returns
    -------
    bytes
        E.g. ``b'D,l20000,l-20000\\n'``.

    Raises
    ------
    ProtocolError
        Unknown letter, wrong argument count, non-integer or out-of-range value.
    """
    spec = REQUEST_ARGS.get(letter)
    if spec is None:
        raise ProtocolError('unknown command letter', str(letter).encode(errors='replace'))
    if len(args) != len(spec):
        raise ProtocolError(f'{letter} takes {len(spec)} arguments, got {len(args)}',
                            repr(args).encode())
    parts = [letter]
    for i, (prefix, value) in enumerate(zip(spec, args)):
        parts.append(prefix + str(_check_int(value, _PREFIX_RANGE[prefix], f'{letter} arg {i}')))
    return (','.join(parts) + '\n').encode('ascii')


def encode_set_speed(left: int, right: int) -> bytes:
    """``D,l<left>,l<right>\\n`` for regulated wheel speeds [speed units]."""
    return encode_command('D', left, right)


def _parse_int(token: bytes, bounds: tuple[int, int], line: bytes) -> int:
    if not _INT.match(token):
        raise ProtocolError('field is not an integer', line)
    value = int(token)
    if not bounds[0] <= value <= bounds[1]:
        raise ProtocolError(f'field {value} outside [{bounds[0]}, {bounds[1]}]', line)
    return value


def _as_bytes(line) -> bytes:
    if not isinstance(line, (bytes, bytearray, memoryview)):
        raise ProtocolError(f'a line must be bytes, got {type(line).__name__}',
                            repr(line).encode(errors='replace')[:MAX_LINE])
    return bytes(line)


def _strip_eol(line: bytes) -> bytes:
    while line[-1:] in (b'\n', b'\r'):
        line = line[:-1]
    return line


@dataclass(frozen=True)
class Reply:
    """A parsed reply: lower-case ``letter`` (``'$'`` for the error reply) and its values."""

    letter: str
    values: tuple[int, ...] = ()

    @property
    def is_error(self) -> bool:
        """True for ``$``: the firmware rejected the command."""
        return self.letter == '$'


def parse_reply(line: bytes) -> Reply:
    """Parse one reply line strictly.

    Parameters
    ----------
    line : bytes
        One line, with or without its ``\\r\\n`` / ``\\n``.

    Returns
    -------
    Reply

    Raises
    ------
    ProtocolError
        Unknown letter, wrong field count, a field that is not an integer in
        its range, stray bytes, or a line longer than :data:`MAX_LINE`.
    """
    raw = _as_bytes(line)
    if len(raw) > MAX_LINE:
        raise ProtocolError(f'line longer than {MAX_LINE} bytes', raw[:MAX_LINE])
    body = _strip_eol(raw)
    if body == b'$':
        return Reply('$')
    if not body:
        raise ProtocolError('empty reply', raw)
    tokens = body.split(b',')
    letter = tokens[0].decode('ascii', errors='replace')
    spec = REPLY_FIELDS.get(letter)
    if spec is None:
        raise ProtocolError('unknown reply letter', raw)
    if len(tokens) - 1 != len(spec):
        raise ProtocolError(f'{letter!r} needs {len(spec)} fields, got {len(tokens) - 1}', raw)
    return Reply(letter, tuple(_parse_int(t, b, raw) for t, b in zip(tokens[1:], spec)))


@dataclass(frozen=True)
class Command:
    """A parsed request: upper-case ``letter`` and its integer arguments."""

    letter: str
    args: tuple[int, ...] = ()


def parse_command(line: bytes, *, strip_prefix: bool = True) -> Command:
    """Parse one request line the way the firmware does (robot side).

    Parameters
    ----------
    line : bytes
        One line, ended by ``\\n`` or ``\\r`` (or not).
    strip_prefix : bool
        Emulate the KoreBot 2 serial server: drop the first character of every
        argument of D/F/I/P/L/J/H (so ``D,20000,0`` becomes ``0000, <empty>``).
        Otherwise one optional ``d``/``l`` prefix is accepted.

    Raises
    ------
    ProtocolError
        Unknown letter, wrong argument count, bad or out-of-range integers.
    """
    raw = _as_bytes(line)
    if len(raw) > MAX_LINE:
        raise ProtocolError(f'line longer than {MAX_LINE} bytes', raw[:MAX_LINE])
    body = _strip_eol(raw)
    tokens = body.split(b',') if body else [b'']
    letter = tokens[0].decode('ascii', errors='replace')
    spec = REQUEST_ARGS.get(letter)
    if spec is None:
        raise ProtocolError('unknown command', raw)
    if len(tokens) - 1 != len(spec):
        raise ProtocolError(f'{letter} needs {len(spec)} arguments, got {len(tokens) - 1}', raw)
    args = []
    for token, prefix in zip(tokens[1:], spec):
        if strip_prefix and letter in STRIPPED_COMMANDS:
            token = token[1:]
        elif token[:1] in (b'd', b'l'):
            token = token[1:]
        args.append(_parse_int(token, _PREFIX_RANGE[prefix], raw))
    return Command(letter, tuple(args))


class LineFramer:
    """Split a byte stream into lines; resynchronise at every line ending.

    ``feed`` returns complete lines with their ending removed (``\\r\\n`` or
    ``\\n``; a lone ``\\r`` also ends a line). A run of more than
    ``max_line`` bytes without an ending is returned as one over-long line, so
    :func:`parse_reply` rejects it and framing restarts after it.
    """

    def __init__(self, max_line: int = MAX_LINE):
        self._buffer = bytearray()
        self._max_line = max_line

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the lines they complete (may be empty).

        Raises
        ------
        ProtocolError
            If ``data`` is not bytes.
        """
        self._buffer.extend(_as_bytes(data))
        lines = []
        while True:
            cut = min((i for i in (self._buffer.find(b'\n'), self._buffer.find(b'\r')) if i >= 0),
                      default=-1)
            if cut < 0:
                break
            line = bytes(self._buffer[:cut])
            del self._buffer[:cut + 1]
            if line:
                lines.append(line)
        if len(self._buffer) > self._max_line:
            lines.append(bytes(self._buffer))
            self._buffer.clear()
        return lines

    def clear(self) -> int:
        """Drop a partial line; return how many bytes were dropped."""
        n = len(self._buffer)
        self._buffer.clear()
        return n

    @property
    def pending(self) -> int:
        """Bytes of the partial line held."""
        return len(self._buffer)


# --------------------------------------------------------------------------- kinematics

def twist_to_wheels(v: float, w: float, wheel_base: float, speed_per_mm_s: float
                    ) -> tuple[float, float]:
    """(v [m/s], w [rad/s]) -> (left, right) wheel speeds [speed units], unclamped."""
    scale = 1000.0 * speed_per_mm_s
    return (v - 0.5 * w * wheel_base) * scale, (v + 0.5 * w * wheel_base) * scale


def wheels_to_twist(left: float, right: float, wheel_base: float, speed_per_mm_s: float
                    ) -> tuple[float, float]:
    """(left, right) [speed units] -> (v [m/s], w [rad/s])."""
    vl, vr = left / (1000.0 * speed_per_mm_s), right / (1000.0 * speed_per_mm_s)
    return 0.5 * (vl + vr), (vr - vl) / wheel_base


def limit_wheels(left: float, right: float, max_speed: float, dead_band: float
                 ) -> tuple[int, int]:
    """Clamp wheel speeds to the regulated limit keeping the turning radius; handle the dead band.

    Both wheels are scaled by one factor so the faster one is at most
    ``max_speed`` (the ratio, hence the radius, is kept). Below the dead band
    the regulator cannot hold a speed: if the faster wheel is under half the
    dead band both stop; otherwise the pair is scaled up until the faster
    wheel reaches the dead band, and a slower wheel still inside it is rounded
    to the nearer of 0 and +-dead_band.

    Parameters
    ----------
    left, right : float
        Wanted wheel speeds [speed units]; must be finite.
    max_speed, dead_band : float
        Regulated limit and dead band [speed units], ``0 <= dead_band < max_speed``.

    Returns
    -------
    (int, int)
        Speeds to send, ``|x| <= max_speed``.

    Raises
    ------
    ValueError
        A non-finite input.
    """
    if not (math.isfinite(left) and math.isfinite(right)):
        raise ValueError(f'wheel speeds must be finite, got ({left}, {right})')
    peak = max(abs(left), abs(right))
    if peak > max_speed:
        left, right = left * max_speed / peak, right * max_speed / peak
    elif 0 < peak < dead_band:
        if peak < 0.5 * dead_band:
            return 0, 0
        left, right = left * dead_band / peak, right * dead_band / peak

    def band(x: float) -> float:
        if abs(x) >= dead_band:
            return x
        return math.copysign(dead_band, x) if abs(x) >= 0.5 * dead_band else 0.0

    return int(round(band(left))), int(round(band(right)))


def encoder_delta(new: int, old: int) -> int:
    """Signed difference of two signed 32-bit counters, across the wrap."""
    return (int(new) - int(old) + 2 ** 31) % 2 ** 32 - 2 ** 31


def wrap_int32(value: float) -> int:
    """Wrap an integer count into signed 32 bits, as the firmware's counter does."""
    return (int(value) + 2 ** 31) % 2 ** 32 - 2 ** 31


def integrate_odometry(pose: np.ndarray, d_left: float, d_right: float, wheel_base: float
                       ) -> np.ndarray:
    """Advance a pose by wheel travels along the exact arc.

    Parameters
    ----------
    pose : array_like, shape (3,)
        (x [m], y [m], theta [rad]).
    d_left, d_right : float
        Wheel travels [m].
    wheel_base : float
        Axle length [m].

    Returns
    -------
    numpy.ndarray, shape (3,)
        New pose, theta wrapped to [-pi, pi).
    """
    x, y, th = (float(c) for c in pose)
    ds, dth = 0.5 * (d_left + d_right), (d_right - d_left) / wheel_base
    if abs(dth) < 1e-9:
        x, y = x + ds * math.cos(th + 0.5 * dth), y + ds * math.sin(th + 0.5 * dth)
    else:
        r = ds / dth
        x += r * (math.sin(th + dth) - math.sin(th))
        y -= r * (math.cos(th + dth) - math.cos(th))
    th = (th + dth + math.pi) % (2 * math.pi) - math.pi
    return np.array([x, y, th])


# --------------------------------------------------------------------------- firmware model

@dataclass(frozen=True)
class FirmwareConfig:
    """What the simulated firmware is: version, units and motor behaviour."""

    version: int = 3
    revision: int = 0
    units: Units = UNITS_MODERN
    max_speed: int = MAX_SPEED_UNITS
    open_loop_max: int = OPEN_LOOP_MAX_UNITS
    dead_band: int = DEAD_BAND_UNITS
    time_constant: float = 0.05   # s, first-order lag of the speed regulator
    strip_prefix: bool = True     # KoreBot 2 quirk: first char of D/I/L args dropped
    battery_mv: int = 7400

    def __post_init__(self):
        if not (self.time_constant > 0 and 0 <= self.dead_band < self.max_speed
                and self.max_speed <= self.open_loop_max):
            raise ValueError(f'inconsistent firmware config {self}')


@dataclass
class _Wheel:
    target: float = 0.0
    speed: float = 0.0
    pulses: float = 0.0


class FirmwareModel:
    """The robot side of the protocol, in simulated time.

    ``advance(t)`` runs the speed regulators up to time ``t`` [s] and returns
    the wheel travels [m]; ``handle(line, t, proximity)`` advances to ``t`` and
    returns the reply bytes (``$\\r\\n`` for anything malformed).

    Parameters
    ----------
    config : FirmwareConfig
    t0 : float
        Start time [s] (any clock, it is only differenced).
    """

    def __init__(self, config: FirmwareConfig = FirmwareConfig(), t0: float = 0.0):
        self.config = config
        self.wheels = (_Wheel(), _Wheel())
        self._t = float(t0)
        self._t_stamp = float(t0)
        self.open_loop = False
        self._travel = [0.0, 0.0]
        self.commands = 0
        self.rejected = 0

    def _effective_target(self, target: float) -> float:
        cfg = self.config
        limit = cfg.open_loop_max if self.open_loop else cfg.max_speed
        target = max(-limit, min(limit, target))
        return 0.0 if abs(target) < cfg.dead_band and not self.open_loop else target

    def advance(self, t: float) -> tuple[float, float]:
        """Run the regulators to time ``t`` [s]; return (left, right) travel [m] of this step.

        The travel is also accumulated for :meth:`take_travel`.
        """
        dt = max(0.0, float(t) - self._t)
        self._t = max(self._t, float(t))
        if dt == 0.0:
            return 0.0, 0.0
        tau = self.config.time_constant
        decay = math.exp(-dt / tau)
        travel = []
        for wheel in self.wheels:
            goal = self._effective_target(wheel.target)
            units_s = goal * dt + (wheel.speed - goal) * tau * (1.0 - decay)  # units * s
            wheel.speed = goal + (wheel.speed - goal) * decay
            mm = units_s / self.config.units.speed_per_mm_s
            wheel.pulses += mm / self.config.units.mm_per_pulse
            travel.append(mm / 1000.0)
        self._travel[0] += travel[0]
        self._travel[1] += travel[1]
        return travel[0], travel[1]

    def take_travel(self) -> tuple[float, float]:
        """Return the (left, right) wheel travel [m] accumulated since the last call, and reset it."""
        left, right = self._travel
        self._travel = [0.0, 0.0]
        return left, right

    def counters(self) -> tuple[int, int]:
        """The quantised signed 32-bit encoder counters (what ``R`` reports)."""
        return tuple(wrap_int32(math.floor(w.pulses)) for w in self.wheels)

    def handle(self, line: bytes, t: float,
               proximity: Callable[[], Sequence[float]] | None = None) -> bytes:
        """Answer one request line at time ``t`` [s].

        Parameters
        ----------
        line : bytes
            The request, with or without its line ending.
        t : float
            Time of reception [s].
        proximity : callable, optional
            Returns the 11 IR readings (0..4095) for ``N``/``O``; zeros if omitted.

        Returns
        -------
        bytes
            The reply line with ``\\r\\n``; ``$\\r\\n`` if malformed.
        """
        self.advance(t)
        self.commands += 1
        try:
            cmd = parse_command(line, strip_prefix=self.config.strip_prefix)
            body = self._execute(cmd, t, proximity)
        except ProtocolError:
            self.rejected += 1
            return ERROR_REPLY
        return body.encode('ascii') + b'\r\n'

    def _execute(self, cmd: Command, t: float, proximity) -> str:
        letter, a = cmd.letter, cmd.args
        low = letter.lower()
        if letter in ('D', 'L'):
            self.open_loop = letter == 'L'
            for wheel, value in zip(self.wheels, a):
                wheel.target = float(value)
            return low
        if letter == 'E':
            return f'e,{int(round(self.wheels[0].speed))},{int(round(self.wheels[1].speed))}'
        if letter == 'R':
            left, right = self.counters()
            return f'r,{left},{right}'
        if letter == 'I':
            for wheel, value in zip(self.wheels, a):
                wheel.pulses = float(value)
            return low
        if letter == 'M':
            for wheel in self.wheels:
                wheel.target = wheel.speed = 0.0
            return low
        if letter in ('N', 'O'):
            values = np.zeros(11) if proximity is None or letter == 'O' else proximity()
            values = np.clip(np.round(np.nan_to_num(np.asarray(values, dtype=float))),
                             *ADC).astype(int)
            stamp = int((t - self._t_stamp) * 1000.0) % 2 ** 32
            return ','.join([low] + [str(v) for v in values] + [str(stamp)])
        if letter == 'Z':
            self._t_stamp = t
            return low
        if letter == 'B':
            return f'b,{self.config.version},{self.config.revision}'
        if letter == 'V':
            return f'v,{self.config.battery_mv if a[0] == 0 else 0}'
        if letter == 'G':
            return 'g,' + ','.join(['0'] * 17)
        return low  # C, K: accepted, no effect in simulation
