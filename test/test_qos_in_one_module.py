"""QoS profiles are made in ellipse_nav/qos.py only (house rule 2).

A profile built where it is used drifts from the one its peer uses; a
reliable subscriber on a best-effort publisher then receives nothing, with
no error. Every node takes its profiles from :mod:`ellipse_nav.qos`.
"""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / 'ellipse_nav'
QOS_MODULE = PACKAGE / 'qos.py'
ENDPOINTS = {'create_publisher': 2, 'create_subscription': 3}   # where the qos argument is


def _made_in_place(tree: ast.AST) -> list[int]:
    """Lines that make a QoS profile in place.

    That is: QoSProfile called, or imported under another name (importing it
    for type hints is fine), or a bare depth passed. A bare integer as the ``qos_profile`` argument of ``create_publisher`` or
    ``create_subscription`` is rclpy's shorthand for a reliable keep-last
    profile of that depth.
    """
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and any(
                a.name == 'QoSProfile' and a.asname for a in node.names):
            lines.append(node.lineno)
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else getattr(f, 'attr', None)
            depth_arg = (node.args[ENDPOINTS[name]] if name in ENDPOINTS
                         and len(node.args) > ENDPOINTS[name] else None)
            depth_kw = [k.value for k in node.keywords if k.arg == 'qos_profile']
            if name == 'QoSProfile' or any(isinstance(a, ast.Constant) and isinstance(a.value, int)
                                           for a in [depth_arg, *depth_kw]):
                lines.append(node.lineno)
    return lines


def test_the_check_finds_every_way_of_making_a_profile():
    def found(code):
        return _made_in_place(ast.parse(code))
    assert found('from rclpy import qos\np = qos.QoSProfile(depth=1)') == [2]
    assert found('from rclpy.qos import QoSProfile as P') == [1]
    assert found('from rclpy.qos import QoSProfile\ndef f(q: QoSProfile): pass') == []
    assert found("n.create_subscription(M, 'x', cb, 10)") == [1]
    assert found("n.create_publisher(M, 'x', qos_profile=5)") == [1]
    assert found("n.create_publisher(M, 'x', qos.COMMAND)") == []
    assert found("n.create_subscription(M, 'x', cb, qos.SENSOR)") == []


def test_only_qos_py_makes_profiles():
    files = sorted(PACKAGE.rglob('*.py'))
    assert len(files) > 10
    elsewhere = {str(p.relative_to(PACKAGE)): lines for p in files if p != QOS_MODULE
                 for lines in [_made_in_place(ast.parse(p.read_text(encoding='utf-8')))]
                 if lines}
    assert elsewhere == {}
    assert _made_in_place(ast.parse(QOS_MODULE.read_text(encoding='utf-8')))
