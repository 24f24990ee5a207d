"""Figures of simulated runs (matplotlib, Agg backend, PNG files).

- :func:`plot_trajectory`: obstacles, their ellipses of influence (dashed),
  start, target and the path coloured by the active controller, like Fig 7
  of Adouane et al. (2011).
- :func:`plot_lyapunov`: V1 and V2 over time with the avoidance phases
  shaded, like their Fig 9.
- :func:`plot_wall_comparison`: one wall avoided with a circle and with an
  ellipse of influence side by side, like their Figs 2 and 8.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Ellipse, Patch  # noqa: E402

from ellipse_nav.core.simulation import (MODE_ATTRACTION, MODE_AVOIDANCE,  # noqa: E402
                                         MODE_REACHED, SimResult)
from ellipse_nav.core.world import World  # noqa: E402

__all__ = ['MODE_COLOURS', 'plot_trajectory', 'plot_lyapunov', 'plot_wall_comparison',
           'draw_world', 'draw_path']

#: Path colour per controller mode.
MODE_COLOURS = {MODE_ATTRACTION: '#1f77b4', MODE_AVOIDANCE: '#d62728', MODE_REACHED: '#2ca02c'}
_MODE_LABELS = {MODE_ATTRACTION: 'attraction to the target', MODE_AVOIDANCE: 'obstacle avoidance',
                MODE_REACHED: 'target reached'}


def _ellipse_patch(e, **kw) -> Ellipse:
    return Ellipse((e[0], e[1]), 2 * e[2], 2 * e[3], angle=np.degrees(e[4]), **kw)


def draw_world(ax, world: World, *, influence: float | None = 0.125, obstacles=None,
               circular: bool = False) -> None:
    """Draw arena, obstacles (filled), ellipses of influence (dashed), start and target.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    world : World
    influence : float or None
        R_R + Margin [m] added to each semi-axis for the ellipse of influence;
        None draws none.
    obstacles : array_like, shape (N, 5), optional
        Obstacles to draw instead of ``world.obstacles`` (e.g. final positions).
    circular : bool
        Draw the circles of influence of the bounding circles instead.
    """
    obs = world.obstacles if obstacles is None else np.asarray(obstacles)
    x0, x1, y0, y1 = world.arena
    ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.5, color='k'))
    for e in obs:
        ax.add_patch(_ellipse_patch(e, facecolor='0.55', edgecolor='0.2', lw=0.8, zorder=2))
        if influence is not None:
            g = e.copy()
            if circular:
                g[3], g[4] = g[2], 0.0
            g[2] += influence
            g[3] += influence
            ax.add_patch(_ellipse_patch(g, fill=False, ls='--', lw=0.8, edgecolor='0.35',
                                        zorder=2))
    ax.add_patch(Circle(world.target, world.target_radius, facecolor='#2ca02c', alpha=0.35,
                        edgecolor='#2ca02c', zorder=3))
    ax.plot(*world.target, marker='x', color='#2ca02c', ms=6, zorder=4)
    ax.add_patch(Circle(world.robot[:2], world.robot_radius, fill=False, edgecolor='k', zorder=4))
    ax.annotate('', xy=world.robot[:2] + 1.6 * world.robot_radius
                * np.array([np.cos(world.robot[2]), np.sin(world.robot[2])]),
                xytext=world.robot[:2], arrowprops=dict(arrowstyle='->', color='k'), zorder=4)
    ax.set_xlim(x0 - 0.05, x1 + 0.05)
    ax.set_ylim(y0 - 0.05, y1 + 0.05)
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.grid(True, lw=0.3, alpha=0.5)


def draw_path(ax, xy: np.ndarray, mode: np.ndarray | None = None, *, colour: str | None = None,
              lw: float = 2.0, label: str | None = None) -> None:
    """Draw a path, coloured per segment by controller mode (or one colour).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    xy : array_like, shape (T, 2)
    mode : array_like of int, shape (T,), optional
    colour : str, optional
        Single colour (used when ``mode`` is None).
    """
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        ax.plot(xy[:, 0], xy[:, 1], 'o', color=colour or 'k', label=label)
        return
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    if mode is None:
        cols = [colour or 'k'] * len(seg)
    else:
        m = np.asarray(mode)[:len(seg)]
        cols = [MODE_COLOURS.get(int(k), '0.5') for k in m]
    ax.add_collection(LineCollection(seg, colors=cols, linewidths=lw, zorder=5, label=label,
                                     capstyle='round'))


def _save(fig, path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=120, bbox_inches='tight')
    plt.close(fig)
    return p


def _trace(result: SimResult):
    if result.trace is None:
        raise ValueError('the result has no trace: run simulate(..., record=True)')
    return result.trace


def plot_trajectory(world: World, result: SimResult, path, *, index: int = 0,
                    influence: float | None = 0.125, title: str | None = None) -> Path:
    """Plot one world's run: obstacles, ellipses of influence, path by mode (Fig 7).

    Parameters
    ----------
    world : World
    result : SimResult
        With a trace (``record=True``).
    path : str or pathlib.Path
        PNG file to write.
    index : int
        World index in ``result``.
    influence : float or None
        R_R + Margin [m] for the dashed ellipses of influence.
    title : str, optional

    Returns
    -------
    pathlib.Path
    """
    tr = _trace(result)
    xy = tr.path(index)[:, :2]
    mode = tr.mode[:len(xy), index]
    aspect = np.ptp(world.arena[2:]) / max(np.ptp(world.arena[:2]), 1e-9)
    fig, ax = plt.subplots(figsize=(7, 7 * aspect + 0.8))
    final_obs = None
    if tr.obstacles is not None:
        final_obs = tr.obstacles[len(xy) - 1, index, :world.n_obstacles]
        for e in world.obstacles:  # start positions, faint
            ax.add_patch(_ellipse_patch(e, facecolor='none', edgecolor='0.6', ls=':', lw=0.8))
        for j in range(world.n_obstacles):
            c = tr.obstacles[:len(xy), index, j, :2]
            if np.ptp(c, axis=0).max() > 1e-6:
                ax.plot(c[:, 0], c[:, 1], ':', color='0.4', lw=0.8)
    circular = result.method == 'circular'
    draw_world(ax, world, influence=influence, obstacles=final_obs, circular=circular)
    draw_path(ax, xy, mode)
    ax.plot(*xy[-1], 'o', color='k', ms=4, zorder=6)
    perceived_drawn = False
    if tr.perceived is not None:
        for e in tr.perceived[len(xy) - 1, index]:
            if np.all(np.isfinite(e)):
                ax.add_patch(_ellipse_patch(e, fill=False, edgecolor='#9467bd', lw=1.2, zorder=4))
                perceived_drawn = True
    handles = [Line2D([], [], color=MODE_COLOURS[k], lw=2, label=_MODE_LABELS[k])
               for k in (MODE_ATTRACTION, MODE_AVOIDANCE)]
    handles += [Patch(facecolor='0.55', edgecolor='0.2', label='obstacle'),
                Line2D([], [], color='0.35', ls='--', lw=0.8,
                       label='circle of influence' if circular else 'ellipse of influence'),
                Patch(facecolor='#2ca02c', alpha=0.35, label='target')]
    if perceived_drawn:
        handles.append(Line2D([], [], color='#9467bd', lw=1.2, label='perceived (IR fit, final)'))
    ax.legend(handles=handles, loc='upper center', bbox_to_anchor=(0.5, -0.09), ncol=3,
              fontsize=8, frameon=False)
    m = result.metrics(index)
    clear = m['min_clearance']
    if clear is not None and math.isfinite(clear):
        clear_text = f'min clearance {clear * 100:.1f} cm'
    else:        # no obstacle at all, or no ground truth to measure it by (the real robot)
        clear_text = 'no obstacles' if world.n_obstacles == 0 else 'clearance not measured'
    ax.set_title(title or (
        f'{world.name}: {result.method} limit cycles, {result.perception} perception\n'
        f'{m["outcome"]} at t = {m["time"]:.1f} s, path {m["path_length"]:.2f} m, {clear_text}'))
    return _save(fig, path)


def _shade_modes(ax, t, mode):
    av = np.asarray(mode) == MODE_AVOIDANCE
    if not av.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], av.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color=MODE_COLOURS[MODE_AVOIDANCE],
                   alpha=0.12, lw=0)


def plot_lyapunov(result: SimResult, path, *, index: int = 0, title: str | None = None) -> Path:
    """Plot V1 = d^2/2 and V2 = theta_e^2/2 over time, avoidance shaded (Fig 9).

    Parameters
    ----------
    result : SimResult
        With a trace.
    path : str or pathlib.Path
    index : int

    Returns
    -------
    pathlib.Path
    """
    tr = _trace(result)
    n = len(tr.path(index))
    t = tr.t[:n]
    mode = tr.mode[:n, index]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.plot(t, tr.v1[:n, index], color=MODE_COLOURS[MODE_ATTRACTION], lw=1.5)
    a1.set_ylabel(r'$V_1 = d^2/2$ [m$^2$]')
    a2.plot(t, tr.v2[:n, index], color=MODE_COLOURS[MODE_AVOIDANCE], lw=1.2)
    a2.set_ylabel(r'$V_2 = \theta_e^2/2$ [rad$^2$]')
    a2.set_xlabel('time [s]')
    for ax in (a1, a2):
        _shade_modes(ax, t, mode)
        ax.grid(True, lw=0.3, alpha=0.5)
    a1.legend(handles=[Patch(color=MODE_COLOURS[MODE_AVOIDANCE], alpha=0.25,
                             label='obstacle avoidance active')], loc='upper right', fontsize=8)
    m = result.metrics(index)
    a1.set_title(title or f'{m["world"]}: Lyapunov functions ({result.method}, {m["outcome"]})')
    return _save(fig, path)


def plot_wall_comparison(world: World, results: Mapping[str, SimResult], path, *,
                         influence: float = 0.125, index: int = 0,
                         title: str | None = None) -> Path:
    """The same world avoided by several methods, one panel each (Figs 2 and 8).

    Parameters
    ----------
    world : World
    results : mapping method label -> SimResult (with traces)
        e.g. ``{'circular': r_c, 'elliptic': r_e}``; a result whose method
        is ``'circular'`` shows circles of influence.
    path : str or pathlib.Path
    influence : float
        R_R + Margin [m].
    index : int

    Returns
    -------
    pathlib.Path
    """
    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 6 * np.ptp(world.arena[2:])
                                            / np.ptp(world.arena[:2]) + 1.0), squeeze=False,
                             layout='constrained')
    for ax, (label, res) in zip(axes[0], results.items()):
        tr = _trace(res)
        xy = tr.path(index)[:, :2]
        draw_world(ax, world, influence=influence, circular=res.method == 'circular')
        draw_path(ax, xy, tr.mode[:len(xy), index])
        m = res.metrics(index)
        ax.set_title(f'{label}: {m["outcome"]}, path {m["path_length"]:.2f} m, '
                     f'{m["time"]:.1f} s')
    fig.suptitle(title or f'{world.name}: circle vs ellipse of influence')
    return _save(fig, path)
