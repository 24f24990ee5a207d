"""``bringup``: start, watch and stop the whole ellipse_nav graph (no launch files).

Examples
--------
Simulated Khepera III on the default world, to the target, with plots::

    bringup --sim --until-goal --timeout 120 --record /tmp/run1

The real robot on a serial port, the camera tracker running elsewhere::

    bringup --robot --port /dev/ttyUSB0

Two robots on one graph::

    bringup --sim --ns k3_1 --world default &
    bringup --sim --ns k3_2 --world wall &

Every child is ``<executable> --ros-args --params-file <config> [-r __ns:=NS]``
in its own process group; its output is prefixed ``[name]``. When a child
dies, the others are stopped in order (controller, bridge: wheels to zero,
..., simulated robot last) and bringup exits non-zero naming it. SIGINT,
SIGTERM, SIGHUP or SIGQUIT stops everything within 5 s, also during start-up.
If bringup itself dies (SIGKILL), the kernel sends every child SIGTERM
(Linux, see :mod:`ellipse_nav.parent_death`).

Exit codes: 0 success (target reached with ``--until-goal``, or a clean
stop), 1 a node died (also during start-up), 2 bad arguments or start-up
failure (a node not ready in time, an executable missing), 3 collision
(outcome ``collision``, or ``left_arena``: the disc at a side of the arena), 4 timeout, 5 stopped by a signal before the end of an ``--until-goal``
mission. With ``--until-goal`` every end but 2 prints the JSON line.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, MutableMapping, Sequence

import numpy as np

from ellipse_nav.bringup_support import (ChildDied, ChildSpec, StartupInterrupted, Supervisor,
                                         describe_exit, load_config, normalise_ns)
from ellipse_nav.core.control import fit_bounds
from ellipse_nav.resources import config_path

EXIT_OK, EXIT_NODE_DIED, EXIT_USAGE, EXIT_COLLISION, EXIT_TIMEOUT, EXIT_INTERRUPTED = \
    0, 1, 2, 3, 4, 5

STOP_ORDER = (('navigation_controller',), ('khepera_bridge',),
              ('action_selector', 'ellipse_estimator', 'camera_pose_adapter'),
              ('fake_khepera',))
"""Stop stages: the controller (no new command), the bridge (wheels to zero before the
port closes), the other nodes together, the simulated robot last."""

FAKE_DEVICE_PARAM = 'device_path'
FAKE_WORLD_PARAM = 'world_file'
BRIDGE_PORT_PARAM = 'port'

STOP_SIGNALS = tuple(getattr(signal, name) for name in ('SIGINT', 'SIGTERM', 'SIGHUP', 'SIGQUIT')
                     if hasattr(signal, name))
"""Signals that stop everything cleanly: SIGHUP (the terminal or ssh session went away) and
SIGQUIT (Ctrl-\\) must not kill bringup and leave the nodes driving."""


def fake_device_path(ns: str) -> str:
    """Return the pseudo-terminal path of the fake robot for namespace ``ns``."""
    ns = normalise_ns(ns).strip('/').replace('/', '_')
    return '/tmp/fake_khepera' + (f'_{ns}' if ns else '')


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    p = argparse.ArgumentParser(
        prog='bringup', description='Start the ellipse_nav node graph (simulated or real Khepera III).')
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument('--sim', action='store_true', help='simulated robot (fake_khepera on a pty)')
    mode.add_argument('--robot', action='store_true', help='real robot on --port, real camera')
    p.add_argument('--world', type=Path, default=None,
                   help='world file for --sim, or the name of a shipped one (default, wall, '
                        'u_trap, moving; default: default)')
    p.add_argument('--port', default=None,
                   help=f'serial port of the real robot (default: a params file\'s '
                        f'khepera_bridge port, else {ROBOT_PORT})')
    p.add_argument('--ns', default='', help='namespace of this robot, e.g. k3_1')
    p.add_argument('--goal', nargs=2, type=float, metavar=('X', 'Y'), default=None,
                   help='target centre [m] (default: the world target with --sim; with '
                        '--robot the robot waits for a goal message on <ns>/goal)')
    p.add_argument('--until-goal', action='store_true',
                   help='exit when the target is reached (0), on collision, timeout or node death')
    p.add_argument('--timeout', type=float, default=300.0, help='[s] limit for --until-goal')
    p.add_argument('--record', type=Path, default=None,
                   help='directory for trajectory/modes/Lyapunov CSV and plots')
    p.add_argument('--params-file', action='append', default=[], type=Path, metavar='FILE',
                   help='your own parameters, "<node>: ros__parameters: {...}" for any of the '
                        'nodes, over the shipped config (repeatable; --param wins)')
    p.add_argument('--param', action='append', default=[], metavar='NODE:NAME=VALUE',
                   help='override one parameter, e.g. navigation_controller:mu=2.0 (repeatable)')
    return p


def parse_params_files(paths: list[Path]) -> dict[str, dict[str, Any]]:
    """Read ``--params-file`` files into ``{node: {name: value}}``, later files winning.

    Each maps node names (``navigation_controller``, or ``/navigation_controller``)
    to ``ros__parameters``, as config/<node>.yaml does; only the values given
    change, the shipped config gives the rest.

    Parameters
    ----------
    paths : list of pathlib.Path
        The files, in the order given.

    Returns
    -------
    dict
        ``{node: {name: value}}``.

    Raises
    ------
    ValueError
        If a file cannot be read or does not have that shape (the message names it).
    """
    import yaml
    out: dict[str, dict[str, Any]] = {}
    for path in paths:
        try:
            with open(path, encoding='utf-8') as stream:
                data = yaml.safe_load(stream)
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f'--params-file {path}: {exc}') from None
        if not isinstance(data, dict) or not data:
            raise ValueError(f'--params-file {path}: expected "<node>: ros__parameters:" mappings')
        for key, body in data.items():
            params = body.get('ros__parameters') if isinstance(body, dict) else None
            if not isinstance(params, dict):
                raise ValueError(f'--params-file {path}: {key!r} needs a "ros__parameters:" '
                                 f'mapping')
            out.setdefault(str(key).strip('/'), {}).update(params)
    return out


def parse_overrides(items: list[str]) -> dict[str, dict[str, Any]]:
    """Parse ``NODE:NAME=VALUE`` items (VALUE read as YAML) into ``{node: {name: value}}``."""
    import yaml
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        try:
            node, rest = item.split(':', 1)
            name, text = rest.split('=', 1)
        except ValueError:
            raise ValueError(f'--param {item!r}: expected NODE:NAME=VALUE') from None
        out.setdefault(node.strip(), {})[name.strip()] = yaml.safe_load(text)
    return out


ROBOT_PORT = '/dev/ttyUSB0'
"""The real robot's port when neither ``--port`` nor a params file gives one."""


