"""The raw CDR reader agrees with rclpy's own deserializer, field by field."""
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage
from std_msgs.msg import ColorRGBA, Empty, Header
from visualization_msgs.msg import Marker, MarkerArray, MeshFile, UVCoordinate

from ellipse_nav import cdr, conversions
from ellipse_nav.nav_common import NavInputs

READER = cdr.SequenceReader(MarkerArray)
TEXTS = ['', 'a', 'map', 'walls', 'été', '障害物', 'x' * 13, 'frame/with/slashes']


def _text(rng) -> str:
    return TEXTS[int(rng.integers(len(TEXTS)))] * int(rng.integers(1, 3))


def _header(rng) -> Header:
    return Header(stamp=Time(sec=int(rng.integers(-2**31, 2**31)),
                             nanosec=int(rng.integers(0, 10**9))), frame_id=_text(rng))


def random_marker(rng) -> Marker:
    """A marker with every field set, sequences of random lengths (0 included)."""
    m = Marker(header=_header(rng), ns=_text(rng), id=int(rng.integers(-2**31, 2**31)),
               type=int(rng.choice([Marker.CYLINDER, Marker.CUBE, Marker.SPHERE])),
               action=int(rng.choice([Marker.ADD, Marker.DELETE, Marker.DELETEALL])))
    m.pose.position.x, m.pose.position.y, m.pose.position.z = rng.normal(0.0, 3.0, 3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
     m.pose.orientation.w) = (float(v) for v in q)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in rng.uniform(0.01, 1.0, 3))
    m.color = ColorRGBA(r=0.25, g=0.5, b=float(np.float32(rng.uniform())), a=1.0)
    m.lifetime = Duration(sec=int(rng.integers(0, 100)), nanosec=int(rng.integers(0, 10**9)))
    m.frame_locked = bool(rng.integers(2))
    m.points = [Point(x=float(x), y=1.0, z=-2.0) for x in rng.normal(size=rng.integers(0, 4))]
    m.colors = [ColorRGBA(r=0.5) for _ in range(int(rng.integers(0, 3)))]
    m.texture_resource = _text(rng)
    m.texture = CompressedImage(header=_header(rng), format=_text(rng),
                                data=bytes(rng.integers(0, 256, rng.integers(0, 9)).tolist()))
    m.uv_coordinates = [UVCoordinate(u=0.5, v=0.25) for _ in range(int(rng.integers(0, 3)))]
    m.text = _text(rng)
    m.mesh_resource = _text(rng)
    m.mesh_file = MeshFile(filename=_text(rng),
                           data=bytes(rng.integers(0, 256, rng.integers(0, 6)).tolist()))
    m.mesh_use_embedded_materials = bool(rng.integers(2))
    return m


def _leaf(msg, name: str):
    for part in name.split('.'):
        msg = msg[int(part)] if part.isdigit() else getattr(msg, part)
    return msg


@pytest.mark.parametrize('seed', range(6))
def test_every_leaf_of_every_marker_is_read_as_rclpy_serialized_it(seed):
    rng = np.random.default_rng(seed)
    markers = [random_marker(rng) for _ in range(int(rng.integers(0, 12)))]
    rows = READER.read(serialize_message(MarkerArray(markers=markers)))
    assert len(rows) == len(markers)
    for marker, row in zip(markers, rows):
        expected = tuple(_leaf(marker, name) for name in READER.names)
        assert row == expected


def test_the_leaves_are_every_field_of_a_marker_that_is_not_a_sequence():
    names = set(READER.names)
    assert {'ns', 'id', 'type', 'action', 'pose.orientation.w', 'scale.y', 'frame_locked',
            'texture.header.stamp.nanosec', 'texture.format', 'mesh_file.filename',
            'mesh_use_embedded_materials'} <= names
    assert not {'points', 'colors', 'uv_coordinates', 'texture.data', 'mesh_file.data'} & names


def test_a_truncated_message_is_refused_at_every_length():
    rng = np.random.default_rng(7)
    raw = serialize_message(MarkerArray(markers=[random_marker(rng) for _ in range(3)]))
    for n in range(len(raw) - 4):    # the last bytes can be the payload's padding
        with pytest.raises(ValueError):
            READER.read(raw[:n])


def test_other_encodings_and_impossible_counts_are_refused():
    raw = serialize_message(MarkerArray(markers=[Marker()]))
    with pytest.raises(ValueError, match='little-endian'):
        READER.read(b'\x00\x00' + raw[2:])           # big-endian CDR
    with pytest.raises(ValueError, match='elements'):
        READER.read(raw[:4] + b'\xff\xff\xff\x7f' + raw[8:])
    with pytest.raises(ValueError, match='left'):
        READER.read(raw + bytes(8))


