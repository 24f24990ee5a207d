"""Read the plain fields of serialized ROS messages without building message objects.

rclpy turns every received message into Python objects, field by nested
field: on the development machine (rclpy 7.1.5 from the ``ros-jazzy-rclpy``
wheel) a ``MarkerArray`` of 45 markers, what ``ellipse_estimator`` sends 20
times a second in a 40-obstacle room, takes about 5 ms, and 160 markers
20 ms. The executor serves nothing else meanwhile, so a ``pose`` arriving
then waits (docs/usage.md, Performance). A node that needs a few plain fields
of each element subscribes with ``raw=True`` and reads them here from the
bytes (about 0.5 ms for 40 markers; 4-5 times faster than rclpy once the
markers are turned into ellipses), falling back to rclpy's deserializer
whenever this reader refuses the bytes (``ValueError``).

What is read is what rmw_fastrtps sends by default, plain CDR (XCDR1)
little-endian, encapsulation ``00 01``: each primitive aligned to its size
(at most 8) from the start of the payload, a string as a ``uint32`` length
counting its NUL and the bytes, a sequence as a ``uint32`` count and the
elements. Anything else is refused. The layout is taken from the installed
message classes (``get_fields_and_field_types``), not written out here.

An element's *leaves* are its fields that are not sequences, nested
messages flattened into dotted names (``pose.position.x``); sequences
inside an element are skipped.
"""
from __future__ import annotations

import importlib
import re
import struct
from typing import Any

ENCAPSULATION_CDR_LE = b'\x00\x01'
"""The first two bytes of a little-endian plain-CDR payload."""

_PRIMITIVES = {
    'boolean': '?', 'octet': 'B', 'char': 'B', 'uint8': 'B', 'int8': 'b',
    'int16': 'h', 'uint16': 'H', 'int32': 'i', 'uint32': 'I',
    'int64': 'q', 'uint64': 'Q', 'float': 'f', 'double': 'd',
}
_U32 = struct.Struct('<I')
_SEQUENCE = re.compile(r'^sequence<([^,>]+)(?:, *\d+)?>$')
_ARRAY = re.compile(r'^([a-z0-9_]+)\[(\d+)\]$')
_STRING = re.compile(r'^string(?:<=\d+)?$')