def child_specs(args: argparse.Namespace, world: Any) -> list[ChildSpec]:
    """Return the children in start order for the parsed arguments."""
    files, cli = parse_params_files(args.params_file), parse_overrides(args.param)
    goal: dict[str, Any] = {}
    robot: dict[str, Any] = {}
    if args.goal is not None:
        goal = {'goal_x': float(args.goal[0]), 'goal_y': float(args.goal[1]),
                'use_goal_parameters': True}
        if world is not None:              # another centre, the world's radius
            goal['target_radius'] = float(world.target_radius)
    elif world is not None:
        goal = {'goal_x': float(world.target[0]), 'goal_y': float(world.target[1]),
                'target_radius': float(world.target_radius), 'use_goal_parameters': True}
    else:                    # a real robot, no goal given: it waits for one on `goal`
        goal = {'use_goal_parameters': False}
    if world is not None:
        robot = {'robot_radius': float(world.robot_radius)}
    specs: list[ChildSpec] = []
    if args.sim:
        device = fake_device_path(args.ns)
        stale = _link_identity(device)   # a link left by a killed run must not count as ready
        specs.append(ChildSpec('fake_khepera', 'fake_khepera',
                               {FAKE_WORLD_PARAM: str(args.world), FAKE_DEVICE_PARAM: device},
                               ready=lambda: os.path.exists(device)
                               and _link_identity(device) != stale,
                               ready_timeout=15.0))
        port = device
    else:
        port = args.port or files.get('khepera_bridge', {}).get(BRIDGE_PORT_PARAM) or ROBOT_PORT
    specs += [
        ChildSpec('khepera_bridge', 'khepera_bridge', {BRIDGE_PORT_PARAM: port}),
        ChildSpec('camera_pose_adapter', 'camera_pose_adapter', camera_sizes(world)),
        ChildSpec('ellipse_estimator', 'ellipse_estimator', room_walls(world)),
        ChildSpec('action_selector', 'action_selector', {**goal, **robot}),
        ChildSpec('navigation_controller', 'navigation_controller', {**goal, **robot}),
    ]
    _apply_user_values(specs, files, cli, world)
    return specs


