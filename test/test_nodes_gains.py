"""The method's deviations (R1-R8) are live ROS parameters of the controller."""
import os

import pytest
import rclpy
from rclpy.parameter import Parameter

from ellipse_nav.core.control import NavGains
from ellipse_nav.navigation_controller import NavigationControllerNode

DOMAIN = 48


@pytest.fixture(scope='module')
def node():
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    n = NavigationControllerNode(context=ctx)
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _gains(node) -> NavGains:
    return node._live.current[0].gains


def test_every_navgains_field_is_a_parameter_with_its_default(node):
    defaults = NavGains()
    for name in NavGains.__dataclass_fields__:
        value = node.get_parameter(name).value
        if name != 'margin':                      # the graph's margin is larger, by design
            assert value == getattr(defaults, name), name


def test_a_rule_switched_off_live_reaches_the_gains(node):
    assert _gains(node).merge_conflicts is True
    result = node.set_parameters([Parameter('merge_conflicts', value=False)])[0]
    assert result.successful, result.reason
    assert _gains(node).merge_conflicts is False
    node.set_parameters([Parameter('merge_conflicts', value=True)])
    assert _gains(node).merge_conflicts is True


@pytest.mark.parametrize('name,value', [('slow_turn_floor', 0.0), ('handover_distance', -0.1),
                                        ('merge_max_axis', float('nan'))])
def test_invalid_rule_settings_are_refused_and_change_nothing(node, name, value):
    before = _gains(node)
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and result.reason
    assert _gains(node) == before
