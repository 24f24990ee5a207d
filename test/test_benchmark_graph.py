"""``benchmark_graph --rules``: the navigator-only timing table (no ROS graph)."""
import re

from ellipse_nav import benchmark_graph


def test_rules_prints_every_rule_set_computed_and_cached(capsys):
    assert benchmark_graph.main(['--rules', '--obstacles', '3', '12', '--samples', '5']) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith('navigation_step')]
    assert len(lines) == 2 * 2 * len(benchmark_graph.RULE_SETS)
    for name in benchmark_graph.RULE_SETS:
        for n in (3, 12):
            for label in ('every step computed', 'with the obstacle cache'):
                line = next(ln for ln in lines if f' {n} obstacles, {name}, {label}:' in ln)
                p50, p99 = (float(x) for x in re.findall(r'p(?:50|99) ([0-9.]+) ms', line))
                assert 0.0 < p50 <= p99
                assert '(n=5)' in line


def test_the_navigator_timing_uses_every_sample_after_the_warm_up():
    times = benchmark_graph.navigator_step_times(4, 7, {}, cached=True)
    assert len(times) == 7 and all(t > 0.0 for t in times)


def test_plan_times_are_one_sample_per_plan_after_the_warm_up():
    times = benchmark_graph.plan_times(12, samples=3)
    assert len(times) == 3 and all(t > 0.0 for t in times)