def _message_class(name: str) -> type:
    """``'std_msgs/Header'`` -> the class ``std_msgs.msg.Header``."""
    package, _, type_name = name.partition('/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), type_name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'no message class {name}') from exc


class _Run:
    """Consecutive primitives: one ``struct`` unpack per start offset modulo 8."""

    def __init__(self) -> None:
        self.items: list[tuple[str, int]] = []      # (struct code, size [bytes])
        self.bools: list[int] = []                   # indices of the boolean items
        self._layouts: dict[int, tuple[struct.Struct, int]] = {}

    def layout(self, pos: int) -> tuple[struct.Struct, int]:
        """The Struct (pads included) and its length [bytes] for a run starting at ``pos``."""
        key = pos % 8
        found = self._layouts.get(key)
        if found is None:
            fmt, p = ['<'], key
            for code, size in self.items:
                pad = -p % size
                fmt.append('x' * pad + code)
                p += pad + size
            s = struct.Struct(''.join(fmt))
            found = self._layouts[key] = (s, s.size)
        return found


class _Skip:
    """A sequence inside an element: its count, then elements of a fixed size or a plan."""

    def __init__(self, size: int = 0, align: int = 1, plan: list | None = None,
                 string: bool = False) -> None:
        self.size, self.align, self.plan, self.string = size, align, plan, string


def _compile(cls: type, prefix: str, plan: list, names: list[str]) -> None:
    """Append the reading plan of message ``cls`` to ``plan``, its leaf names to ``names``."""
    fields = cls.get_fields_and_field_types()
    if not fields:    # an empty message (std_msgs/Empty) still takes one byte on the wire
        _primitive(plan, 'B')
        names.append(prefix + 'structure_needs_at_least_one_member')
    for field, type_name in fields.items():
        name = prefix + field
        seq = _SEQUENCE.match(type_name)
        array = _ARRAY.match(type_name)
        if seq is not None:
            plan.append(_skip_for(seq.group(1)))
        elif type_name in _PRIMITIVES:
            _primitive(plan, _PRIMITIVES[type_name])
            names.append(name)
        elif array is not None and array.group(1) in _PRIMITIVES:
            for i in range(int(array.group(2))):
                _primitive(plan, _PRIMITIVES[array.group(1)])
                names.append(f'{name}.{i}')
        elif _STRING.match(type_name):
            plan.append('s')
            names.append(name)
        elif '/' in type_name and '[' not in type_name:
            _compile(_message_class(type_name), name + '.', plan, names)
        else:
            raise ValueError(f'{cls.__name__}.{field}: type {type_name} is not read here')


def _primitive(plan: list, code: str) -> None:
    if not plan or not isinstance(plan[-1], _Run):
        plan.append(_Run())
    if code == '?':
        plan[-1].bools.append(len(plan[-1].items))
    plan[-1].items.append((code, struct.calcsize(code)))


def _skip_for(element: str) -> _Skip:
    """How to skip a ``sequence<element>``."""
    if element in _PRIMITIVES:
        size = struct.calcsize(_PRIMITIVES[element])
        return _Skip(size=size, align=size)
    if _STRING.match(element):
        return _Skip(string=True)
    plan: list = []
    _compile(_message_class(element), '', plan, [])
    if len(plan) == 1 and isinstance(plan[0], _Run) \
            and len({size for _, size in plan[0].items}) == 1:
        # one primitive size throughout (Point, ColorRGBA, UVCoordinate): no padding anywhere
        size = plan[0].items[0][1]
        return _Skip(size=size * len(plan[0].items), align=size)
    return _Skip(plan=plan)


class SequenceReader:
    """Read the leaves of every element of a message whose only field is a sequence.

    Parameters
    ----------
    msg_cls : type
        A message class with one field, a sequence of messages, such as
        ``visualization_msgs.msg.MarkerArray``.

    Attributes
    ----------
    names : list of str
        The element's leaf names, in wire order; :meth:`read` gives each
        element's values in this order.

    Raises
    ------
    ValueError
        If ``msg_cls`` is not such a class or has a field type not read here.
    """

    def __init__(self, msg_cls: type) -> None:
        fields = list(msg_cls.get_fields_and_field_types().items())
        seq = _SEQUENCE.match(fields[0][1]) if len(fields) == 1 else None
        if seq is None or '/' not in seq.group(1):
            raise ValueError(f'{msg_cls.__name__} is not one sequence of messages: {fields}')
        self.names: list[str] = []
        self._plan: list = []
        _compile(_message_class(seq.group(1)), '', self._plan, self.names)

    def read(self, raw: bytes) -> list[tuple[Any, ...]]:
        """The leaf values of each element of the serialized message ``raw``.

        Parameters
        ----------
        raw : bytes
            The message as rclpy gives it to a ``raw=True`` subscription
            (encapsulation header included).

        Returns
        -------
        list of tuple
            One tuple per element, values in the order of :attr:`names`.

        Raises
        ------
        ValueError
            If ``raw`` is not little-endian plain CDR, is truncated, holds a
            string that is not NUL-terminated UTF-8, or has bytes left over.
        """
        if bytes(raw[:2]) != ENCAPSULATION_CDR_LE:
            raise ValueError(f'not little-endian plain CDR: encapsulation {bytes(raw[:2])!r}')
        buf = memoryview(raw)[4:]
        try:
            (count,), pos = _U32.unpack_from(buf, 0), 4
            if count > len(buf):
                raise ValueError(f'{count} elements in {len(buf)} bytes')
            rows = []
            for _ in range(count):
                values: list = []
                pos = _read(self._plan, buf, pos, values)
                rows.append(tuple(values))
        except struct.error as exc:
            raise ValueError(f'truncated message: {exc}') from exc
        if len(buf) - pos >= 4:     # the payload is padded to 4 bytes at most
            raise ValueError(f'{len(buf) - pos} bytes left after {count} elements')
        return rows


def _read(plan: list, buf: memoryview, pos: int, out: list | None) -> int:
    """Read one element from ``buf`` at ``pos`` into ``out`` (None: skip); the new pos."""
    for op in plan:
        if op.__class__ is _Run:
            s, size = op.layout(pos)
            if out is not None:
                out.extend(s.unpack_from(buf, pos))
            elif pos + size > len(buf):
                raise ValueError('truncated message')
            pos += size
        elif op == 's':
            text, pos = _string(buf, pos)
            if out is not None:
                out.append(text)
        else:
            pos = _skip(op, buf, pos)
    return pos


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    pos += -pos % 4
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if n == 0:
        return '', pos
    if pos + n > len(buf) or buf[pos + n - 1] != 0:
        raise ValueError(f'a string of {n} bytes at {pos} is truncated or not NUL-terminated')
    try:   # up to the first NUL, as rclpy's deserializer reads it (strlen)
        return str(buf[pos:pos + n - 1], 'utf-8').split('\0', 1)[0], pos + n
    except UnicodeDecodeError as exc:
        raise ValueError(f'a string at {pos} is not UTF-8') from exc


def _skip(op: _Skip, buf: memoryview, pos: int) -> int:
    pos += -pos % 4
    (count,) = _U32.unpack_from(buf, pos)
    pos += 4
    if count > len(buf):
        raise ValueError(f'a sequence of {count} elements in {len(buf)} bytes')
    if op.string:
        for _ in range(count):
            pos = _string(buf, pos)[1]
    elif op.plan is not None:
        for _ in range(count):
            pos = _read(op.plan, buf, pos, None)
    elif count:
        pos += -pos % op.align + count * op.size
    if pos > len(buf):
        raise ValueError('truncated message')
    return pos


class SequenceWriter:
    """Write a message whose only field is a sequence, from its elements' leaves.

    The inverse of :class:`SequenceReader`, for publishing with
    ``Publisher.publish(bytes)``: every sequence inside an element goes out
    empty; the rest is what the leaves say. rclpy's deserializer reads them
    as the same message rclpy's serializer would have sent (test/test_cdr.py
    checks it); the padding is zeros, where rclpy leaves whatever its buffer
    held.

    Parameters
    ----------
    msg_cls : type
        As for :class:`SequenceReader`.

    Attributes
    ----------
    names : list of str
        The element's leaf names; :meth:`write` takes each element's values
        in this order.
    """

    def __init__(self, msg_cls: type) -> None:
        reader = SequenceReader(msg_cls)
        self.names, self._plan = reader.names, reader._plan

    def write(self, rows: list[tuple[Any, ...]]) -> bytes:
        """The serialized message (encapsulation header included) of elements ``rows``.

        Parameters
        ----------
        rows : list of tuple
            One tuple per element, values in the order of :attr:`names`.

        Raises
        ------
        ValueError
            If a row has the wrong length or a value does not fit its field.
        """
        out = bytearray(_U32.pack(len(rows)))
        for row in rows:
            if len(row) != len(self.names):
                raise ValueError(f'{len(row)} values for {len(self.names)} leaves')
            _write(self._plan, out, iter(row))
        return ENCAPSULATION_CDR_LE + b'\x00\x00' + bytes(out)


def _write(plan: list, out: bytearray, values) -> None:
    """Append one element's plan to ``out`` (payload-relative offsets), values from ``values``."""
    try:
        for op in plan:
            if op.__class__ is _Run:
                s, _ = op.layout(len(out))
                run = [next(values) for _ in op.items]
                for i in op.bools:          # struct would take any truthy value for a bool
                    if not isinstance(run[i], bool):
                        raise ValueError(f'a boolean field given {run[i]!r}')
                out += s.pack(*run)
            elif op == 's':
                text = next(values)
                if not isinstance(text, str):
                    raise ValueError(f'a string field given {text!r}')
                data = text.encode('utf-8') + b'\0'
                out += bytes(-len(out) % 4)
                out += _U32.pack(len(data)) + data
            else:                       # a sequence inside an element: empty
                out += bytes(-len(out) % 4)
                out += _U32.pack(0)
    except (struct.error, OverflowError) as exc:
        raise ValueError(f'a value does not fit its field: {exc}') from exc
