"""QoS profiles are made in ellipse_nav/qos.py only (house rule 2).

A profile built where it is used drifts from the one its peer uses; a
reliable subscriber on a best-effort publisher then receives nothing, with
no error. Every node takes its profiles from :mod:`ellipse_nav.qos`.
"""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / 'ellipse_nav'


def _profile_calls(tree: ast.AST) -> list[int]:
    """Lines that call QoSProfile(...) (by name or as an attribute)."""
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else getattr(f, 'attr', None)
            if name == 'QoSProfile':
                lines.append(node.lineno)
    return lines


def test_the_check_finds_a_profile_made_in_place():
    assert _profile_calls(ast.parse('from rclpy import qos\np = qos.QoSProfile(depth=1)')) == [2]
    assert _profile_calls(ast.parse('p = QoSProfile(depth=1)')) == [1]


def test_only_qos_py_makes_profiles():
    files = sorted(PACKAGE.rglob('*.py'))
    assert len(files) > 10
    elsewhere = {str(p.relative_to(PACKAGE)): lines for p in files if p.name != 'qos.py'
                 for lines in [_profile_calls(ast.parse(p.read_text(encoding='utf-8')))]
                 if lines}
    assert elsewhere == {}
    assert _profile_calls(ast.parse((PACKAGE / 'qos.py').read_text(encoding='utf-8')))
