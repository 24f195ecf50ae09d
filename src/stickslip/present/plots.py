"""The paper's figures (Figs. 2-9 and the appendix) as matplotlib functions.

Single-panel functions take ``ax=None`` and return the Axes they drew on (a new figure
when ``ax`` is None); multi-panel functions take ``axes=None`` and return an array of
Axes. Time is in tau_c, lengths in d, forces in m d / tau_c^2. The Agg backend is used,
so nothing needs a display.

Labels, groups and figure panels of the measures come from
`stickslip.measures.registry`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.cm import ScalarMappable  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from stickslip.measures import registry  # noqa: E402
from stickslip.model.frame import SYSTEM, Cell, Frame, min_image_x  # noqa: E402

if TYPE_CHECKING:
    import pandas as pd

    from stickslip.forecast.results import ForecastResult, SplitResult

TAU = r"$\tau_c$"
_F = r"m d/$\tau_c^2$"
_S = r"m/$\tau_c^2$"
_V = r"d/$\tau_c$"

_UNITS = {"1": "", "tau_c": TAU, "d / tau_c": _V, "d / tau_c^2": r"d/$\tau_c^2$",
          "m d / tau_c^2": _F, "m / tau_c^2": _S, "m d^2 / tau_c^2": r"m d$^2$/$\tau_c^2$",
          "d": "d"}  # fmt: skip
_PALETTE = plt.get_cmap("tab10").colors


def _colors() -> dict[str, tuple]:
    """A colour per drawn measure: the main-text figures cycle through the palette in
    figure order, the appendix figures start again."""
    drawn = registry.precursors()
    main = [m.name for m in drawn if not m.figure.startswith("A")]
    appendix = [m.name for m in drawn if m.figure.startswith("A")]
    return {m: _PALETTE[k % 10] for names in (main, appendix) for k, m in enumerate(names)}


COLORS = _colors()
FN_CMAP = "inferno_r"
WALL_COLOR = "tab:blue"


def label(measure: str, *, derivative: bool = False) -> str:
    """Axis label 'symbol [unit]' of a measure (d/dt of it with ``derivative``)."""
    known = registry.BY_NAME.get(measure)
    symbol, unit = (known.symbol, _UNITS[known.unit]) if known else (measure, "")
    if derivative:
        symbol = rf"d{symbol}/d$t$"
        unit = f"{unit}/{TAU}" if unit else f"1/{TAU}"
    return f"{symbol} [{unit}]" if unit else symbol


def _ax(ax, figsize=(5.0, 3.2)):
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


def _grid(n: int, ncols: int, axes) -> np.ndarray:
    if axes is not None:
        return np.asarray(axes).reshape(-1)
    panel = (3.4 if ncols > 1 else 5.0, 2.3)
    nrows = -(-n // ncols)
    fig, grid = plt.subplots(
        nrows, ncols, figsize=(panel[0] * ncols, panel[1] * nrows), layout="constrained",
        squeeze=False, sharex=True,
    )  # fmt: skip
    for extra in grid.reshape(-1)[n:]:
        extra.set_visible(False)
    return grid.reshape(-1)[:n]


def _tag(ax, k: int) -> None:
    """Panel letter (a), (b), ... above the upper-right corner (clear of data and offsets)."""
    ax.set_title(f"({chr(97 + k)})", loc="right", fontsize=9, pad=2)


def _sci(ax) -> None:
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useMathText=True)


def delta_t_label(ax) -> None:
    ax.set_xlabel(rf"$\Delta t$ [{TAU}]")


# ----------------------------------------------------------------------------- wall series


def plot_series(time, values, *, onsets=(), t0=None, ylabel="", ax=None, color="k") -> plt.Axes:
    """One time series; onset sample indices as red dots, ``t0`` as a red vertical line."""
    ax = _ax(ax)
    time, values = np.asarray(time), np.asarray(values)
    ax.plot(time, values, color=color, lw=0.8)
    onsets = np.asarray(onsets, dtype=int)
    if onsets.size:
        ax.plot(time[onsets], values[onsets], "o", color="red", ms=4, zorder=3)
    if t0 is not None:
        ax.axvline(t0, color="red", lw=1)
    ax.set_ylabel(ylabel)
    _sci(ax)
    return ax


def plot_wall(time, x, y, vx, onsets=(), *, t_range=None, t0=None, axes=None) -> np.ndarray:
    """Wall x, y and v_x stacked (Fig. 2 with ``onsets``; Fig. 3 with ``t0`` and a range)."""
    time = np.asarray(time)
    keep = slice(None)
    if t_range is not None:
        keep = np.flatnonzero((time >= t_range[0]) & (time <= t_range[1]))
        onsets = [o - keep[0] for o in onsets if keep[0] <= o <= keep[-1]]
        keep = slice(keep[0], keep[-1] + 1)
    if axes is None:
        _, axes = plt.subplots(3, 1, figsize=(6.4, 5.4), sharex=True, layout="constrained")
    axes = np.asarray(axes).reshape(-1)
    for k, (name, series) in enumerate((("wall_x", x), ("wall_y", y), ("wall_vx", vx))):
        plot_series(time[keep], np.asarray(series)[keep], onsets=onsets, t0=t0,
                    ylabel=label(name), ax=axes[k])  # fmt: skip
        _tag(axes[k], k)
    axes[-1].set_xlabel(f"$t$ [{TAU}]")
    return axes


def plot_event(delta_t, values, *, ylabel="", inset=False, ax=None, color="k") -> plt.Axes:
    """One measure around one slip against Delta t (a panel of Fig. 5); ``inset`` zooms
    into Delta t < 0."""
    ax = _ax(ax)
    delta_t, values = np.asarray(delta_t), np.asarray(values)
    ax.plot(delta_t, values, color=color, lw=0.9, marker=".", ms=2)
    ax.axvline(0.0, color="red", lw=0.8)
    ax.set_ylabel(ylabel)
    _sci(ax)
    before = delta_t < 0
    if inset and before.sum() > 2:
        sub = ax.inset_axes([0.08, 0.45, 0.45, 0.45])
        sub.plot(delta_t[before], values[before], color=color, lw=0.8)
        sub.tick_params(labelsize=6)
        sub.yaxis.get_offset_text().set_fontsize(6)
        _sci(sub)
    return ax


# ----------------------------------------------------------------------------- statistics


def plot_epoch(stats, measure: str, *, ax=None, derivative=False, color=None) -> plt.Axes:
    """Mean of a measure over slip events against Delta t, standard errors as error bars."""
    ax = _ax(ax)
    mean, sem = stats.mean(measure).to_numpy(), stats.sem(measure).to_numpy()
    ax.errorbar(stats.delta_t, mean, yerr=np.nan_to_num(sem), color=color or COLORS.get(measure),
                marker="o", ms=2, lw=0.8, elinewidth=0.6, capsize=0)  # fmt: skip
    ax.set_ylabel(label(measure, derivative=derivative))
    _sci(ax)
    return ax


def plot_epoch_grid(stats, measures, *, ncols=2, derivative=False, axes=None) -> np.ndarray:
    """One `plot_epoch` panel per measure, lettered (a), (b), ... (Figs. 6-9, appendix)."""
    measures = [m for m in measures if f"{m}_mean" in stats.frame.columns]
    axes = _grid(len(measures), ncols, axes)
    for k, (m, ax) in enumerate(zip(measures, axes, strict=True)):
        plot_epoch(stats, m, ax=ax, derivative=derivative)
        _tag(ax, k)
    for ax in axes[-ncols:]:
        delta_t_label(ax)
    return axes


# ----------------------------------------------------------------------------- networks



def periodic_segments(positions, edges, box: float) -> tuple[np.ndarray, np.ndarray]:
    """Line segments of edges in a box periodic in x: (S, 2, 2) and the edge of each.

    Each edge is drawn from particle i to the nearest image of j; when that end lies
    outside [0, box) a second segment, from the image of i to j, is added.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    p_i, p_j = positions[edges[:, 0]], positions[edges[:, 1]]
    d = min_image_x(p_j - p_i, box)
    end_x = p_i[:, 0] + d[:, 0]
    cross = np.flatnonzero((end_x < 0) | (end_x >= box))
    seg = np.stack([p_i, p_i + d], axis=1)
    image = np.stack([p_j[cross] - d[cross], p_j[cross]], axis=1)
    return np.concatenate([seg, image]), np.concatenate([np.arange(len(edges)), cross])


