"""World files: the shipped worlds load, bad files are refused naming file, field and reason."""
import math

import numpy as np
import pytest
import yaml

from ellipse_nav import world_files
from ellipse_nav.core import world as W
from ellipse_nav.resources import config_path

WORLDS = ('default', 'wall', 'u_trap', 'moving')

GOOD = """\
name: t
arena: [0.0, 3.0, 0.0, 3.0]
robot: {x: 0.3, y: 0.3, theta: 0.785, radius: 0.065}
target: {x: 2.7, y: 2.7, radius: 0.05}
obstacles:
  - {x: 1.0, y: 1.0, A: 0.3, B: 0.1, omega: 0.2}
  - {x: 2.0, y: 1.0, A: 0.2, B: 0.2, omega: 0.0}
  - {x: 1.0, y: 2.0, A: 0.2, B: 0.1, omega: 0.0, vx: 0.01, vy: -0.02}
  - {x: 2.0, y: 2.0, A: 0.4, B: 0.05, omega: 1.0}
"""


@pytest.fixture(params=['libyaml', 'python'])
def parser(request, monkeypatch):
    """Each YAML-level test under both parsers: libyaml's where PyYAML has it, PyYAML's own."""
    if request.param == 'libyaml':
        if not hasattr(yaml, 'CSafeLoader'):
            pytest.skip('this PyYAML was built without libyaml')
        base = yaml.CSafeLoader
    else:
        base = yaml.SafeLoader
    monkeypatch.setattr(world_files, '_StrictLoader', world_files.strict_loader(base))
    return request.param


def test_the_fast_parser_is_used_where_pyyaml_has_it():
    if not hasattr(yaml, 'CSafeLoader'):
        pytest.skip('this PyYAML was built without libyaml')
    assert issubclass(world_files._StrictLoader, yaml.CSafeLoader)


def _write(tmp_path, text, name='w.yaml'):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize('name', WORLDS)
def test_shipped_worlds_load_and_are_sized_for_a_khepera(name):
    w = world_files.load_world(config_path('worlds', f'{name}.yaml'))
    assert w.robot_radius == pytest.approx(0.065)
    assert w.n_obstacles >= 1
    assert np.all(w.obstacles[:, 2] >= w.obstacles[:, 3])
    assert w.velocities.shape == (w.n_obstacles, 2)


def test_default_world_is_a_cluttered_room_corner_to_corner():
    w = world_files.load_world(config_path('worlds', 'default.yaml'))
    assert 10 <= w.n_obstacles <= 15
    ratio = w.obstacles[:, 2] / w.obstacles[:, 3]
    assert ratio.min() < 1.3 and ratio.max() > 3.0          # round and elongated ones
    size = np.array([w.arena[1] - w.arena[0], w.arena[3] - w.arena[2]])
    rel_start = (w.robot[:2] - w.arena[[0, 2]]) / size
    rel_target = (w.target - w.arena[[0, 2]]) / size
    assert np.all(rel_start < 0.2) and np.all(rel_target > 0.8)


def test_wall_and_trap_have_the_shapes_asked_for():
    wall = world_files.load_world(config_path('worlds', 'wall.yaml'))
    assert wall.n_obstacles == 1
    assert 0.5 <= wall.obstacles[0, 2] <= 0.8 and 0.03 <= wall.obstacles[0, 3] <= 0.05
    trap = world_files.load_world(config_path('worlds', 'u_trap.yaml'))
    assert trap.n_obstacles == 3
    assert np.all(trap.obstacles[:, 2] / trap.obstacles[:, 3] > 5)
    moving = world_files.load_world(config_path('worlds', 'moving.yaml'))
    assert moving.moving and np.sum(np.any(moving.velocities != 0, axis=1)) >= 2


def test_round_trip_through_save(tmp_path, parser):
    w = world_files.load_world(_write(tmp_path, GOOD))
    out = W.save_world(w, tmp_path / 'sub' / 'copy.yaml')
    w2 = world_files.load_world(out)
    assert w2.name == w.name
    for field in ('arena', 'robot', 'target', 'obstacles', 'velocities'):
        np.testing.assert_array_equal(getattr(w2, field), getattr(w, field))
    assert w2.velocities[2].tolist() == [0.01, -0.02]
    assert w2.velocities[0].tolist() == [0.0, 0.0]


