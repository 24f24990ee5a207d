"""``benchmark survey`` / ``run`` / ``report`` end to end on a tiny survey."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ellipse_nav.benchmark import cli
from ellipse_nav.core import ellipse as ell
from ellipse_nav.benchmark.survey import FIELDS, iter_jsonl
from ellipse_nav.world_files import load_world

METHODS = ['elliptic', 'apf']
RECORD_FIELDS = ('outcome', 'time', 'path_length', 'shortest', 'min_clearance',
                 'curvature_integral', 'angular_acceleration_integral')


@pytest.fixture(scope='module')
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp('survey')
    rc = cli.main(['survey', '--runs', '4', '--obstacles', '8', '--seed', '2', '--methods',
                   ','.join(METHODS), '--t-max', '30', '--out', str(out), '--gallery', '1',
                   '--no-progress', '--doc', str(out / 'doc' / 'benchmark.md')])
    assert rc == 0
    return out


def test_results_have_one_entry_per_world_and_method_with_all_fields(survey):
    data = json.loads((survey / 'results.json').read_text())
    worlds = data['worlds']
    assert len(worlds) == 4
    assert len({w['world'] for w in worlds}) == 4
    for w in worlds:
        assert set(w['methods']) == set(METHODS)
        assert w['oracle']['status'] in ('path', 'no_path', 'marginal')
        for m in METHODS:
            rec = w['methods'][m]
            assert set(FIELDS) <= set(rec)
            assert rec['outcome'] in ('reached', 'collision', 'left_arena', 'stuck', 'timeout',
                                      'no_path')
            for f in RECORD_FIELDS[1:]:
                if rec['outcome'] == 'reached' or f in ('path_length', 'min_clearance', 'time'):
                    assert rec[f] is None or isinstance(rec[f], float), (m, f)
            if rec['outcome'] == 'reached':
                assert rec['path_length'] >= rec['shortest'] * 0.97   # oracle is a near-optimum
    s = data['summary']
    for m in METHODS:
        assert sum(s['methods'][m]['outcomes_all'].values()) == 4
    assert data['meta']['timing']['peak_rss_mb'] > 0


def test_every_world_is_written_and_loads(survey):
    files = sorted((survey / 'worlds').glob('*.yaml'))
    assert len(files) == 4
    for f in files:
        w = load_world(f)
        assert w.obstacles.shape == (8, 5)


def test_the_survey_s_world_flags_make_its_worlds_and_fit_its_robot(tmp_path, capsys):
    # benchmark.md: every survey default is a flag, and the flags' defaults are the survey's
    from ellipse_nav.benchmark.worlds import SurveyConfig
    assert cli._survey_config(cli.build_parser().parse_args(['survey'])) == SurveyConfig()
    out = tmp_path / 'small'
    rc = cli.main(['survey', '--runs', '2', '--obstacles', '3', '--arena', '0', '2', '0', '1.5',
                   '--start', '0.3', '0.4', '--target', '1.6', '1.1', '--target-radius', '0.06',
                   '--robot-radius', '0.04', '--a-range', '0.1', '0.15', '--b-min', '0.08',
                   '--keep-out', '0.1', '--methods', 'elliptic', '--t-max', '2', '--out',
                   str(out), '--no-progress'])
    assert rc == 0, capsys.readouterr().err
    for f in sorted((out / 'worlds').glob('*.yaml')):
        w = load_world(f)
        assert list(w.arena) == [0.0, 2.0, 0.0, 1.5] and list(w.robot[:2]) == [0.3, 0.4]
        assert list(w.target) == [1.6, 1.1] and (w.target_radius, w.robot_radius) == (0.06, 0.04)
        assert np.all((w.obstacles[:, 2] >= 0.1) & (w.obstacles[:, 2] <= 0.15))
        assert np.all((w.obstacles[:, 3] >= 0.08) & (w.obstacles[:, 3] <= w.obstacles[:, 2]))
        for xy in (w.robot[:2], w.target):
            assert np.all(ell.distance_only(w.obstacles, xy[None]) >= 0.04 + 0.1 - 1e-9)
    meta = json.loads((out / 'results.json').read_text())['meta']
    assert meta['options']['robot'] == [0.04, 0.06]           # the methods' gains fit it
    assert meta['survey']['arena'] == [0.0, 2.0, 0.0, 1.5]
    # the report's command makes the same worlds again
    report = (out / 'report.md').read_text()
    for flag in ('--arena 0 2 0 1.5', '--start 0.3 0.4', '--target 1.6 1.1',
                 '--target-radius 0.06', '--robot-radius 0.04', '--a-range 0.1 0.15',
                 '--b-min 0.08', '--keep-out 0.1'):
        assert flag in report, flag
    # a keep-out that leaves no room is refused, not drawn forever
    assert cli.main(['survey', '--runs', '1', '--obstacles', '3', '--keep-out', '20', '--out',
                     str(tmp_path / 'full'), '--no-progress']) == 2
    assert 'obstacles fit' in capsys.readouterr().err
    # a start outside the arena is refused with the reason, before anything runs
    assert cli.main(['survey', '--runs', '1', '--start', '6', '0.5', '--out',
                     str(tmp_path / 'bad'), '--no-progress']) == 2
    assert 'start' in capsys.readouterr().err


def test_worlds_replay_to_the_same_outcomes(survey, tmp_path, capsys):
    rc = cli.main(['run', '--worlds', str(survey / 'worlds'), '--methods', ','.join(METHODS),
                   '--t-max', '30', '--out', str(tmp_path), '--no-progress'])
    assert rc == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith('{')]
    assert len(lines) == 4
    original = {w['world']: w for w in json.loads((survey / 'results.json').read_text())['worlds']}
    for line in lines:
        for m in METHODS:
            assert line[m]['outcome'] == original[line['world']]['methods'][m]['outcome']
            assert line[m]['time'] == pytest.approx(original[line['world']]['methods'][m]['time'])


def test_an_ir_survey_world_replays_alone_to_the_same_run(tmp_path, capsys):
    # its IR noise was one stream per batch: a world replayed alone scanned other noise
    out = tmp_path / 'ir'
    assert cli.main(['survey', '--runs', '3', '--obstacles', '8', '--seed', '2', '--methods',
                     'elliptic', '--perception', 'ir', '--sim-seed', '3', '--t-max', '8',
                     '--out', str(out), '--gallery', '0', '--no-progress']) == 0
    capsys.readouterr()
    last = json.loads((out / 'results.json').read_text())['worlds'][-1]
    assert cli.main(['run', str(out / last['file']), '--perception', 'ir', '--sim-seed', '3',
                     '--t-max', '8', '--no-progress']) == 0
    line = next(json.loads(x) for x in capsys.readouterr().out.splitlines()
                if x.startswith('{'))
    for field in ('outcome', 'time', 'path_length', 'min_clearance'):
        assert line['elliptic'][field] == last['methods']['elliptic'][field], field


def test_report_and_doc_are_written(survey):
    md = (survey / 'report.md').read_text()
    assert '| elliptic |' in md and '97 %' in md and 'simulated-s per wall-s' in md
    assert (survey / 'plots' / 'outcomes.png').stat().st_size > 1000
    assert (survey / 'plots' / 'distributions.png').stat().st_size > 1000
    doc = (survey / 'doc' / 'benchmark.md').read_text()
    assert 'benchmark_files/outcomes.png' in doc
    assert (survey / 'doc' / 'benchmark_files' / 'outcomes.png').exists()


def _saved_paths(out):
    """{(world, method): (record, path array)} of every record naming a saved path."""
    import numpy as np
    data = json.loads((out / 'results.json').read_text())
    return {(w['world'], m): (r, np.load(out / r['path_file']))
            for w in data['worlds'] for m, r in w['methods'].items() if 'path_file' in r}


def test_every_failed_run_has_its_path_saved_and_no_reached_one(survey):
    from ellipse_nav.benchmark.survey import PATH_EVERY
    import numpy as np
    data = json.loads((survey / 'results.json').read_text())
    failed = {(w['world'], m) for w in data['worlds'] for m, r in w['methods'].items()
              if r['outcome'] != 'reached'}
    saved = _saved_paths(survey)
    assert failed and set(saved) == failed
    for (world, m), (rec, p) in saved.items():
        assert p.shape == (-(-rec['steps'] // PATH_EVERY) + 1, 3), (world, m)
        chords = np.hypot(*np.diff(p[:, :2], axis=0).T).sum()
        assert 0.9 * rec['path_length'] <= chords <= rec['path_length'] + 1e-4, (world, m)
        start = load_world(survey / f'worlds/{world}.yaml').robot[:2]
        np.testing.assert_allclose(p[0, :2], start, atol=1e-6)
    assert len(list((survey / 'paths').rglob('*.npy'))) == len(saved)


def test_the_gallery_draws_the_saved_paths_without_a_replay(survey, tmp_path, monkeypatch):
    import ellipse_nav.core.simulation as simulation
    from ellipse_nav.benchmark import report

    def no_replay(*args, **kwargs):
        raise AssertionError('replayed')
    monkeypatch.setattr(simulation, 'simulate', no_replay)
    data = json.loads((survey / 'results.json').read_text())
    path, listed = report.plot_gallery(survey, data, 'apf', 2, tmp_path / 'g.png')
    assert listed and path.stat().st_size > 1000


def test_the_gallery_replays_where_the_saved_paths_are_gone(survey, tmp_path, monkeypatch):
    import shutil
    import ellipse_nav.core.simulation as simulation
    from ellipse_nav.benchmark import report

    class Replayed(Exception):
        pass

    def spy(*args, **kwargs):
        raise Replayed
    monkeypatch.setattr(simulation, 'simulate', spy)
    shutil.copytree(survey / 'worlds', tmp_path / 'worlds')        # no paths/ copied
    data = json.loads((survey / 'results.json').read_text())
    with pytest.raises(Replayed):
        report.plot_gallery(tmp_path, data, 'apf', 2, tmp_path / 'g.png')


def test_an_interrupted_survey_leaves_no_former_results_behind(tmp_path, monkeypatch):
    from ellipse_nav.benchmark import survey as S
    from ellipse_nav.benchmark.worlds import SurveyConfig, survey_worlds

    class Interrupted(Exception):
        pass

    def interrupted(*args, **kwargs):
        raise Interrupted
    (tmp_path / 'results.json').write_text('{"former": true}')
    (tmp_path / 'paths' / 'apf').mkdir(parents=True)
    (tmp_path / 'paths' / 'apf' / '00000-old.npy').write_bytes(b'')
    monkeypatch.setattr(S._Runner, 'simulate', interrupted)
    worlds = survey_worlds(1, 2, SurveyConfig(n_obstacles=8))
    with pytest.raises(Interrupted):
        S.run(worlds, S.SurveyOptions(methods=('apf',)), tmp_path, n_total=1, progress=False)
    assert not (tmp_path / 'results.json').exists()
    assert list((tmp_path / 'paths').rglob('*.npy')) == []


def test_bad_world_file_is_refused_with_file_and_field(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('arena: [0, 5, 0, 5]\nrobot: {x: 0.5, y: 0.5, theta: 0, radius: 0.065}\n'
                   'target: {x: 4, y: 4, radius: 0.05}\n'
                   'obstacles:\n  - {x: 2, y: 2, A: 0.1, B: 0.3, omega: 0}\n')
    rc = cli.main(['run', str(bad), '--no-progress', '--out', str(tmp_path / 'o')])
    assert rc == 2
    err = capsys.readouterr().err
    assert 'bad.yaml' in err and 'obstacles[0]' in err


@pytest.mark.parametrize('flag,value', [('--stuck-time', '0'), ('--stuck-time', 'inf'),
                                        ('--stuck-roam', '-1'), ('--stuck-roam', 'nan')])
def test_a_stuck_rule_that_cannot_end_a_run_is_refused(flag, value, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(['run', '--worlds', '.', flag, value])
    assert exc.value.code == 2 and flag in capsys.readouterr().err


WALL_WORLD = ('arena: [0, 3, 0, 3]\nrobot: {x: 0.3, y: 1.5, theta: 0, radius: 0.065}\n'
              'target: {x: 2.7, y: 1.5, radius: 0.05}\n'
              'obstacles:\n  - {x: 1.5, y: 1.5, A: 1.6, B: 0.05, omega: 1.5708}\n')


@pytest.mark.parametrize('roam, stored', [('0.5', 0.5), ('inf', None)])
def test_the_stuck_rule_reaches_the_simulation_and_the_results(tmp_path, monkeypatch, roam,
                                                               stored):
    # a wall across the arena: the robot stalls and ends stuck long before 30 s
    import ellipse_nav.benchmark.survey as survey
    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs)
        return real(*args, **kwargs)
    real = survey.simulate
    monkeypatch.setattr(survey, 'simulate', spy)
    world = tmp_path / 'w.yaml'
    world.write_text(WALL_WORLD)
    rc = cli.main(['run', str(world), '--methods', 'elliptic', '--no-replan', '--stuck-time',
                   '4', '--stuck-roam', roam, '--out', str(tmp_path / 'o'), '--no-progress'])
    text = (tmp_path / 'o' / 'results.json').read_text()
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f'not strict JSON: {c}'))
    assert rc == 0 and [(k['stuck_time'], k['stuck_roam']) for k in seen] == [(4.0, float(roam))]
    options = data['meta']['options']
    assert options['stuck_time'] == 4.0 and options['stuck_roam'] == stored
    rec = data['worlds'][0]['methods']['elliptic']
    assert rec['sim_outcome'] == 'stuck' and rec['time'] < 30.0, rec


@pytest.mark.parametrize('options, expected', [({}, (30.0, float('inf'))),
                                               ({'stuck_roam': None}, (30.0, float('inf'))),
                                               ({'stuck_time': 5.0, 'stuck_roam': 0.7},
                                                (5.0, 0.7))])
def test_the_gallery_replays_a_failure_under_its_own_stuck_rule(tmp_path, monkeypatch, options,
                                                               expected):
    # results written before the rule had options (old files): the target distance alone
    import ellipse_nav.core.simulation as simulation
    from ellipse_nav.benchmark import report
    seen = []

    class Stop(Exception):
        pass

    def spy(*args, **kwargs):
        seen.append((kwargs['stuck_time'], kwargs['stuck_roam']))
        raise Stop
    monkeypatch.setattr(simulation, 'simulate', spy)
    (tmp_path / 'w.yaml').write_text(WALL_WORLD)
    data = {'meta': {'options': {'dt': 0.02, 't_max': 30.0, 'perception': 'ellipse',
                                 'noise': [0.01, 0.05], 'seed': 0, **options}},
            'worlds': [{'file': 'w.yaml', 'methods': {'elliptic': {'outcome': 'stuck'}}}]}
    with pytest.raises(Stop):
        report.plot_gallery(tmp_path, data, 'elliptic', 1, tmp_path / 'g.png')
    assert seen == [expected]


def test_module_entry_point_prints_help():
    out = subprocess.run([sys.executable, '-m', 'ellipse_nav.benchmark.cli', 'survey', '--help'],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert '--runs' in out.stdout and '--perception' in out.stdout


def test_jobs_split_the_chunks_over_workers_with_the_same_results(survey, tmp_path, capsys):
    """Worker processes (oracle and simulation) must not change any world's result."""
    stale = tmp_path / 'paths' / 'apf' / '00000-old.npy'      # from a former run in this DIR
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b'')
    rc = cli.main(['survey', '--runs', '4', '--obstacles', '8', '--seed', '2', '--methods',
                   ','.join(METHODS), '--t-max', '30', '--out', str(tmp_path), '--gallery', '0',
                   '--no-progress', '--jobs', '2', '--chunk', '3'])
    assert rc == 0
    assert not stale.exists()
    assert 'with 2 jobs' in capsys.readouterr().out
    one = list(iter_jsonl(survey / 'results.jsonl', METHODS))
    two = list(iter_jsonl(tmp_path / 'results.jsonl', METHODS))
    assert [w['world'] for w in two] == [w['world'] for w in one]       # world order kept
    for a, b in zip(one, two):
        assert a['oracle'] == b['oracle']
        for m in METHODS:
            assert {k: a['methods'][m][k] for k in RECORD_FIELDS} == \
                {k: b['methods'][m][k] for k in RECORD_FIELDS}
    assert len((tmp_path / 'oracle_cache.jsonl').read_text().splitlines()) == 4
    one_paths, two_paths = _saved_paths(survey), _saved_paths(tmp_path)
    assert one_paths.keys() == two_paths.keys()
    for key, (rec, p) in one_paths.items():
        assert two_paths[key][0]['path_file'] == rec['path_file']
        assert (two_paths[key][1] == p).all(), key