def _disks(ax, positions, radii, colors, box: float):
    """Disks as circles in data units, with their periodic images near x = 0 and x = box."""
    left = np.flatnonzero(positions[:, 0] < radii)
    right = np.flatnonzero(positions[:, 0] > box - radii)
    idx = np.concatenate([np.arange(len(radii)), left, right])
    pos = np.concatenate([positions, positions[left] + [box, 0], positions[right] - [box, 0]])
    return ax.add_collection(EllipseCollection(
        2 * radii[idx], 2 * radii[idx], np.zeros(idx.size), units="xy", offsets=pos,
        offset_transform=ax.transData, facecolors=np.asarray(colors)[idx],
        edgecolors="0.6", linewidths=0.3,
    ))  # fmt: skip


def plot_network(cell: Cell, positions, edges, weights, *, ax=None, norm=None, cmap=FN_CMAP,
                 colorbar=True, cbar_label="", title=None) -> plt.Axes:  # fmt: skip
    """A weighted network drawn on the particles: system disks grey, wall disks blue,
    edges as segments whose width and colour grow with the weight (Fig. 4)."""
    ax = _ax(ax, figsize=(5.0, 4.5))
    positions = np.asarray(positions, dtype=float)
    weights = np.asarray(weights, dtype=float)
    norm = norm or Normalize(0.0, float(weights.max()) if weights.size else 1.0)
    draw_network(ax, cell, positions, edges, weights, norm, cmap)
    y, r = positions[:, 1], cell.radii.max()
    ax.set(xlim=(0, cell.box_width), ylim=(y.min() - r, y.max() + r), aspect="equal",
           xlabel="$x$ [d]", ylabel="$y$ [d]")  # fmt: skip
    if title:
        ax.set_title(title, fontsize=10)
    if colorbar:
        ax.figure.colorbar(ScalarMappable(norm, cmap), ax=ax, label=cbar_label, shrink=0.8)
    return ax