def mission_goal(specs: Sequence[ChildSpec]) -> tuple[float, float] | None:
    """The goal the controller starts with ``(x, y)`` [m], or None if it waits for one.

    Parameters
    ----------
    specs : sequence of ChildSpec
        From :func:`child_specs` (``--goal``, the world's target, or a goal
        given as parameters).

    Returns
    -------
    (float, float) or None
    """
    values = _controller_values(specs)
    if not values.get('use_goal_parameters', True):
        return None
    try:
        return float(values['goal_x']), float(values['goal_y'])
    except (KeyError, TypeError, ValueError):
        return None


GOAL_NAMES = ('goal_x', 'goal_y')


def _apply_user_values(specs: list[ChildSpec], files: dict[str, dict[str, Any]],
                       cli: dict[str, dict[str, Any]], world: Any) -> None:
    """Put the user's values into ``specs``: shipped config < files < bringup's < ``--param``.

    bringup's own values (``--port``, ``--goal``, the world's with ``--sim``)
    win over a params file, which is for the rest; ``--param`` wins over
    both. Each source is checked (names the node declares, a goal given whole)
    and shared between the two Algorithm 1 nodes on its own, so that a
    ``--param`` for one of them also replaces a file's value for the other.
    A value the user gave is never lowered by :func:`world_fit`.

    Raises
    ------
    ValueError
        Naming the source, the node and the parameter.
    """
    names = {s.name for s in specs}
    for source, given in (('--params-file', files), ('--param', cli)):
        for node, values in given.items():
            if node not in names:
                raise ValueError(f'{source}: unknown node {node!r} (nodes: '
                                 f'{", ".join(sorted(names))}; the bare node name, with '
                                 f'--ns too)')
            _check_names(source, node, values)
            half = [k for k in GOAL_NAMES if k in values]
            if len(half) == 1:
                raise ValueError(f'{source} {node}:{half[0]} without '
                                 f'{({*GOAL_NAMES} - {half[0]}).pop()}: give the goal whole')
        _share(given)
    for spec in specs:
        # bringup's own values win over a file, but its "wait for a goal" is only a default
        waits = spec.params.get('use_goal_parameters') is False
        from_file = {k: v for k, v in files.get(spec.name, {}).items()
                     if k not in spec.params or (k == 'use_goal_parameters' and waits)}
        own = cli.get(spec.name, {})
        mine = {**from_file, **own}
        given_goal = any(k in mine for k in GOAL_NAMES)
        spec.params.update(mine)
        # a goal given as parameters is used, unless the same source says to wait for one
        if any(k in own for k in GOAL_NAMES) and 'use_goal_parameters' not in own:
            spec.params['use_goal_parameters'] = True
        elif any(k in from_file for k in GOAL_NAMES) and 'use_goal_parameters' not in mine:
            spec.params['use_goal_parameters'] = True
        if waits and spec.name in WORLD_FITTED and spec.params.get('use_goal_parameters') \
                and not given_goal:
            raise ValueError(f'{spec.name}: use_goal_parameters true without goal_x and goal_y '
                             f'would send the real robot to the shipped config\'s goal: give '
                             f'them (or --goal X Y)')
        if world is not None and spec.name in WORLD_FITTED:
            fit = world_fit({**load_config(spec.name), **spec.params})
            spec.params.update({k: v for k, v in fit.items() if k not in mine})


RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')
"""Parameters rclpy declares on every node (not in config/*.yaml)."""


def _check_names(source: str, node: str, values: dict[str, Any]) -> None:
    """Refuse a name ``node`` does not declare (its config lists them all).

    rclpy ignores a value for an undeclared parameter without a word, so a
    misspelt gain would run the mission on the default.

    Parameters
    ----------
    source : str
        ``--param`` or ``--params-file``, for the message.
    node : str
    values : dict
        ``{name: value}`` given for ``node``.

    Raises
    ------
    ValueError
        With the closest declared names.
    """
    import difflib
    known = load_config(node)
    if not known:              # no config file: the node's defaults, names unknown here
        return
    for name in values:
        if name not in known and name not in RCLPY_PARAMETERS:
            lower = {k.lower(): k for k in known}
            close = [lower[k] for k in difflib.get_close_matches(name.lower(), list(lower), n=3)]
            hint = f'; did you mean {", ".join(close)}?' if close else ''
            raise ValueError(f'{source} {node}:{name}: {node} has no parameter {name!r}{hint} '
                             f'(its parameters are in config/{node}.yaml)')