def test_jobs_give_the_same_results_on_worlds_of_different_sizes(tmp_path, capsys):
    """Batches pad to their largest world: the padding must not change any result."""
    files = [str(p) for p in sorted(Path(__file__).parent.parent.glob('config/worlds/*.yaml'))]
    sizes = {len(load_world(f).obstacles) for f in files}
    assert len(sizes) > 1
    runs = {}
    for jobs in ('1', '2'):
        rc = cli.main(['run', *files, '--methods', 'elliptic', '--t-max', '20', '--jobs', jobs,
                       '--out', str(tmp_path / jobs), '--no-progress'])
        assert rc == 0
        runs[jobs] = list(iter_jsonl(tmp_path / jobs / 'results.jsonl', ['elliptic']))
    assert [w['world'] for w in runs['1']] == [w['world'] for w in runs['2']]
    for a, b in zip(runs['1'], runs['2']):
        assert {k: a['methods']['elliptic'][k] for k in RECORD_FIELDS} == \
            {k: b['methods']['elliptic'][k] for k in RECORD_FIELDS}


def _workers(group: int) -> list[int]:
    """Pool worker processes (not the resource tracker) in process group ``group``."""
    pids = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
            cmdline = (stat.parent / 'cmdline').read_bytes()
        except (OSError, IndexError):
            continue                                  # gone meanwhile
        if int(fields[2]) == group and b'spawn_main' in cmdline:
            pids.append(int(stat.parent.name))
    return pids