def draw_network(ax, cell: Cell, positions, edges, weights, norm, cmap=FN_CMAP) -> list:
    """Add the disks and edges of `plot_network` to ``ax``; returns the two collections."""
    box = cell.box_width
    colors = np.where((cell.kind == SYSTEM)[:, None], [[0.93, 0.93, 0.93, 1.0]],
                      [matplotlib.colors.to_rgba(WALL_COLOR)])  # fmt: skip
    disks = _disks(ax, positions, cell.radii, colors, box)
    segs, which = periodic_segments(positions, edges, box)
    scaled = np.clip(norm(np.asarray(weights)[which]), 0.0, 1.0) if which.size else np.zeros(0)
    order = np.argsort(scaled)  # strongest on top
    lines = LineCollection(segs[order], linewidths=0.3 + 2.7 * scaled[order], cmap=cmap,
                           norm=Normalize(0.0, 1.0), capstyle="round")  # fmt: skip
    lines.set_array(scaled[order])
    ax.add_collection(lines)
    return [disks, lines]


def network_pair(cell: Cell, frame: Frame, next_frame: Frame):
    """(FN edges, FN weights, DFN edges, DFN weights) of a frame and the one after it."""
    from stickslip.measures.networks import differential_force_network, force_network

    fn_edges, fn_w = force_network(cell, frame)
    dfn_edges, dfn_w = differential_force_network(cell, frame, next_frame)
    return fn_edges, fn_w, dfn_edges, dfn_w


def plot_force_networks(cell: Cell, pairs, titles, *, axes=None) -> np.ndarray:
    """Fig. 4: FN (top row) and DFN (bottom row) of each (frame, next frame) pair.

    Each row shares one colour scale; the DFN scale is much smaller than the FN one.
    """
    nets = [network_pair(cell, a, b) for a, b in pairs]
    n = len(nets)
    if axes is None:
        height = 2 * 3.2 * _aspect(cell, pairs[0][0].positions) + 0.8
        _, axes = plt.subplots(2, n, figsize=(4.2 * n, height), layout="constrained",
                               squeeze=False)  # fmt: skip
    axes = np.asarray(axes).reshape(2, n)
    for row, (k_w, what, unit) in enumerate(((1, "FN", "$f_n$"), (3, "DFN", r"$|\Delta f_n|$"))):
        vmax = max((float(net[k_w].max()) for net in nets if net[k_w].size), default=1.0)
        norm = Normalize(0.0, vmax or 1.0)
        for col, ((frame, _), net, title) in enumerate(zip(pairs, nets, titles, strict=True)):
            plot_network(cell, frame.positions, net[k_w - 1], net[k_w], ax=axes[row, col],
                         norm=norm, colorbar=False, title=f"{what}, {title}")  # fmt: skip
        axes[row, 0].figure.colorbar(ScalarMappable(norm, FN_CMAP), ax=axes[row, :],
                                     label=f"{unit} [{_F}]", shrink=0.8)  # fmt: skip
    return axes