def test_a_string_without_its_nul_is_refused():
    raw = bytearray(serialize_message(MarkerArray(markers=[Marker(ns='abc')])))
    at = bytes(raw).index(b'abc\x00')
    raw[at + 3] = ord('d')
    with pytest.raises(ValueError, match='NUL'):
        READER.read(bytes(raw))


def test_only_a_message_made_of_one_sequence_of_messages_is_read():
    with pytest.raises(ValueError, match='one sequence'):
        cdr.SequenceReader(PoseStamped)


def _cylinder(x, y, a, b, yaw, ns='map', marker_id=0) -> Marker:
    return conversions.ellipse_to_marker((x, y, a, b, yaw), marker_id, ns, 'world', Time())


def test_raw_obstacles_equal_the_message_path_on_valid_and_invalid_markers():
    rng = np.random.default_rng(3)
    markers = [random_marker(rng) for _ in range(40)]
    markers += [_cylinder(1.0, 2.0, 0.2, 0.2, 0.5, marker_id=1),              # a = b
                _cylinder(0.5, 0.5, 0.1, 0.3, math.pi - 1e-9, marker_id=2),   # wraps past pi
                _cylinder(0.5, 0.5, 0.3, 0.1, -math.pi, marker_id=3),
                _cylinder(0.0, 0.0, 0.2, 0.1, 0.0, marker_id=4),
                _cylinder(0.0, 0.0, 0.2, 0.1, 0.0, marker_id=5)]
    markers[-2].pose.position.x = float('nan')
    markers[-1].scale.x = 0.0                                                # zero size
    msg = MarkerArray(markers=markers)
    fast, fast_keys = conversions.raw_marker_array_to_ellipses(serialize_message(msg))
    slow, slow_keys = conversions.marker_array_to_ellipses(msg)
    assert fast_keys == slow_keys and ('map', 1) in fast_keys and ('map', 4) not in fast_keys
    np.testing.assert_array_equal(fast, slow)
    wrapped = fast[fast_keys.index(('map', 2))]
    assert wrapped[2] == pytest.approx(0.3) and -math.pi <= wrapped[4] <= math.pi


def test_bytes_the_reader_refuses_go_through_rclpy(monkeypatch):
    msg = MarkerArray(markers=[_cylinder(1.0, 1.0, 0.3, 0.1, 0.2, marker_id=7)])

    class Refusing:
        def read(self, _raw):
            raise ValueError('refused')
    for reader in ((Refusing(), []), None):       # refused bytes; no reader for this Marker
        monkeypatch.setattr(conversions, '_raw_markers', lambda r=reader: r)
        ellipses, keys = conversions.raw_marker_array_to_ellipses(serialize_message(msg))
        assert keys == [('map', 7)]
        np.testing.assert_allclose(ellipses, [[1.0, 1.0, 0.3, 0.1, 0.2]])


def test_unreadable_obstacles_keep_the_last_set_and_its_time():
    inputs = NavInputs()
    good = serialize_message(MarkerArray(markers=[_cylinder(1.0, 1.0, 0.3, 0.1, 0.2)]))
    assert inputs.set_raw_obstacles(good, 5.0, 'world') is None
    error = inputs.set_raw_obstacles(good[:20], 6.0, 'world')
    assert isinstance(error, str) and error
    assert inputs.obstacles_time == 5.0 and inputs.obstacle_keys == [('map', 0)]


def test_obstacles_in_another_frame_are_refused_as_a_set_by_both_readers(monkeypatch):
    inputs = NavInputs()
    odom = conversions.ellipse_to_marker((2.0, 1.0, 0.2, 0.1, 0.0), 3, 'ir', 'odom', Time())
    unframed = conversions.ellipse_to_marker((1.0, 2.0, 0.2, 0.1, 0.0), 4, 'ir', '', Time())
    mixed = serialize_message(MarkerArray(markers=[_cylinder(1.0, 1.0, 0.3, 0.1, 0.2), odom]))
    plain = serialize_message(MarkerArray(markers=[_cylinder(1.0, 1.0, 0.3, 0.1, 0.2),
                                                   unframed]))
    assert inputs.set_raw_obstacles(plain, 5.0, 'world') is None      # empty frame: the node's
    assert inputs.obstacle_keys == [('map', 0), ('ir', 4)]
    error = inputs.set_raw_obstacles(mixed, 6.0, 'world')
    assert 'ir/3' in error and '"odom"' in error and '"world"' in error
    assert inputs.obstacles_time == 5.0 and inputs.obstacle_keys == [('map', 0), ('ir', 4)]
    assert inputs.set_raw_obstacles(mixed, 7.0, 'odom') is not None   # the map marker now
    monkeypatch.setattr(conversions, '_raw_markers', lambda: None)     # rclpy's reader
    with pytest.raises(conversions.FrameError, match='ir/3'):
        conversions.raw_marker_array_to_ellipses(mixed, 'world')
    assert len(conversions.raw_marker_array_to_ellipses(mixed)[1]) == 2   # no frame: no check


