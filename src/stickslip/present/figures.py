"""The report's figures: which of the paper's figures a RunAnalysis supports, drawn
(stickslip.present.plots) into PNG and PDF files, each with its caption.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis.run_analysis import (
    ANIMATION_SPAN,
    Featured,
    RunAnalysis,
    network_rows,
)
from stickslip.analysis.slips import SlipEvents
from stickslip.measures import registry
from stickslip.present import plots

EVENT_SPAN = (-20.0, 5.0)  # Delta t range of the single-event figure (Fig. 5)


@dataclass(frozen=True)
class Figure:
    """One figure of the page: file stem (PNG beside index.html), caption, paper figure."""

    stem: str
    caption: str
    paper: str
    ext: str = "png"
    has_pdf: bool = True

    @property
    def src(self) -> str:
        return f"{self.stem}.{self.ext}"




def _save(out: Path, drawn, stem: str) -> None:
    plots.save(drawn, out / stem, pdf_dir=out / "pdf")


def wall_figures(out: Path, wall, events: SlipEvents, featured, table) -> list[Figure]:
    """Fig. 2 (wall series with onsets), and Figs. 3 and 5 around the featured event."""
    t = wall["time"]
    onsets = events.onsets
    stop = t[onsets[min(4, len(onsets) - 1)]] + 40.0 if len(onsets) else t[-1]
    _save(
        out,
        plots.plot_wall(t, wall["x"], wall["y"], wall["vx"], onsets, t_range=(t[0], stop)),
        "fig02_wall",
    )
    figs = [
        Figure(
            "fig02_wall",
            "Top wall (a) x, (b) y, (c) v<sub>x</sub> over the first "
            "slips; red dots: detected slip onsets t<sub>0</sub>.",
            "Fig. 2",
        )
    ]
    if featured is None:
        return figs
    t0 = float(table["time"].iloc[featured])
    _save(
        out,
        plots.plot_wall(t, wall["x"], wall["y"], wall["vx"], t0=t0, t_range=(t0 - 20.0, t0 + 60.0)),
        "fig03_event_wall",
    )
    _save(out, event_panels(table, featured), "fig05_event")
    return figs + [
        Figure(
            "fig03_event_wall",
            "Wall (a) x, (b) y, (c) v<sub>x</sub> around the slip "
            "shown in detail; red line: its onset t<sub>0</sub>.",
            "Fig. 3",
        ),
        Figure(
            "fig05_event",
            "The same slip against Δt = t − t<sub>0</sub>: (a) wall "
            "v<sub>x</sub> (inset: Δt &lt; 0), (b) W2B0, (c) RMN.",
            "Fig. 5",
        ),
    ]


def event_panels(table: pd.DataFrame, row: int) -> np.ndarray:
    """Fig. 5: wall v_x (with inset), W2B0 and RMN around one onset."""
    dt = table["time"].to_numpy() - table["time"].iloc[row]
    keep = (dt >= EVENT_SPAN[0]) & (dt <= EVENT_SPAN[1])
    measures = [m for m in ("wall_vx", "W2B0", "RMN") if m in table.columns]
    _, axes = plots.plt.subplots(
        len(measures),
        1,
        figsize=(6.0, 2.1 * len(measures)),
        sharex=True,
        layout="constrained",
        squeeze=False,
    )
    axes = axes.reshape(-1)
    for k, m in enumerate(measures):
        plots.plot_event(
            dt[keep],
            table[m].to_numpy()[keep],
            ylabel=plots.label(m),
            inset=m == "wall_vx",
            ax=axes[k],
        )
    plots.delta_t_label(axes[-1])
    return axes


_APPENDIX = {"A1": "Appendix, contact number", "A2": "Appendix, stress",
             "A3": "Appendix, energies"}  # fmt: skip
# stem, the paper's figure number, columns, derivative, caption (the panels in the
# registry's figure order)
STAT_FIGURES = (
    ("fig06_wall_mean", "6", 1, False,
     "Mean wall (a) v<sub>x</sub> and (b) a<sub>x</sub> before slips."),
    ("fig07_global", "7", 2, False,
     "Global measures before slips: (a) spring force f<sub>s</sub>, (b) wall y, "
     "(c) F<sub>t</sub>/F<sub>n</sub>, (d) RMN, (e) TP0, (f) TP1."),
    ("fig08_global_derivatives", "7", 2, True,
     "Time derivatives of the global measures of Fig. 7 (same order and colours)."),
    ("fig09_local", "9", 2, False,
     "Local, time-differential measures before slips: (a) W2B0, (b) W2B1, "
     "(c) f<sub>plr</sub>, (d) f<sub>ptb</sub>, (e) r<sub>bc</sub>, (f) f<sub>bc</sub>, "
     "(g) mean particle speed, (h) its standard deviation."),
    ("figA1_contacts", "A1", 1, False, "Contacts per particle Z before slips."),
    ("figA2_stress", "A2", 2, False,
     "Cauchy stress before slips (tension positive): (a) σ<sub>xx</sub>, "
     "(b) |σ<sub>xy</sub>|, (c) |σ<sub>yx</sub>|, (d) σ<sub>yy</sub>."),
    ("figA3_energy", "A3", 1, False,
     "Ratio of kinetic to potential energy E<sub>k</sub>/E<sub>p</sub> before slips."),
)  # fmt: skip


def statistics_figures(out: Path, analysis: RunAnalysis) -> list[Figure]:
    """Figs. 6-9 and the appendix figures: means over events with standard errors."""
    stats, deriv = analysis.stats, analysis.derivatives
    note = f" Means over {stats.n_used} slip events; error bars: standard errors."
    figs = []
    for stem, number, ncols, derivative, caption in STAT_FIGURES:
        measures = registry.figure(number)
        paper = f"Fig. {number}" if number[0].isdigit() else _APPENDIX[number]
        if not any(m in stats.measures for m in measures):
            continue
        source = deriv if derivative else stats
        _save(
            out, plots.plot_epoch_grid(source, measures, ncols=ncols, derivative=derivative), stem
        )
        figs.append(Figure(stem, caption + note, paper))
    return figs


def frame_figures(out: Path, featured: Featured) -> list[Figure]:
    """Fig. 4 (FN and DFN at t0 - 4 and t0), their persistence diagrams, the animation."""
    if not featured.networks:
        return []
    times = featured.table["time"].to_numpy()
    t0 = float(times[featured.row])
    rows = network_rows(times, featured.row)
    titles = [_at(times[k] - t0) for k in rows]
    _save(out, plots.plot_force_networks(featured.cell, list(featured.networks), titles),
          "fig04_networks")  # fmt: skip
    _, axes = plots.plt.subplots(1, 2, figsize=(7.0, 3.5), layout="constrained")
    for ax, diagrams, title in zip(axes, featured.diagrams, titles, strict=True):
        plots.plot_persistence(*diagrams, ax=ax, title=title)
    _save(out, axes, "fig04_persistence")
    figs = [
        Figure(
            "fig04_networks",
            "Force network FN (top) and differential force network DFN "
            "(bottom) at t<sub>0</sub> − 4 τ<sub>c</sub> and t<sub>0</sub>; wall disks "
            "blue; edge width and colour grow with the force (each row one scale).",
            "Fig. 4",
        ),
        Figure(
            "fig04_persistence",
            "Persistence diagrams PD<sub>0</sub> (components) and "
            "PD<sub>1</sub> (loops, death 0) of the force networks of Fig. 4.",
            "Sec. 3.3",
        ),
    ]
    if featured.animation:
        figs.append(animation(out, featured.cell, list(featured.animation), t0))
    return figs


def _at(offset: float) -> str:
    """'t = t0 - 4' style title of a frame at t0 + offset."""
    if abs(offset) < 1e-6:
        return "$t = t_0$"
    return f"$t = t_0 {'-' if offset < 0 else '+'} {abs(offset):.3g}$"


def animation(out: Path, cell, pairs, t0: float) -> Figure:
    """slip.gif: FN and DFN from Delta t = -8 to +3 around the featured onset."""
    plots.animate_slip(cell, pairs, out / "slip.gif", t0=t0)
    return Figure(
        "slip",
        f"Animation: FN (left) and DFN (right) from Δt = "
        f"{ANIMATION_SPAN[0]:+g} to {ANIMATION_SPAN[1]:+g} τ<sub>c</sub> around "
        "the slip shown in detail.",
        "Supplementary animations",
        ext="gif",
        has_pdf=False,
    )