def _share(overrides: dict[str, dict[str, Any]]) -> None:
    """Give a value set for one of the two Algorithm 1 nodes to the other as well.

    ``action_selector`` declares only what it must agree on with
    ``navigation_controller`` (goal, radii, margin, R3/R14 settings): a goal
    or margin given to one alone would split the graph (the controller
    driving while the selector reports ``idle``). A name set for each node is
    left as given.
    """
    pair = WORLD_FITTED
    shared = set(load_config(pair[0])) & set(load_config(pair[1]))
    for me, other in (pair, pair[::-1]):
        for name, value in list(overrides.get(me, {}).items()):
            if name in shared and name not in overrides.get(other, {}):
                overrides.setdefault(other, {})[name] = value


def _controller_values(specs: Sequence[ChildSpec]) -> dict[str, Any]:
    """The parameters ``navigation_controller`` starts with: its config, then bringup's."""
    spec = next(s for s in specs if s.name == 'navigation_controller')
    return {**load_config(spec.name), **spec.params}


def _controller_lengths(specs: Sequence[ChildSpec], *names: str) -> list[float] | None:
    """The controller's ``names`` as started [m]; None if they are not numbers."""
    values = _controller_values(specs)
    try:
        return [float(values[n]) for n in names]
    except (KeyError, TypeError, ValueError):
        return None


def influence_growth(specs: Sequence[ChildSpec]) -> float | None:
    """R_R + Margin of the controller as started, for the plots' ellipses of influence.

    Parameters
    ----------
    specs : sequence of ChildSpec
        From :func:`child_specs`.

    Returns
    -------
    float or None
        What the plots add to each semi-axis [m]; None if the values are not
        numbers (the node refuses them).
    """
    values = _controller_lengths(specs, 'robot_radius', 'margin')
    return None if values is None else values[0] + values[1]


def robot_radii(specs: Sequence[ChildSpec]) -> tuple[float, float]:
    """R_R and R_T of the controller as started, for a real robot's plot.

    Parameters
    ----------
    specs : sequence of ChildSpec
        From :func:`child_specs`.

    Returns
    -------
    (float, float)
        [m]; the defaults (0.065, 0.05) where the values are not numbers.
    """
    values = _controller_lengths(specs, 'robot_radius', 'target_radius')
    return (0.065, 0.05) if values is None else (values[0], values[1])


WORLD_FITTED = ('action_selector', 'navigation_controller')
"""Nodes whose bounded gains :func:`world_fit` lowers to a simulated world's radii."""


def world_fit(values: dict[str, Any]) -> dict[str, float]:
    """The bounded gains of ``values`` that a world's radii make invalid, lowered to fit.

    A world file sets ``robot_radius`` and ``target_radius``; the config's
    ``l1``, ``xi`` and R3's ``handover_distance`` may not fit a small target
    or robot, and the node would refuse to start. They are lowered to
    :func:`~ellipse_nav.core.control.fit_bounds`, the bounds
    ``NavGains.fitted`` applies for ``simulate`` and ``benchmark`` on the
    same world; a value set with
    ``--param`` is kept (and refused by the node if it does not fit).

    Parameters
    ----------
    values : dict
        A node's parameters (its config with bringup's values applied).

    Returns
    -------
    dict
        Only the gains that change, ``{name: value}`` [m].
    """
    try:
        r_r, r_t, margin = (float(values[k]) for k in ('robot_radius', 'target_radius',
                                                        'margin'))
        current = {k: float(values[k]) for k in ('l1', 'xi', 'handover_distance')
                   if k in values}
    except (KeyError, TypeError, ValueError):
        return {}                 # not numbers: the node refuses them, with its reason
    return {k: b for k, b in fit_bounds(r_r, r_t, margin).items()
            if k in current and current[k] > b}


def _link_identity(path: str) -> tuple[int, int, int] | None:
    """The identity of the link ``path`` itself: (device, inode, ctime [ns]); None if absent.

    fake_khepera makes a new link and renames it over ``path``, so its link
    has a new inode even when it points where a stale one did (the next
    ``openpty`` usually gets the same ``/dev/pts/N``): the target cannot tell
    them apart.
    """
    try:
        st = os.lstat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_ctime_ns