def test_a_pose_in_another_frame_is_refused_and_the_old_one_kept():
    inputs = NavInputs()
    pose = conversions.array_to_pose_stamped((1.0, 2.0, 0.5), 'world', Time())
    assert inputs.set_pose(pose, 1.0, 'world') is None
    odom = conversions.array_to_pose_stamped((3.0, 3.0, 0.0), 'odom', Time())
    assert '"odom"' in inputs.set_pose(odom, 2.0, 'world')
    unframed = conversions.array_to_pose_stamped((np.nan, 3.0, 0.0), '', Time())
    assert inputs.set_pose(unframed, 3.0, 'world') == 'non-finite pose'
    assert inputs.pose_time == 1.0 and inputs.pose == pytest.approx([1.0, 2.0, 0.5])


def test_a_string_ends_at_its_first_nul_as_rclpy_reads_it():
    raw = serialize_message(MarkerArray(markers=[_cylinder(1.0, 1.0, 0.3, 0.1, 0.2)]))
    at = raw.index(b'map\x00')
    patched = raw[:at] + b'm\x00p\x00' + raw[at + 4:]   # ns 'm\0p', same length on the wire
    assert conversions.raw_marker_array_to_ellipses(patched)[1] == [('m', 0)]
    assert conversions.marker_array_to_ellipses(
        deserialize_message(patched, MarkerArray))[1] == [('m', 0)]


def _read_message(msg) -> tuple:
    """Every leaf of ``msg`` read from its bytes by the reader's plan for its class."""
    plan, names = [], []
    cdr._compile(type(msg), '', plan, names)
    buf = memoryview(serialize_message(msg))[4:]
    values = []
    end = cdr._read(plan, buf, 0, values)
    assert len(buf) - end < 4
    return names, values


def test_fixed_arrays_nested_messages_and_their_sequences_are_read_or_skipped():
    odom = Odometry(child_frame_id='base_link')
    odom.header.frame_id = 'odom'
    odom.pose.pose.position.x = 1.5
    odom.pose.covariance = [float(i) for i in range(36)]       # double[36]
    odom.twist.twist.angular.z = -0.25
    names, values = _read_message(odom)
    assert values == [_leaf(odom, n) for n in names]
    assert 'pose.covariance.35' in names and values[names.index('pose.covariance.35')] == 35.0
    status = DiagnosticStatus(level=b'\x02', name='bridge', message='ok', hardware_id='k3',
                              values=[KeyValue(key='a', value='bb'), KeyValue(key='ccc')])
    names, values = _read_message(status)        # sequence<KeyValue>: skipped, strings inside
    assert names == ['level', 'name', 'message', 'hardware_id']
    assert values == [2, 'bridge', 'ok', 'k3']


def test_an_empty_message_takes_its_one_byte():
    plan, names = [], []
    cdr._compile(Empty, '', plan, names)
    assert names == ['structure_needs_at_least_one_member']
    assert cdr._read(plan, memoryview(serialize_message(Empty()))[4:], 0, []) == 1


def test_a_sequence_of_strings_is_skipped_string_by_string():
    buf = memoryview(b'\x02\x00\x00\x00' + b'\x02\x00\x00\x00a\x00\x00\x00'
                     + b'\x01\x00\x00\x00\x00')
    assert cdr._skip(cdr._skip_for('string'), buf, 0) == 17


@pytest.mark.parametrize('element, end', [('double', 24), ('geometry_msgs/Point', 56),
                                          ('float', 12), ('uint8', 6)])
def test_a_sequence_inside_an_element_is_skipped_past_its_alignment_padding(element, end):
    # payload offset 0: the count (2), then each element aligned to its largest primitive:
    # doubles start at 8 (not 4) after the count, floats and bytes right after it
    buf = memoryview(b'\x02\x00\x00\x00' + bytes(60))
    assert cdr._skip(cdr._skip_for(element), buf, 0) == end