def _aspect(cell: Cell, positions) -> float:
    y = np.asarray(positions)[:, 1]
    return float(np.clip((np.ptp(y) + 1.0) / cell.box_width, 0.15, 1.5))


def plot_persistence(pd0, pd1, *, ax=None, title=None) -> plt.Axes:
    """Persistence diagrams PD0 (components) and PD1 (loops; death 0) of a force network."""
    ax = _ax(ax, figsize=(3.6, 3.4))
    pd0, pd1 = np.reshape(pd0, (-1, 2)), np.reshape(pd1, (-1, 2))
    ax.scatter(pd0[:, 0], pd0[:, 1], s=10, label=r"PD$_0$", color="tab:blue", alpha=0.7)
    ax.scatter(pd1[:, 0], pd1[:, 1], s=10, marker="^", label=r"PD$_1$", color="tab:orange",
               alpha=0.7)  # fmt: skip
    top = max(float(np.max(pd0, initial=0)), float(np.max(pd1, initial=0))) * 1.05 or 1.0
    ax.plot([0, top], [0, top], color="0.5", lw=0.8)
    ax.set(xlim=(0, top), ylim=(-0.03 * top, top), aspect="equal",
           xlabel=f"birth [{_F}]", ylabel=f"death [{_F}]")  # fmt: skip
    ax.legend(loc="upper left", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return ax


# ----------------------------------------------------------------------------- forecast


FORECAST_FIGURES = {"roc": "forecast_roc.png", "lead_times": "forecast_lead_times.png"}


def forecast_figures(result: ForecastResult, out: Path, names: dict[str, str] | None = None,
                     baselines=None) -> dict:  # fmt: skip
    """The forecast's ROC curves per scored horizon of its primary split and its sustained
    lead-time histograms as PNG files in `out` (`names`: "roc" and "lead_times" to file
    names, default FORECAST_FIGURES); returns `names`, or {} for a result without scores.
    `baselines`: the sets drawn dashed (default stickslip.forecast.driver.BASELINES)."""
    if names is None:
        names = FORECAST_FIGURES
    if baselines is None:
        from stickslip.forecast.labels import BASELINES as baselines
    split = result.primary
    hs = [h for h, r in split.horizons.items() if r.roc is not None]
    if not hs:
        return {}
    draws = {"roc": _plot_roc, "lead_times": _plot_leads}
    for key, png in names.items():
        draw = draws[key]
        fig, axes = plt.subplots(1, len(hs), figsize=(4 * len(hs), 3.6), squeeze=False)
        for ax, h in zip(axes[0], hs, strict=True):
            draw(ax, split, h, baselines)
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / png, dpi=110)
        plt.close(fig)
    return dict(names)


def _plot_roc(ax, split: SplitResult, h: str, baselines) -> None:
    horizon = split.horizons[h]
    for name, roc in horizon.roc.items():
        style = "--" if name in baselines else "-"
        ax.plot(roc.fpr, roc.tpr, style, label=f"{name} ({horizon.sets[name].auc:.2f})")
    ax.plot([0, 1], [0, 1], ":", color="0.6")
    ax.set(xlabel="false-positive rate", ylabel="true-positive rate",
           title=f"slip within {h} " + r"$\tau_c$")  # fmt: skip


def _plot_leads(ax, split: SplitResult, h: str, baselines) -> None:
    leads = split.horizons[h].lead_times
    values = {n: [v for v in lt.sustained if v is not None] for n, lt in leads.items()}
    pooled = np.concatenate([[0.1, 10.0], *values.values()])
    bins = np.geomspace(max(pooled.min(), 0.05), pooled.max() * 1.5, 25)
    for name in ("all", "local", *baselines):
        if values.get(name):
            ax.hist(values[name], bins=bins, histtype="step", label=name)
    ax.set_xscale("log")
    ax.set(
        xlabel=r"lead time ($\tau_c$)",
        ylabel="test slips",
        title=f"H = {h} " + r"$\tau_c$, " + f"{split.false_alarm:.0%} false alarms",
    )


# ----------------------------------------------------------------------------- animation


