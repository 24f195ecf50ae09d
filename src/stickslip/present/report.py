"""The report of a run or an ensemble: figures, CSV tables and a static index.html
(docs/report.md).

`write_report` renders a RunAnalysis it is handed (stickslip.analysis.run_analysis):
every figure of the paper that the results support, the events table, the
event-averaged table, the verdict and the ranking of the measures by their change before
slips, and a self-contained page that shows them. It computes nothing and reads nothing
back from disk.
"""

from __future__ import annotations

import html
from dataclasses import replace
from pathlib import Path

from stickslip.analysis.run_analysis import (
    Featured,
    RunAnalysis,
)
from stickslip.analysis.runs import MIN_MEAN_EVENTS
from stickslip.forecast.results import ForecastResult
from stickslip.present.figures import frame_figures, statistics_figures, wall_figures
from stickslip.present.page import (
    ensemble_summary,
    forecast_html,
    realizations_section,
    render_page,
    run_summary,
)


def write_report(analysis: RunAnalysis, out_dir, *, forecast=None) -> Path:
    """Write the report folder of a run's or an ensemble's RunAnalysis; returns its
    index.html. forecast: the ForecastResult to show (its figures in out_dir/forecast),
    or a callable giving it, called once the figures are drawn (a forecast computed
    meanwhile); default analysis.forecast. Contents: PNG figures, their PDFs in pdf/,
    slip.gif (when the analysis animates its slip), events.csv, epoch.csv, rise.csv,
    verdict.csv, phase.csv (given), realizations.csv (an ensemble), index.html."""
    out = Path(out_dir)
    (out / "pdf").mkdir(parents=True, exist_ok=True)
    before, after = illustrations(out, analysis.featured)
    analysis.events.to_csv(out / "events.csv", index=False)
    if analysis.realizations is not None:
        analysis.realizations.to_csv(out / "realizations.csv", index=False)
    figures = statistics_outputs(out, analysis)
    if callable(forecast):
        forecast = forecast()
    shown = analysis.forecast if forecast is None else forecast
    extra = ""
    if analysis.realizations is None:
        summary = run_summary(analysis)
    else:
        summary = ensemble_summary(analysis)
        note = ("" if analysis.featured is None else f"Figs. 2-5 and the animation show "
                f"realization r{analysis.featured.realization:03d}.")  # fmt: skip
        extra = realizations_section(analysis.realizations, note)
    page = out / "index.html"
    page.write_text(render_page(html.escape(analysis.title), summary, before + figures + after,
                                analysis.ranking, analysis.stats, forecast_section(shown),
                                analysis.verdict, extra), encoding="utf-8")  # fmt: skip
    return page


def illustrations(out: Path, featured: Featured | None):
    """(wall figures, frame figures) of the slip shown in detail: Figs. 2, 3, 5 and Fig. 4
    with its diagrams and the animation."""
    if featured is None:
        return [], []
    before = wall_figures(out, featured.wall, featured.events, featured.row, featured.table)
    return before, frame_figures(out, featured)


def statistics_outputs(out: Path, analysis: RunAnalysis) -> list:
    """Figs. 6-9 and the appendix (with at least MIN_MEAN_EVENTS events); writes
    epoch.csv, rise.csv, verdict.csv and (given) phase.csv."""
    stats = analysis.stats
    if analysis.phase is not None and len(analysis.phase):
        analysis.phase.to_csv(out / "phase.csv")
    figures = statistics_figures(out, analysis) if stats.n_used >= MIN_MEAN_EVENTS else []
    stats.to_csv(out / "epoch.csv")
    analysis.ranking.to_csv(out / "rise.csv")
    analysis.verdict.to_csv(out / "verdict.csv", index=False)
    return figures


def forecast_section(result: ForecastResult | None) -> str:
    """The forecast's section (its figures in the report's forecast/ folder), if any."""
    if result is None:
        return ""
    figures = {k: f"forecast/{v}" for k, v in (result.figures or {}).items()}
    return forecast_html(replace(result, figures=figures))