@pytest.mark.skipif(not Path('/proc/self/stat').exists(), reason='needs /proc (Linux)')
def test_killing_a_survey_ends_its_workers(tmp_path):
    """A survey killed by a signal must not leave its workers computing, orphaned."""
    import os
    import signal
    import time
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ellipse_nav.benchmark.cli', 'survey', '--runs', '40',
         '--methods', 'dwa', '--jobs', '2', '--out', str(tmp_path), '--no-progress'],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while len(_workers(proc.pid)) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, 'the survey ended before its workers started'
            time.sleep(0.1)
        assert len(_workers(proc.pid)) >= 2
        proc.kill()                                   # no chance to shut the pool down
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while _workers(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _workers(proc.pid) == []
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _world(status, margin_status, **outcomes):
    return {'oracle': {'status': status, 'margin_status': margin_status},
            'methods': {m: {'outcome': o} for m, o in outcomes.items()}}


def test_every_failure_is_counted_by_outcome_and_oracle_verdict():
    from ellipse_nav.benchmark import report
    worlds = [_world('path', 'path', elliptic='reached', apf='stuck'),
              _world('path', 'no_path', elliptic='stuck', apf='stuck'),
              _world('path', 'marginal', elliptic='collision', apf='reached'),
              _world('no_path', 'no_path', elliptic='no_path', apf='no_path'),
              _world('marginal', 'no_path', elliptic='stuck')]
    assert report.failure_classes(worlds, 'elliptic') == {
        'stuck': {'tight': 1, 'no_path': 1}, 'collision': {'tight': 1}, 'no_path': {'no_path': 1}}
    assert report.failure_classes(worlds, 'apf') == {
        'stuck': {'path': 1, 'tight': 1}, 'no_path': {'no_path': 1}}
    assert report.failure_classes(worlds, 'dwa') == {}


def test_the_report_counts_every_failure(survey):
    data = json.loads((survey / 'results.json').read_text())
    text = (survey / 'report.md').read_text()
    assert '### Every failure, by outcome and world' in text
    for m in METHODS:
        failed = sum(w['methods'][m]['outcome'] != 'reached' for w in data['worlds'])
        rows = [ln for ln in text.splitlines() if ln.startswith(f'| {m} | ')
                and ln.count('|') == 7]
        assert sum(int(ln.split('|')[-2]) for ln in rows) == failed


def test_results_record_the_ir_model_and_the_report_describes_it(survey):
    from ellipse_nav.benchmark.report import _perception_text
    from ellipse_nav.core.simulation import IR_MODEL
    assert json.loads((survey / 'results.json').read_text())['meta']['ir_model'] == IR_MODEL
    opt = {'perception': 'ir'}
    assert "arena's sides" in _perception_text(opt, 2) and 'of the arena walls' in \
        _perception_text(opt, 2)
    # results from before the sides were simulated keep their own description
    assert "sides" not in _perception_text(opt, 1)
    assert _perception_text({'perception': 'ellipse', 'noise': [0.01, 0.05]}) == \
        'true ellipses with noise sigma 0.01 m / 0.05 rad'


def test_the_step_cost_fit_recovers_a_fixed_and_a_per_world_part():
    from ellipse_nav.benchmark.survey import fit_step_cost
    # 3 ms a batch step + 50 us a running world; the third batch lost worlds on the way
    rows = [(n, steps * (3e-3 + 50e-6 * running), steps, int(steps * running))
            for n, steps, running in ((1, 100, 1.0), (10, 100, 10.0), (400, 200, 350.0))]
    fixed, per_world = fit_step_cost(rows)
    assert fixed == pytest.approx(3e-3) and per_world == pytest.approx(50e-6)


def test_scale_prints_every_batch_and_the_fit(capsys):
    assert cli.main(['scale', '--batch', '1', '3', '--t-max', '0.1']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split(':')[0] for ln in lines] == ['batch     1', 'batch     3', 'fit']
    assert '(5 steps, 3.0 worlds running on average)' in lines[1]
    assert cli.main(['scale', '--method', 'elliptic,apf']) == 2     # one method at a time


def test_the_step_cost_fit_needs_two_batch_sizes():
    from ellipse_nav.benchmark.survey import fit_step_cost
    with pytest.raises(ValueError, match='two different'):
        fit_step_cost([(5, 1.0, 100, 500), (5, 1.1, 100, 500)])


def test_the_report_lists_the_parameters_of_the_methods_run_only(tmp_path):
    rc = cli.main(['survey', '--runs', '2', '--obstacles', '4', '--methods', 'apf', '--t-max',
                   '5', '--out', str(tmp_path), '--gallery', '0', '--no-progress'])
    assert rc == 0
    text = (tmp_path / 'report.md').read_text()
    params = text.split('## Method parameters', 1)[1]
    assert '- **apf**:' in params and '- **robot limits (all)**:' in params
    assert not any(f'- **{m}**:' in params for m in ('elliptic', 'circular', 'dwa'))


@pytest.mark.parametrize('flag', [['--noise', '-0.01', '0.05'], ['--noise', 'nan', '0.05'],
                                  ['--t-max', '0'], ['--oracle-grid', '0'],
                                  ['--oracle-grid', 'nan']])
def test_a_bad_option_is_refused_before_the_former_survey_is_touched(survey, tmp_path, flag,
                                                                     capsys):
    import shutil
    former = tmp_path / 'former'
    shutil.copytree(survey, former)
    before = {p.relative_to(former): p.read_bytes() for p in former.rglob('*') if p.is_file()}
    rc = cli.main(['survey', '--runs', '2', '--obstacles', '4', '--out', str(former),
                   '--no-progress', *flag])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith('benchmark: error: ') and err.count('\n') == 1, err
    after = {p.relative_to(former): p.read_bytes() for p in former.rglob('*') if p.is_file()}
    assert after == before


def test_a_world_too_large_for_the_oracle_runs_undecided_beside_the_others(tmp_path, capsys):
    wide = tmp_path / 'wide.yaml'
    wide.write_text(WALL_WORLD.replace('[0, 3, 0, 3]', '[0, 100000, 0, 100000]'))
    small = tmp_path / 'small.yaml'
    small.write_text(WALL_WORLD)
    rc = cli.main(['run', str(wide), str(small), '--methods', 'apf', '--t-max', '1',
                   '--out', str(tmp_path / 'o'), '--no-progress'])
    assert rc == 0
    out = capsys.readouterr().out
    assert "too large for the oracle's grid (not decided) 1" in out
    worlds = json.loads((tmp_path / 'o' / 'results.json').read_text())['worlds']
    assert [w['oracle']['status'] for w in worlds] == ['too_large', 'no_path']
    assert worlds[0]['methods']['apf']['outcome'] == 'timeout'


def test_an_interrupted_run_keeps_every_run_that_had_ended_and_says_so(tmp_path, monkeypatch,
                                                                       capsys):
    import ellipse_nav.benchmark.survey as S
    real = S.simulate
    passed = []

    def interrupted_in_the_second_method(*args, on_end, **kwargs):
        def pass_on(idx, res):
            on_end(idx, res)
            if res.method == 'apf':          # Ctrl-C once its first runs are passed on
                passed.extend(res.names)
                raise KeyboardInterrupt
        return real(*args, on_end=pass_on, **kwargs)
    monkeypatch.setattr(S, 'simulate', interrupted_in_the_second_method)
    (tmp_path / 'wall.yaml').write_text(WALL_WORLD)          # apf: stuck at 9 s
    (tmp_path / 'open.yaml').write_text(WALL_WORLD.split('obstacles:')[0])   # reached at 12 s
    out = tmp_path / 'o'
    rc = cli.main(['run', str(tmp_path / 'wall.yaml'), str(tmp_path / 'open.yaml'), '--methods',
                   'elliptic,apf', '--no-replan', '--stuck-time', '4', '--t-max', '30',
                   '--out', str(out), '--no-progress'])
    assert rc == 130 and passed == ['wall']
    kept = list(iter_jsonl(out / 'results.jsonl', ['elliptic', 'apf']))
    assert [(w['world'], list(w['methods'])) for w in kept] == [('wall', ['elliptic', 'apf']),
                                                                ('open', ['elliptic'])]
    err = capsys.readouterr().err
    assert 'keeps the 3 runs received before the interrupt, in 2 worlds (1 with all 2 methods)' in err
    assert 'results.json was not written' in err and not (out / 'results.json').exists()
    assert cli.main(['report', str(out), '--gallery', '0']) == 0      # from results.jsonl
    text = (out / 'report.md').read_text()
    assert 'holds 3 runs in 2 worlds (1 with every method)' in text
    assert 'Not measured: the run did not finish.' in text


def test_a_survey_stopped_before_any_run_ended_says_there_is_nothing_to_report(
        tmp_path, monkeypatch, capsys):
    import ellipse_nav.benchmark.survey as S

    def interrupted_at_once(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(S, 'simulate', interrupted_at_once)
    (tmp_path / 'wall.yaml').write_text(WALL_WORLD)
    out = tmp_path / 'o'
    rc = cli.main(['run', str(tmp_path / 'wall.yaml'), '--methods', 'elliptic', '--no-replan',
                   '--out', str(out), '--no-progress'])
    assert rc == 130
    err = capsys.readouterr().err
    assert 'no run had ended before the interrupt' in err and 'benchmark report' not in err
    assert cli.main(['report', str(out), '--gallery', '0']) == 2     # refused, not a crash
    assert 'holds no runs' in capsys.readouterr().err
    assert not (out / 'report.md').exists()


def test_the_runs_of_a_world_are_merged_in_world_order(tmp_path):
    lines = [{'meta': {'options': {}}},
             {'index': 1, 'world': 'b', 'methods': {'apf': {'outcome': 'stuck'}}},
             {'index': 0, 'world': 'a', 'methods': {'dwa': {'outcome': 'reached'}}},
             {'index': 0, 'world': 'a', 'methods': {'apf': {'outcome': 'reached'}}}]
    path = tmp_path / 'results.jsonl'
    path.write_text(''.join(json.dumps(x) + '\n' for x in lines) + '{"index": 1, "wor')
    merged = list(iter_jsonl(path, ['apf', 'dwa']))                 # the torn last line dropped
    assert [(w['world'], list(w['methods'])) for w in merged] == [('a', ['apf', 'dwa']),
                                                                  ('b', ['apf'])]
    path.write_text(path.read_text() + '\n' + json.dumps(lines[1]) + '\n')
    with pytest.raises(ValueError, match='line 5 is not JSON'):
        list(iter_jsonl(path, ['apf', 'dwa']))
    old = tmp_path / 'old.jsonl'                          # one line a world, every method in it
    old.write_text(json.dumps({'world': 'a', 'methods': {'apf': {}, 'dwa': {}}}) + '\n')
    assert list(iter_jsonl(old, ['apf', 'dwa'])) == [{'world': 'a', 'methods': {'apf': {},
                                                                                  'dwa': {}}}]


def test_the_report_promises_no_bound_on_how_far_the_shortest_path_is_above_the_optimum(survey):
    # the pessimistic grid can close a passage: world 19 of seed 0 is 11 % too long at h = 0.02
    text = (survey / 'report.md').read_text()
    assert 'at most 2.7 % above the optimum' not in text
    assert 'by how much is not bounded' in text and '0.022 m more than R_R' in text


def test_the_report_names_the_tight_margin_and_the_navigator_s_own(survey):
    from ellipse_nav.core.control import NavGains
    text = (survey / 'report.md').read_text()
    assert 'no path keeping R_R + 0.06 m of clearance ("tight")' in text
    assert NavGains().margin == 0.05 and "the navigator's Margin here is 0.05 m" in text
    assert "narrower than the navigator's clearance" not in text


FAT_WORLD = """name: fat
arena: [0, 5, 0, 5]
robot: {x: 0.5, y: 0.5, theta: 0.785, radius: 0.2}
target: {x: 4.5, y: 4.5, radius: 0.05}
obstacles:
  - {x: 2.5, y: 2.5, A: 0.4, B: 0.1, omega: -0.785}
  - {x: 1.5, y: 1.6, A: 0.3, B: 0.1, omega: 0.0}
"""


def test_run_drives_a_world_s_own_robot_size(tmp_path, capsys):
    # with the survey's R_R (0.065) for a 0.2 m robot, the navigator left it no room: collision
    fat = tmp_path / 'fat.yaml'
    fat.write_text(FAT_WORLD)
    rc = cli.main(['run', str(fat), '--methods', 'elliptic', '--out', str(tmp_path / 'o'),
                   '--no-progress'])
    assert rc == 0
    data = json.loads((tmp_path / 'o' / 'results.json').read_text())
    run = data['worlds'][0]['methods']['elliptic']
    assert run['outcome'] == 'reached' and run['min_clearance'] > 0.01, run
    assert data['meta']['options']['robot'] == [0.2, 0.05]
    assert data['meta']['parameters']['elliptic']['robot_radius'] == 0.2


def test_run_refuses_worlds_of_different_robot_sizes_in_one_batch(tmp_path, capsys):
    files = []
    for radius in (0.2, 0.1):
        files.append(tmp_path / f'r{radius}.yaml')
        files[-1].write_text(FAT_WORLD.replace('radius: 0.2', f'radius: {radius}')
                             .replace('name: fat', f'name: r{radius}'))
    rc = cli.main(['run', *map(str, files), '--out', str(tmp_path / 'o'), '--no-progress'])
    assert rc == 2
    assert 'different robot or target radii' in capsys.readouterr().err
    assert not (tmp_path / 'o').exists()


@pytest.mark.skipif(not Path('/proc/self/stat').exists(), reason='needs /proc (Linux)')
def test_ctrl_c_while_the_workers_send_their_runs_ends_the_survey(tmp_path):
    """The parent stops reading the workers' queue at SIGINT: their exit must not wait on it."""
    import os
    import signal
    import time
    args = [sys.executable, '-m', 'ellipse_nav.benchmark.cli', 'survey', '--runs', '200',
            '--obstacles', '8', '--methods', 'apf', '--jobs', '2', '--out', str(tmp_path),
            '--no-progress']
    # first the oracle's verdicts, cached in the directory: the second run only simulates
    subprocess.run(args + ['--t-max', '0.1'], check=True, capture_output=True, timeout=300)
    proc = subprocess.Popen(args + ['--t-max', '8'], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while len(_workers(proc.pid)) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.1)
        assert len(_workers(proc.pid)) >= 2, 'the workers never started'
        # the batches' 200 runs all end together at t_max: the first one written (after the
        # options line) means the workers are sending theirs now
        results = tmp_path / 'results.jsonl'

        def sending():
            return results.exists() and len(results.read_text().splitlines()) >= 2
        while not sending() and time.monotonic() < deadline + 60.0:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.01)
        assert sending(), 'no run ever ended'
        proc.send_signal(signal.SIGINT)          # the parent only, as `kill -INT` does
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail('the survey hung after SIGINT')
        assert rc == 130, proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_the_regenerate_command_keeps_the_run_s_own_settings(survey):
    # the fixture's survey: --seed 2 --obstacles 8 --t-max 30, the rest at the defaults
    text = (survey / 'report.md').read_text()
    line = next(x for x in text.splitlines() if 'One command regenerates' in x)
    command = line.split('this page: `')[1].split('`')[0]
    assert command.startswith('benchmark survey --runs 1000 --obstacles 8 --seed 2 --t-max 30 '
                              '--methods elliptic,apf'), command
    assert '--sim-seed' not in command and '--no-replan' not in command


def test_a_smaller_survey_leaves_no_world_of_a_larger_one_to_replay(tmp_path):
    worlds = tmp_path / 'worlds'
    worlds.mkdir()
    (worlds / 'survey-s0-0999.yaml').write_text('left by a 1000-world survey\n')
    (worlds / 'notes.yaml').write_text('not the survey\'s\n')
    base = ['survey', '--obstacles', '4', '--methods', 'apf', '--t-max', '1', '--out',
            str(tmp_path), '--no-progress']
    assert cli.main(base + ['--runs', '2', '--noise', '-1', '0']) == 2     # refused: untouched
    assert (worlds / 'survey-s0-0999.yaml').exists()
    assert cli.main(base + ['--runs', '2']) == 0
    assert sorted(p.name for p in worlds.iterdir()) == ['notes.yaml', 'survey-s0-0000.yaml',
                                                         'survey-s0-0001.yaml']


def test_shortest_compares_the_path_ratios_with_a_finer_oracle(survey, monkeypatch, capsys):
    from ellipse_nav.benchmark import report
    data = json.loads((survey / 'results.json').read_text())
    reached = {m: [w['methods'][m] for w in data['worlds']
                   if w['methods'][m]['outcome'] == 'reached'] for m in METHODS}
    shortest = {w['file']: w['oracle']['shortest'] for w in data['worlds']}
    # a finer oracle whose shortest paths are all 10 % shorter than the survey's
    monkeypatch.setattr(report, '_finer_verdicts', lambda files, h: [
        ('path', shortest[f'worlds/{f.name}'] / 1.1) for f in files])
    stats = report.finer_shortest(survey, 0.01, jobs=1)
    for m, runs in reached.items():
        if not runs:
            assert m not in stats
            continue
        ratios = [r['path_length'] / r['shortest'] for r in runs]
        assert stats[m]['n'] == len(runs)
        assert stats[m]['mean'] == pytest.approx(sum(ratios) / len(ratios))
        assert stats[m]['mean_finer'] == pytest.approx(1.1 * stats[m]['mean'])
        assert stats[m]['longer_mean'] == pytest.approx(0.1)
        assert stats[m]['longer_5pct'] == len(runs)


def test_shortest_runs_the_finer_oracle_and_prints_every_method(survey, capsys):
    assert cli.main(['shortest', str(survey), '--grid', '0.01']) == 0
    out = capsys.readouterr().out
    data = json.loads((survey / 'results.json').read_text())
    for m in METHODS:
        if any(w['methods'][m]['outcome'] == 'reached' for w in data['worlds']):
            assert f'{m}: ' in out and ' at 0.01 m ' in out, out
    assert cli.main(['shortest', str(survey), '--grid', '0']) == 2


def test_clearance_brackets_every_solvable_world_a_method_did_not_reach(survey, monkeypatch,
                                                                        capsys):
    from ellipse_nav.benchmark import report
    data = json.loads((survey / 'results.json').read_text())
    failed = {w['file']: [m for m, r in w['methods'].items() if r['outcome'] != 'reached']
              for w in data['worlds'] if w['oracle']['status'] == 'path'}
    failed = {f: m for f, m in failed.items() if m}
    assert failed, 'the fixture survey has no solvable world a method missed'
    asked = []
    # a way keeping 1-2 cm in the first world asked about, 4 cm in the others
    monkeypatch.setattr(report, '_widest', lambda f, h: asked.append(f.name) or (
        (0.01, 0.02, None) if len(asked) == 1 else (0.04, math.inf, None)))
    assert cli.main(['clearance', str(survey), '--guard', '0.03']) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [json.loads(line) for line in out if line.startswith('{')]
    assert sorted(r['file'] for r in rows) == sorted(failed)
    assert sorted(f'worlds/{n}' for n in asked) == sorted(failed)
    first = next(r for r in rows if r['file'] == f'worlds/{asked[0]}')
    assert (first['kept'], first['lost']) == (0.01, 0.02)
    for m in {m for ms in failed.values() for m in ms}:
        n = sum(m in ms for ms in failed.values())
        closed = int(m in first['not_reached'])
        line = next(s for s in out if s.startswith(f'{m}: '))
        assert f'{m}: {n} solvable worlds not reached; no way keeping 0.03 m beyond R_R in ' \
               f'{closed}, a way keeping it in {n - closed},' in line, line
    assert cli.main(['clearance', str(survey), '--grid', '-1']) == 2


def test_clearance_reports_a_world_the_oracle_cannot_decide_and_goes_on(survey, monkeypatch,
                                                                        capsys):
    from ellipse_nav.benchmark import oracle
    calls = []

    def widest(world, h):
        calls.append(world.name)
        if len(calls) == 1:
            raise ValueError('a grid too large')
        return 0.04, math.inf
    monkeypatch.setattr(oracle, 'widest_clearance', widest)
    assert cli.main(['clearance', str(survey)]) == 1
    out = capsys.readouterr().out.splitlines()
    rows = [json.loads(s) for s in out if s.startswith('{')]
    assert len(rows) == len(calls) >= 2
    assert rows[0]['error'] == 'a grid too large' and rows[0]['kept'] is None
    assert all('error' not in r and r['kept'] == 0.04 for r in rows[1:])
    assert f'{len(rows)} worlds (1 the oracle could not decide)' in out[-1]
