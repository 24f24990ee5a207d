"""config/<node>.yaml equals what each navigation node declares, name for name.

A default in code that differs from the shipped config means ``ros2 run``
and ``bringup`` run different robots; a key in the yaml that the node does
not declare is a typo that would be silently ignored.
"""
from __future__ import annotations

import importlib

import pytest
import rclpy
import yaml

from ellipse_nav.resources import config_path
from helpers_ros import ros_env

NODES = {
    'camera_pose_adapter': 'CameraPoseAdapterNode',
    'ellipse_estimator': 'EllipseEstimatorNode',
    'action_selector': 'ActionSelectorNode',
    'navigation_controller': 'NavigationControllerNode',
}
DOMAIN = 42


def _config(node_name: str) -> dict:
    with open(config_path(f'{node_name}.yaml'), encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    assert list(data) == [node_name], f'top key of {node_name}.yaml must be {node_name}'
    return data[node_name]['ros__parameters']


@pytest.fixture(scope='module')
def context():
    import os
    os.environ.update({k: v for k, v in ros_env(DOMAIN).items()
                       if k.startswith('ROS_')})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('node_name', sorted(NODES))
def test_config_equals_declared_defaults(context, node_name):
    module = importlib.import_module(f'ellipse_nav.{node_name}')
    node = getattr(module, NODES[node_name])(context=context)
    try:
        declared = {name: node.get_parameter(name).value
                    for name in (s.name for s in module.SPECS)}
        # Parameters rclpy adds on its own are not ours to configure.
        declared.pop('use_sim_time', None)
        config = _config(node_name)
        assert sorted(config) == sorted(declared), (
            f'keys only in yaml: {sorted(set(config) - set(declared))}, '
            f'only declared: {sorted(set(declared) - set(config))}')
        for name, value in declared.items():
            expected = config[name]
            if isinstance(value, float):
                assert isinstance(expected, float), f'{name}: yaml {expected!r} is not a float'
            assert value == expected, f'{node_name}.{name}: code {value!r}, yaml {expected!r}'
    finally:
        node.destroy_node()


@pytest.mark.parametrize('node_name', sorted(NODES))
def test_every_parameter_has_description_and_range(context, node_name):
    module = importlib.import_module(f'ellipse_nav.{node_name}')
    node = getattr(module, NODES[node_name])(context=context)
    try:
        for spec in module.SPECS:
            desc = node.describe_parameter(spec.name)
            assert desc.description, f'{spec.name} has no description'
            if isinstance(spec.default, float):
                assert desc.floating_point_range, f'{spec.name} has no range'
            elif isinstance(spec.default, int) and not isinstance(spec.default, bool):
                assert desc.integer_range, f'{spec.name} has no range'
    finally:
        node.destroy_node()