def animate_slip(cell: Cell, pairs, path, *, t0: float, fps: int = 8, dpi: int = 80) -> Path:
    """GIF of the FN and the DFN through one slip, one GIF frame per (frame, next frame)
    pair. Fixed colour scales (the DFN scale saturates at its 98th percentile so that the
    pre-slip changes stay visible)."""
    pairs = list(pairs)
    frames = [a for a, _ in pairs]
    nets = [network_pair(cell, a, b) for a, b in pairs]
    fn_norm = Normalize(0.0, max(float(np.max(n[1], initial=0)) for n in nets) or 1.0)
    dfn_all = np.concatenate([n[3] for n in nets])
    dfn_norm = Normalize(0.0, float(np.percentile(dfn_all, 98)) if dfn_all.size else 1.0)
    aspect = _aspect(cell, frames[0].positions)
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.6 * aspect + 1.2), layout="constrained",
                             dpi=dpi)  # fmt: skip
    panels = ((axes[0], fn_norm, "FN", "$f_n$"), (axes[1], dfn_norm, "DFN", r"$|\Delta f_n|$"))
    artists = {}
    for k, (ax, norm, what, sym) in enumerate(panels):
        e, w = nets[0][2 * k : 2 * k + 2]
        plot_network(cell, frames[0].positions, e, w, ax=ax, norm=norm, colorbar=False,
                     title=what)  # fmt: skip
        ax.set(xticks=[], yticks=[], xlabel="", ylabel="")  # ticks cost most of a frame
        fig.colorbar(ScalarMappable(norm, FN_CMAP), ax=ax, label=f"{sym} [{_F}]", shrink=0.8,
                     location="bottom")  # fmt: skip
    fig.canvas.draw()
    fig.set_layout_engine("none")  # keep the first frame's layout: much faster

    def draw(i: int):
        for k, (ax, norm, what, _) in enumerate(panels):
            for artist in artists.get(k, list(ax.collections)):
                artist.remove()
            e, w = nets[i][2 * k : 2 * k + 2]
            artists[k] = draw_network(ax, cell, frames[i].positions, e, w, norm)
            ax.set_title(f"{what}, Δt = {frames[i].time - t0:+.1f} τc", fontsize=10)
        return []

    anim = FuncAnimation(fig, draw, frames=len(nets), blit=False)
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return path


def save(fig_or_ax, stem, *, formats=("png", "pdf"), pdf_dir=None, dpi=110) -> list[Path]:
    """Save a figure as ``stem.png`` and (in ``pdf_dir`` if given) ``stem.pdf``; close it."""
    fig = getattr(fig_or_ax, "figure", fig_or_ax)
    if isinstance(fig_or_ax, np.ndarray):
        fig = fig_or_ax.reshape(-1)[0].figure
    stem = Path(stem)
    written = []
    for fmt in formats:
        folder = Path(pdf_dir) if (pdf_dir is not None and fmt != "png") else stem.parent
        target = folder / f"{stem.name}.{fmt}"
        fig.savefig(target, dpi=dpi)
        written.append(target)
    plt.close(fig)
    return written


# ----------------------------------------------------------------------------- sweeps


def plot_regime_map(summary: pd.DataFrame, keys: list[str], path) -> Path:
    """A grid of the sweep's points (``keys[0]`` across, ``keys[1]`` up), each cell
    coloured by regime and labelled with its slip count; saved as PNG."""
    xs, ys = (list(dict.fromkeys(summary[k])) for k in keys)
    colours = {"stick-slip": "tab:red", "steady sliding": "tab:blue", "creep/stick": "0.75"}
    fig, ax = plt.subplots(figsize=(1.2 * len(xs) + 2.5, 1.0 * len(ys) + 1.8))
    for row in summary.itertuples(index=False):
        values = row._asdict()
        x, y = xs.index(values[keys[0]]), ys.index(values[keys[1]])
        ax.add_patch(plt.Rectangle((x - 0.45, y - 0.45), 0.9, 0.9,
                                   color=colours[values["regime"]]))  # fmt: skip
        ax.text(x, y, f"{values['slips']}", ha="center", va="center")
    ax.set(xlim=(-0.5, len(xs) - 0.5), ylim=(-0.5, len(ys) - 0.5), xlabel=keys[0],
           ylabel=keys[1], xticks=range(len(xs)), yticks=range(len(ys)))  # fmt: skip
    ax.set_xticklabels([f"{v:g}" if isinstance(v, float) else str(v) for v in xs])
    ax.set_yticklabels([f"{v:g}" if isinstance(v, float) else str(v) for v in ys])
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    ax.legend(handles, list(colours), loc="upper left", bbox_to_anchor=(1.02, 1), frameon=False)
    ax.set_title("regime (number: slips)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