def test_block_style_yaml_is_read_too(tmp_path, parser):
    text = """\
# comment
name: "block style"
arena:
  - 0
  - 2
  - 0
  - 2
robot:
  x: 0.3   # start
  y: 0.3
  theta: 0
  radius: 0.065
target: {x: 1.7, y: 1.7, radius: 0.05}
obstacles:
- x: 1.0
  y: 1.0
  A: 0.2
  B: 1e-1
  omega: -0.5
"""
    w = world_files.load_world(_write(tmp_path, text))
    assert w.name == 'block style'
    assert w.arena.tolist() == [0.0, 2.0, 0.0, 2.0]
    assert w.obstacles.tolist() == [[1.0, 1.0, 0.2, 0.1, -0.5]]


BAD = [
    # (replace this, with this, field in the message, reason words)
    ('name: t', 'name: t\ncolour: red', 'colour', 'unknown key'),
    ('omega: 0.2}', 'omega: 0.2, C: 1}', 'obstacles[0].C', 'unknown key'),
    ('{x: 2.0, y: 2.0, A: 0.4, B: 0.05', '{x: 2.0, y: 2.0, A: 0.04, B: 0.05', 'obstacles[3].B',
     'B = 0.05 > A = 0.04'),
    ('A: 0.2, B: 0.2', 'A: 0.0, B: 0.0', 'obstacles[1].A', 'must be > 0'),
    ('A: 0.2, B: 0.2', 'A: 0.2, B: -0.1', 'obstacles[1].B', 'must be > 0'),
    ('{x: 1.0, y: 1.0, A: 0.3', '{x: .nan, y: 1.0, A: 0.3', 'obstacles[0].x', 'finite'),
    ('radius: 0.05}', 'radius: .inf}', 'target.radius', 'finite'),
    ('omega: 1.0}', 'omega: NaN}', 'obstacles[3].omega', 'finite'),
    ('{x: 1.0, y: 1.0, A: 0.3', '{x: 0.4, y: 0.4, A: 0.3', 'obstacles[0]', 'robot disc'),
    ('{x: 2.0, y: 2.0, A: 0.4', '{x: 2.65, y: 2.65, A: 0.4', 'obstacles[3]',
     'target centre is inside'),
    ('robot: {x: 0.3, y: 0.3, theta: 0.785, radius: 0.065}\n', '', 'robot', 'missing field'),
    ('{x: 1.0, y: 2.0, A: 0.2, B: 0.1, omega: 0.0,', '{x: 1.0, y: 2.0, A: 0.2, B: 0.1,',
     'obstacles[2].omega', 'missing field'),
    ('theta: 0.785, ', '', 'robot.theta', 'missing field'),
    ('[0.0, 3.0, 0.0, 3.0]', '[3.0, 0.0, 0.0, 3.0]', 'arena', 'xmin < xmax'),
    ('target: {x: 2.7', 'target: {x: 3.7', 'target', 'outside the arena'),
    ('robot: {x: 0.3, y: 0.3,', 'robot: {x: 0.3, y: 0.06,', 'robot', 'crosses a side'),
    # 0.065 - 0.01 = 0.055 m short of a target of radius 0.05 near the right side
    ('target: {x: 2.7, y: 2.7', 'target: {x: 2.99, y: 2.7', 'target', 'no closer than 0.055'),
    ('A: 0.3, B: 0.1', 'A: big, B: 0.1', 'obstacles[0].A', 'must be a number'),
    ('radius: 0.065', 'radius: true', 'robot.radius', 'must be a number'),
    ('theta: 0.785', 'theta: ' + '9' * 401, 'robot.theta', 'beyond a float'),
]


@pytest.mark.parametrize('old,new,field,reason', BAD, ids=[b[2] + ':' + b[3] for b in BAD])
def test_bad_world_names_file_field_and_reason(tmp_path, old, new, field, reason, parser):
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new, 1), 'bad_world.yaml')
    with pytest.raises(W.WorldError) as info:
        world_files.load_world(path)
    msg = str(info.value)
    assert str(path) in msg
    assert field in msg
    assert reason in msg
    assert isinstance(info.value, ValueError)
    assert info.value.field == field