def room_walls(world: Any) -> dict[str, Any]:
    """The estimator's walls for a simulated world: its arena's sides, as the benchmark has them.

    ``fake_khepera`` stops the robot's disc at a side as at an obstacle, so
    the navigator must know the sides (on the real robot, set ``walls`` and
    ``arena`` in config/ellipse_estimator.yaml to the room).
    """
    if world is None:
        return {}
    return {'walls': True, 'arena': [float(v) for v in np.asarray(world.arena)]}


def camera_sizes(world: Any) -> dict[str, Any]:
    """The camera adapter's table of known obstacle sizes for a simulated world.

    ``fake_khepera`` reports obstacle ``i`` of the world file as camera
    detection ``i``; its semi-axes are the table's row ``i``.
    """
    if world is None or world.n_obstacles == 0:
        return {}
    return {'obstacle_sizes': [float(v) for v in np.asarray(world.obstacles)[:, 2:4].ravel()]}


class _Stop:
    """Set by any of :data:`STOP_SIGNALS`: the supervision loop then stops everything."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, signum, _frame) -> None:
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum is not None


DDS_TRANSPORTS = 'FASTDDS_BUILTIN_TRANSPORTS'
"""Fast DDS's choice of built-in transports (Fast DDS 2.13 and later, so Jazzy's)."""


def transport_environment(environ: MutableMapping[str, str]) -> str | None:
    """Make the graph talk over UDP only, unless the user chose Fast DDS's transports.

    With Fast DDS's default transports (shared memory and UDP), a mission
    run (README command 1) saw every process's ``publish`` block for 0.29 to
    0.33 s at once, about 50 ms after the robot first moved, in 12 of 30
    runs (a pose 0.3 s old in 7: the controller stops one step); with UDP
    only, no stale pose in 18 runs (and no blocked ``publish`` in the 14
    timed), and the pose -> cmd_vel latency no worse (docs/experiments.md).
    Tools started from another shell keep the default transports and still
    talk to the graph over UDP.

    Parameters
    ----------
    environ : MutableMapping[str, str]
        The environment to adjust (``os.environ``; the children inherit it).

    Returns
    -------
    str or None
        A line for the log when the variable was set here, else None.
    """
    if DDS_TRANSPORTS in environ:
        return None
    environ[DDS_TRANSPORTS] = 'UDPv4'
    return (f'{DDS_TRANSPORTS}=UDPv4 for this graph (shared memory stalled publishing; '
            f'set {DDS_TRANSPORTS}, e.g. to DEFAULT, to choose yourself)')


def world_path(given: Path | None) -> Path:
    """The world file for ``--world``: a path, or the name of a shipped world.

    ``--world wall`` (or ``wall.yaml``) is ``config/worlds/wall.yaml`` of the
    installed package, from any working directory; a file of that name in
    the working directory wins.

    Parameters
    ----------
    given : pathlib.Path or None
        ``--world`` as given (None: the default room).

    Returns
    -------
    pathlib.Path
        The absolute path of the world file.

    Raises
    ------
    FileNotFoundError
        If neither exists; the message lists the shipped worlds.
    """
    if given is None:
        return config_path('worlds', 'default.yaml').resolve()
    if given.is_file():
        return given.resolve()
    if given.parent != Path('.') or not given.name:
        raise FileNotFoundError(f'--world {given}: no such file')
    name = given.name if given.suffix == '.yaml' else f'{given.name}.yaml'
    shipped = config_path('worlds', name)
    if shipped.is_file():
        return shipped.resolve()
    names = sorted(p.stem for p in config_path('worlds', 'default.yaml').parent.glob('*.yaml'))
    raise FileNotFoundError(f'--world {given}: no such file, and no shipped world of that '
                            f'name (shipped: {", ".join(names)})')


def run(argv: list[str] | None = None) -> int:
    """Run bringup; return the process exit code."""
    args = build_parser().parse_args(argv)
    world = None
    try:
        if args.sim:
            from ellipse_nav.world_files import load_world
            args.world = world_path(args.world)
            world = load_world(args.world)
        elif args.world is not None:
            raise ValueError('--world is for --sim: a real room is given to ellipse_estimator '
                             '(walls, arena, static_map parameters)')
        specs = child_specs(args, world)
        if args.robot and args.until_goal and mission_goal(specs) is None:
            raise ValueError('--robot --until-goal needs a goal: --goal X Y (or goal_x and '
                             'goal_y in a params file or --param)')
        if args.record:
            args.record.mkdir(parents=True, exist_ok=True)    # a bad --record fails now
    except (ValueError, OSError) as exc:
        print(f'[bringup] error: {exc}', file=sys.stderr)
        return EXIT_USAGE

    stop = _Stop()
    previous = {s: signal.signal(s, stop) for s in STOP_SIGNALS}
    sup = Supervisor(args.ns, STOP_ORDER)
    monitor = None
    code = EXIT_OK
    try:
        if args.until_goal or args.record:
            from ellipse_nav.bringup_monitor import MissionMonitor
            monitor = MissionMonitor(args.ns, world, sim=args.sim,
                                     goal=mission_goal(specs),
                                     influence=influence_growth(specs),
                                     robot=robot_radii(specs))
            if args.record:
                try:
                    monitor.record_to(args.record)   # streamed: a killed bringup keeps its record
                except OSError as exc:
                    print(f'[bringup] error: --record {args.record}: {exc}', file=sys.stderr)
                    args.record = None
                    return EXIT_USAGE
            monitor.start()
        code = start_all(sup, specs, stop, monitor, args)
        if code is None:
            sup.log(f'all {len(specs)} nodes started in namespace {sup.ns}')
            if args.robot and mission_goal(specs) is None:
                sup.log(f'no --goal: the robot stands still until a goal arrives on '
                        f'{sup.ns.rstrip("/")}/goal (geometry_msgs/PoseStamped)')
            code = supervise(sup, stop, monitor, args)
    finally:
        sup.stop()
        if monitor is not None:
            monitor.shutdown()
            if args.record:
                monitor.record(args.record, sup.log)
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


def start_all(sup: Supervisor, specs: list[ChildSpec], stop: _Stop, monitor: Any,
              args: argparse.Namespace) -> int | None:
    """Start the children in order; None when all run, else the exit code (as :func:`supervise`)."""
    try:
        for spec in specs:
            sup.start(spec, should_abort=lambda: bool(stop))
    except StartupInterrupted:
        return interrupted(sup, stop, monitor, args, ' during start-up')
    except ChildDied as exc:
        return node_died(sup, exc.name, exc.code, monitor, args, ' during start-up')
    except (RuntimeError, FileNotFoundError) as exc:
        sup.log(f'start-up failed: {exc}')
        return EXIT_USAGE
    return None


def node_died(sup: Supervisor, name: str, rc: int, monitor: Any, args: argparse.Namespace,
              when: str = '') -> int:
    """Say that ``name`` died (return code ``rc``), with the JSON line under --until-goal."""
    sup.log(f'{name} died{when} ({describe_exit(rc)}): stopping the others')
    if monitor is not None and args.until_goal:
        monitor.print_summary('node_died', culprit=name)
    return EXIT_NODE_DIED


def interrupted(sup: Supervisor, stop: _Stop, monitor: Any, args: argparse.Namespace,
                when: str = '') -> int:
    """Say which signal stopped bringup, with the JSON line under --until-goal."""
    sup.log(f'{signal.Signals(stop.signum).name} received{when}: stopping')
    if monitor is not None and args.until_goal:
        monitor.print_summary('interrupted')
        return EXIT_INTERRUPTED   # the mission did not end
    return EXIT_OK


def supervise(sup: Supervisor, stop: _Stop, monitor: Any, args: argparse.Namespace) -> int:
    """Watch the children until a stop request, a death, or the mission's end."""
    start = time.monotonic()
    while True:
        dead = sup.first_dead()
        if dead is not None:
            return node_died(sup, *dead, monitor, args)
        if stop:
            return interrupted(sup, stop, monitor, args)
        if monitor is not None and args.until_goal:
            outcome = monitor.outcome
            if outcome == 'reached':
                monitor.print_summary('reached')
                return EXIT_OK
            if outcome in ('collision', 'left_arena'):
                monitor.print_summary(outcome)
                return EXIT_COLLISION
            if time.monotonic() - start > args.timeout:
                monitor.print_summary('timeout')
                return EXIT_TIMEOUT
        sup.wait_any(0.05)


def main(args: list[str] | None = None) -> None:
    """Console entry point: the graph's transports (:func:`transport_environment`), then run."""
    note = transport_environment(os.environ)
    if note:
        print(f'[bringup] {note}', flush=True)
    sys.exit(run(args if args is not None else sys.argv[1:]))


if __name__ == '__main__':
    main()
