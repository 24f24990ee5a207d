"""The Khepera III codec, units, IR calibration and firmware model (pure, no ROS)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ellipse_nav.core import ir
from ellipse_nav.core import khepera as k3

# ----------------------------------------------------------------------------- encoding


def test_set_speed_carries_the_32_bit_prefix():
    assert k3.encode_set_speed(20000, -20000) == b'D,l20000,l-20000\n'
    assert k3.encode_command('C', 0, 31) == b'C,0,d31\n'
    assert k3.encode_command('R') == b'R\n'


@pytest.mark.parametrize('args', [(2 ** 31, 0), (0, -2 ** 31 - 1), (1.5, 0), (float('nan'), 0),
                                  (True, 0), ('1', 0)])
def test_encode_refuses_what_the_firmware_cannot_take(args):
    with pytest.raises(k3.ProtocolError):
        k3.encode_set_speed(*args)


def test_encode_refuses_unknown_letters_and_wrong_arity():
    with pytest.raises(k3.ProtocolError):
        k3.encode_command('Q')
    with pytest.raises(k3.ProtocolError):
        k3.encode_command('D', 1)
    with pytest.raises(k3.ProtocolError):
        k3.encode_command('G', 300)   # 8-bit argument


# ----------------------------------------------------------------------------- parsing


@pytest.mark.parametrize('line,letter,values', [
    (b'r,-2147483648,2147483647\r\n', 'r', (-2 ** 31, 2 ** 31 - 1)),
    (b'r,12,-7\n', 'r', (12, -7)),
    (b'd\r\n', 'd', ()),
    (b'b,3,0\r\n', 'b', (3, 0)),
    (b'b,3,300\r\n', 'b', (3, 300)),      # kh3server prints 16-bit words: a revision > 255
    (b'n,1,2,3,4,5,6,7,8,9,10,4095,4294967295\r\n', 'n', tuple(range(1, 11)) + (4095, 2 ** 32 - 1)),
    # unclamped 16-bit words from kh3server; one beyond 4095 lost all 11 readings
    (b'n,4100,2,3,4,5,6,7,8,9,10,65535,7\r\n', 'n', (4100,) + tuple(range(2, 11)) + (65535, 7)),
    (b'$\r\n', '$', ()),
])
def test_parse_valid_replies(line, letter, values):
    reply = k3.parse_reply(line)
    assert reply.letter == letter and reply.values == values
    assert reply.is_error == (letter == '$')


@pytest.mark.parametrize('line', [
    b'r,1\r\n', b'r,1,2,3\r\n', b'r,1,x\r\n', b'r,2147483648,0\r\n', b'n,' + b'1,' * 10 + b'1\r\n',
    b'n,' + b'65536,' * 11 + b'0\r\n', b'n,' + b'-32769,' * 11 + b'0\r\n', b'b,3,65536\r\n',
    b'b,-1,0\r\n',
    b'q,1\r\n', b'\r\n', b'R,1,2\r\n', b'r,1,2 \r\n',
    b'r,,2\r\n', b'r,+,2\r\n', b'\xffr,1,2\r\n', b'd,1\r\n', b'r,1' + b'0' * 200,
])
def test_malformed_replies_raise_protocol_error_with_the_bytes(line):
    with pytest.raises(k3.ProtocolError) as info:
        k3.parse_reply(line)
    assert isinstance(info.value, ValueError)
    assert info.value.data and info.value.data[:20] == line[:20]


def test_framer_handles_crlf_lf_and_split_lines():
    framer = k3.LineFramer()
    assert framer.feed(b'r,1,') == []
    assert framer.pending == 4
    assert framer.feed(b'2\r\nd\nb,3,') == [b'r,1,2', b'd']
    assert framer.feed(b'0\r\n') == [b'b,3,0']
    assert framer.pending == 0


def test_framer_resyncs_after_garbage_and_a_partial_line():
    framer = k3.LineFramer()
    lines = framer.feed(b'\x00\xfe\x13 junk\r\n' + b'r,4,') + framer.feed(b'r,5,6\r\nd\r\n')
    parsed = []
    for line in lines:
        try:
            parsed.append(k3.parse_reply(line))
        except k3.ProtocolError:
            parsed.append(None)
    assert parsed == [None, None, k3.Reply('d')]   # junk line, then 'r,4,r,5,6' is refused


def test_framer_bounds_a_line_without_ending():
    framer = k3.LineFramer(max_line=32)
    out = framer.feed(b'x' * 40)
    assert len(out) == 1 and framer.pending == 0
    with pytest.raises(k3.ProtocolError):
        k3.parse_reply(b'x' * (k3.MAX_LINE + 1))
    assert framer.feed(b'd\r\n') == [b'd']


_REPLIES = st.one_of(
    st.tuples(st.integers(*k3.INT32), st.integers(*k3.INT32)).map(
        lambda v: f'r,{v[0]},{v[1]}\r\n'.encode()),
    st.lists(st.integers(*k3.ADC), min_size=11, max_size=11).map(
        lambda v: ('n,' + ','.join(map(str, v)) + ',7\r\n').encode()),
    st.sampled_from([b'd\r\n', b'$\r\n', b'b,3,0\n', b'z\r\n']),
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=300))
def test_fuzz_random_bytes_raise_only_protocol_error(data):
    framer = k3.LineFramer()
    for line in framer.feed(data) + [data]:
        try:
            reply = k3.parse_reply(line)
        except k3.ProtocolError:
            continue
        assert reply.letter in k3.REPLY_FIELDS or reply.letter == '$'


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(_REPLIES, min_size=1, max_size=8), st.data())
def test_fuzz_chunked_replies_come_back_whole(replies, data):
    stream = b''.join(replies)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    framer = k3.LineFramer()
    lines = []
    for a, b in zip([0] + cuts, cuts + [len(stream)]):
        lines += framer.feed(stream[a:b])
    assert [k3.parse_reply(x) for x in lines] == [k3.parse_reply(r) for r in replies]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.tuples(_REPLIES, st.binary(max_size=20), st.booleans()), min_size=1,
                max_size=6))
def test_fuzz_interleaved_garbage_and_truncation_lose_only_the_damaged_lines(items):
    """Each reply is preceded by a garbage line, or by a truncated reply (no ending)."""
    stream, expected = b'', []
    for reply, garbage, truncate in items:
        if truncate:
            stream += b'\n' + reply[:max(1, len(reply) // 2)].rstrip(b'\r\n')  # cut mid-line
            stream += b'\n'
        else:
            stream += garbage.replace(b'\n', b'').replace(b'\r', b'') + b'\n'
        stream += reply
        expected.append(k3.parse_reply(reply))
    got = []
    for line in k3.LineFramer().feed(stream):
        try:
            got.append(k3.parse_reply(line))
        except k3.ProtocolError:
            pass
    # every intact reply is recovered in order; damaged lines may only add parses, never
    # swallow an intact reply
    it = iter(got)
    assert all(any(g == e for g in it) for e in expected)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=200))
def test_fuzz_the_firmware_answers_anything_without_raising(data):
    model = k3.FirmwareModel()
    for line in k3.LineFramer().feed(data) + [data]:
        reply = model.handle(line, 1.0)
        assert reply.endswith(b'\r\n')
        k3.parse_reply(reply)      # and what it says is a valid reply
    for line in [data, data + b'\n']:
        try:
            k3.parse_command(line)
        except k3.ProtocolError:
            pass


@pytest.mark.parametrize('bad', ['r,1,2', 12, None, [b'r']])
def test_non_bytes_raise_protocol_error(bad):
    for function in (k3.parse_reply, k3.parse_command, k3.LineFramer().feed):
        with pytest.raises(k3.ProtocolError):
            function(bad)


def test_parse_command_emulates_the_korebot_prefix_quirk():
    assert k3.parse_command(b'D,l20000,l-5\n') == k3.Command('D', (20000, -5))
    assert k3.parse_command(b'D,20000,25\n') == k3.Command('D', (0, 5))   # first char eaten
    assert k3.parse_command(b'D,l7,l8\r', strip_prefix=False).args == (7, 8)
    with pytest.raises(k3.ProtocolError):
        k3.parse_command(b'D,l1\n')
    with pytest.raises(k3.ProtocolError):
        k3.parse_command(b'D,lnan,l0\n')


# ----------------------------------------------------------------------------- units


def test_units_follow_the_firmware_version():
    assert k3.units_for_firmware(2, 9) == k3.Units(0.047, 144.01)
    assert k3.units_for_firmware(3, 0) == k3.Units(0.03068, 218.72)
    with pytest.raises(ValueError):
        k3.Units(0.0, 1.0)


# ----------------------------------------------------------------------------- kinematics


def test_twist_to_wheels_in_firmware_3_units():
    left, right = k3.twist_to_wheels(0.1, 0.0, 0.0885, 218.72)
    assert left == pytest.approx(21872.0) and right == pytest.approx(21872.0)
    left, right = k3.twist_to_wheels(0.0, 1.0, 0.0885, 218.72)
    assert right == pytest.approx(0.04425 * 218720.0) and left == pytest.approx(-right)
    assert k3.wheels_to_twist(left, right, 0.0885, 218.72) == pytest.approx((0.0, 1.0))


def test_limit_wheels_keeps_the_turning_radius_and_the_dead_band():
    assert k3.limit_wheels(86000.0, 43000.0, 43000, 2000) == (43000, 21500)
    assert k3.limit_wheels(-50000.0, 50000.0, 43000, 2000) == (-43000, 43000)
    assert k3.limit_wheels(900.0, -900.0, 43000, 2000) == (0, 0)           # under half the band
    assert k3.limit_wheels(1500.0, 1500.0, 43000, 2000) == (2000, 2000)    # raised to the band
    assert k3.limit_wheels(20000.0, 500.0, 43000, 2000) == (20000, 0)
    with pytest.raises(ValueError):
        k3.limit_wheels(math.nan, 0.0, 43000, 2000)


def test_encoder_delta_across_the_32_bit_wrap():
    assert k3.encoder_delta(-2 ** 31 + 5, 2 ** 31 - 5) == 10
    assert k3.encoder_delta(2 ** 31 - 5, -2 ** 31 + 5) == -10
    assert k3.encoder_delta(100, 40) == 60
    assert k3.wrap_int32(2 ** 31) == -2 ** 31


def test_integrate_odometry_arcs():
    np.testing.assert_allclose(k3.integrate_odometry([0, 0, 0], 0.2, 0.2, 0.1), [0.2, 0, 0])
    quarter = 0.25 * math.pi * 0.1       # pure rotation of +pi/2: wheels +-(L/2)(pi/2)
    np.testing.assert_allclose(k3.integrate_odometry([0, 0, 0], -quarter / 2, quarter / 2, 0.1),
                               [0, 0, math.pi / 4], atol=1e-12)
    # a quarter circle of radius 1 m, left turn: ends at (1, 1) heading +pi/2
    r, L = 1.0, 0.1
    pose = k3.integrate_odometry([0, 0, 0], (r - L / 2) * math.pi / 2, (r + L / 2) * math.pi / 2, L)
    np.testing.assert_allclose(pose, [1.0, 1.0, math.pi / 2], atol=1e-12)
    # wrap at +-pi
    pose = k3.integrate_odometry([0, 0, 3.0], -0.01, 0.01, 0.1)
    assert -math.pi <= pose[2] < math.pi and pose[2] == pytest.approx(3.2 - 2 * math.pi)


# ----------------------------------------------------------------------------- firmware model


def _counts_mm(model):
    return np.array(model.counters()) * model.config.units.mm_per_pulse


def test_firmware_regulates_with_a_first_order_lag():
    model = k3.FirmwareModel(k3.FirmwareConfig(time_constant=0.05))
    assert model.handle(b'D,l21872,l21872\n', 0.0) == b'd\r\n'   # 100 mm/s
    travel = model.advance(2.0)
    # 100 mm/s for 2 s minus the lag's lost distance v*tau = 5 mm
    assert travel[0] * 1000 == pytest.approx(195.0, abs=0.01)
    assert _counts_mm(model) == pytest.approx([195.0, 195.0], abs=0.031)
    left, right = k3.parse_reply(model.handle(b'E\n', 2.0)).values
    assert left == right == 21872


def test_firmware_dead_band_limit_and_quirks():
    model = k3.FirmwareModel()
    model.handle(b'D,l1500,l90000\n', 0.0)
    model.advance(1.0)
    left, right = k3.parse_reply(model.handle(b'E\n', 1.0)).values
    assert left == 0 and right == pytest.approx(43000, abs=1)
    assert model.handle(b'D,l1,l2,l3\n', 1.0) == k3.ERROR_REPLY
    assert model.handle(b'\xff\x00\n', 1.0) == k3.ERROR_REPLY
    assert model.handle(b'Y\n', 1.0) == k3.ERROR_REPLY
    assert k3.parse_reply(model.handle(b'B\n', 1.0)).values == (3, 0)
    legacy = k3.FirmwareModel(k3.FirmwareConfig(version=2, units=k3.UNITS_LEGACY))
    assert k3.parse_reply(legacy.handle(b'B\n', 0.0)).values == (2, 0)


def test_firmware_counters_wrap_at_32_bits():
    model = k3.FirmwareModel()
    model.handle(b'I,l2147483600,l-2147483600\n', 0.0)
    model.handle(b'D,l21872,l-21872\n', 0.0)
    model.advance(1.0)
    left, right = k3.parse_reply(model.handle(b'R\n', 1.0)).values
    assert left < 0 < right                         # both wrapped
    assert k3.encoder_delta(left, 2147483600) == pytest.approx(95.0 / 0.03068, abs=2)


def test_firmware_ir_reply_parses_back():
    model = k3.FirmwareModel()
    values = np.array([0, 5000, -3, 653, 653.4, 1, 2, 3, 4, 5, 6], dtype=float)
    reply = k3.parse_reply(model.handle(b'N\n', 0.25, lambda: values))
    assert reply.letter == 'n'
    assert reply.values[:11] == (0, 4095, 0, 653, 653, 1, 2, 3, 4, 5, 6)
    assert reply.values[11] == 250                  # ms since start / Z


def test_an_ir_value_beyond_the_adc_reads_as_the_nearest_distance():
    reply = k3.parse_reply(b'n,4100,0,-5,4,5,6,7,8,9,10,11,7\r\n')
    ranges = ir.reading_to_range(np.asarray(reply.values[:9]))
    assert ranges[0] == ir.DEFAULT_CALIBRATION.distances[0]     # saturated, not lost
    assert ranges[1] == ranges[2] == np.inf                      # nothing seen