WRITER = cdr.SequenceWriter(MarkerArray)


@pytest.mark.parametrize('seed', range(4))
def test_the_writer_makes_rclpys_message_for_markers_with_empty_sequences(seed):
    rng = np.random.default_rng(100 + seed)
    markers = [random_marker(rng) for _ in range(int(rng.integers(0, 10)))]
    for m in markers:          # what the writer cannot say: it writes every sequence empty
        m.points, m.colors, m.uv_coordinates = [], [], []
        m.texture.data, m.mesh_file.data = b'', b''
    raw = serialize_message(MarkerArray(markers=markers))
    # the same message; not always the same bytes: rclpy leaves padding as it finds it
    assert deserialize_message(WRITER.write(READER.read(raw)), MarkerArray) \
        == deserialize_message(raw, MarkerArray)


def test_the_writer_refuses_rows_that_do_not_fit():
    row = list(READER.read(serialize_message(MarkerArray(markers=[Marker()])))[0])
    with pytest.raises(ValueError, match='leaves'):
        WRITER.write([tuple(row[:-1])])
    bad_string = list(row)
    bad_string[READER.names.index('ns')] = None
    with pytest.raises(ValueError, match='string'):
        WRITER.write([tuple(bad_string)])
    for name, value, match in (('id', 2**31, 'fit'), ('color.r', 1e39, 'fit'),
                               ('frame_locked', 'no', 'boolean')):
        bad = list(row)
        bad[READER.names.index(name)] = value
        with pytest.raises(ValueError, match=match):
            WRITER.write([tuple(bad)])


def _groups(rng):
    def ellipses(n):
        a = rng.uniform(0.05, 0.4, n)
        return np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 3, n), a,
                                a * rng.uniform(0.2, 1.5, n),        # some B > A: swapped
                                rng.uniform(-math.pi, math.pi, n)])
    circle = np.array([[1.0, 1.0, 0.2, 0.2, math.pi]])               # a = b, yaw at +pi
    return [(ellipses(3), [1, 2, 3], 'map'), (np.zeros((0, 5)), [], 'walls'),
            (circle, [7], 'camera'), (ellipses(12), list(range(100, 112)), 'ir')]


def _marker_path(groups, stamp) -> MarkerArray:
    """What the estimator published before it wrote the bytes itself."""
    msg = conversions.ellipses_to_marker_array(*groups[0], 'world', stamp, 0.15)
    for ellipses, ids, ns in groups[1:]:
        msg.markers += conversions.ellipses_to_marker_array(
            ellipses, ids, ns, 'world', stamp, 0.15, delete_first=False).markers
    return deserialize_message(serialize_message(msg), MarkerArray)


@pytest.mark.parametrize('seed', range(3))
def test_raw_obstacles_are_the_message_of_the_marker_array_path(seed):
    groups = _groups(np.random.default_rng(seed))
    if seed == 2:    # no map (the usual case), walls, and a source without a colour of its own
        groups = [(np.zeros((0, 5)), [], 'map'), (groups[3][0], groups[3][1], 'walls'),
                  (groups[0][0], groups[0][1], 'other')]
    stamp = Time(sec=1234 + seed, nanosec=5678)
    raw = conversions.ellipse_groups_to_raw_marker_array(groups, 'world', stamp, 0.15)
    assert deserialize_message(raw, MarkerArray) == _marker_path(groups, stamp)


def test_without_a_raw_writer_the_obstacles_go_through_rclpy(monkeypatch):
    groups = _groups(np.random.default_rng(9))
    monkeypatch.setattr(conversions, '_raw_writer', lambda: None)
    raw = conversions.ellipse_groups_to_raw_marker_array(groups, 'world', Time(sec=3), 0.15)
    assert deserialize_message(raw, MarkerArray) == _marker_path(groups, Time(sec=3))


def test_raw_obstacles_refuse_what_the_marker_path_refuses():
    stamp = Time()
    for ellipses, ids in (([[0.0, 0.0, 0.0, 0.1, 0.0]], [0]),            # zero semi-axis
                          ([[0.0, float('inf'), 0.2, 0.1, 0.0]], [0]),   # non-finite
                          ([[0.0, 0.0, 0.2, 0.1, 0.0]], [0, 1])):        # ids don't match
        with pytest.raises(ValueError):
            conversions.ellipses_to_marker_array(ellipses, ids, 'map', 'world', stamp)
        with pytest.raises(ValueError):
            conversions.ellipse_groups_to_raw_marker_array([(ellipses, ids, 'map')], 'world',
                                                           stamp)