@pytest.mark.parametrize('text,words', [
    ('name: t\n\tarena: [0, 1, 0, 1]\n', 'tab'),
    ('name: t\narena: [0, 1, 0, 1\n', 'line 3'),
    ('name: t\nname: u\n', 'duplicate key'),
    ('name: t\n  arena: [0, 1]\n', 'line 2'),
    ('', 'empty'),
    ('- 1\n- 2\n', 'mapping'),
    ('name: t\n---\nname: u\n', 'one world per file'),
    ('name: t\nrobot: {x:\t0.3}\n', 'line 2'),                 # libyaml alone would accept it
    ('name: t\narena: [0, 1,\t0, 1]  # a tab\tin a comment\n', 'line 2'),
    ('name: "wall#1"\t# a comment\n', 'line 1'),               # a "#" that starts none
    ('name: ' + '[' * 5000 + ']' * 5000 + '\n', 'nesting'),
    ('name: t\n? [a, b]\n: 1\n', 'line 2'),                   # a complex key
    ('name: t\nrobot: {? {x: 1}: 2}\n', 'a key must be a plain value'),
    ('name: t\narena: [' + '9' * 5000 + ', 1, 0, 1]\n', 'cannot read a value'),
])
def test_malformed_yaml_is_refused_with_file_and_line(tmp_path, text, words, parser):
    path = _write(tmp_path, text, 'broken.yaml')
    with pytest.raises(W.WorldError) as info:
        world_files.load_world(path)
    assert str(path) in str(info.value) and words in str(info.value)


def test_a_tab_in_a_comment_is_read_alike_by_both_parsers(tmp_path, parser):
    w = world_files.load_world(_write(tmp_path, GOOD + '# a\ttab, in a comment only\n'))
    assert len(w.obstacles) == 4


def test_missing_file_is_a_world_error(tmp_path):
    with pytest.raises(W.WorldError, match='cannot read'):
        world_files.load_world(tmp_path / 'nope.yaml')


def test_world_from_dict_without_obstacles():
    w = W.world_from_dict({'arena': [0, 1, 0, 1],
                           'robot': {'x': 0.2, 'y': 0.2, 'theta': 0, 'radius': 0.065},
                           'target': {'x': 0.8, 'y': 0.8, 'radius': 0.05}})
    assert w.n_obstacles == 0 and w.obstacles.shape == (0, 5) and not w.moving
    with pytest.raises(W.WorldError, match=r'<dict>: robot.radius: must be > 0'):
        W.world_from_dict({'arena': [0, 1, 0, 1],
                           'robot': {'x': 0.2, 'y': 0.2, 'theta': 0, 'radius': 0},
                           'target': {'x': 0.8, 'y': 0.8, 'radius': 0.05}})


def test_stack_worlds_pads_and_masks(tmp_path):
    a = world_files.load_world(config_path('worlds', 'wall.yaml'))
    b = world_files.load_world(config_path('worlds', 'moving.yaml'))
    s = W.stack_worlds([a, b])
    assert s.n_worlds == 2
    assert s.obstacles.shape == (2, 5, 5) and s.valid.shape == (2, 5)
    assert s.velocities.shape == (2, 5, 2)
    assert s.valid.sum(axis=1).tolist() == [1, 5]
    np.testing.assert_array_equal(s.obstacles[1], b.obstacles)
    np.testing.assert_array_equal(s.velocities[0], 0.0)
    assert np.all(np.isfinite(s.obstacles)) and np.all(s.obstacles[0, 1:, 3] > 0)
    assert s.names == ['wall', 'moving']
    assert W.stack_worlds([a], n_obstacles=8).obstacles.shape == (1, 8, 5)
    with pytest.raises(ValueError):
        W.stack_worlds([])
    with pytest.raises(ValueError):
        W.stack_worlds([b], n_obstacles=2)


def test_start_touching_but_not_overlapping_is_allowed():
    # robot disc tangent to a circle of radius 0.2 at distance 0.2 + 0.065 + 1 mm
    d = 0.2 + 0.065 + 0.001
    w = W.world_from_dict({'arena': [-1, 2, -1, 1],
                           'robot': {'x': 0, 'y': 0, 'theta': 0, 'radius': 0.065},
                           'target': {'x': 1.5, 'y': 0, 'radius': 0.05},
                           'obstacles': [{'x': d, 'y': 0, 'A': 0.2, 'B': 0.2, 'omega': 0}]})
    assert math.isclose(w.obstacles[0, 0], d)


@pytest.mark.parametrize('x,y', [(2.97, 2.7), (2.97, 2.97), (0.03, 2.7)])
def test_a_target_the_disc_can_reach_within_the_arena_is_accepted_near_a_side(tmp_path, x, y):
    # the centre 0.035 m (and, in the corner, 0.049 m) short of the target: within its 0.05 m
    text = GOOD.replace('target: {x: 2.7, y: 2.7', f'target: {{x: {x}, y: {y}')
    w = world_files.load_world(_write(tmp_path, text))
    assert w.target.tolist() == [x, y]
