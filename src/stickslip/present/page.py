"""The report's page: index.html from the figures, the verdict, the ranking, the run's
numbers and the forecast (static HTML, inline CSS, no scripts).
"""

from __future__ import annotations

import html

import numpy as np
import pandas as pd

from stickslip.analysis.run_analysis import (
    RunAnalysis,
)
from stickslip.analysis.runs import MIN_MEAN_EVENTS
from stickslip.analysis.windows import WINDOW
from stickslip.forecast.driver import with_interval
from stickslip.forecast.evaluation import MIN_TEST_SLIPS
from stickslip.forecast.labels import BASELINES, SETS
from stickslip.forecast.results import ForecastResult, SetScore, SplitResult
from stickslip.measures import registry
from stickslip.present.figures import Figure
from stickslip.present.verdict_text import (
    WINDOW_TITLES,
    counts_line,
    row_numbers,
    summary_lines,
    with_se,
)


def run_summary(analysis: RunAnalysis) -> dict:
    """The headline numbers of a run's page."""
    facts, stats = analysis.facts, analysis.stats
    tab = analysis.events
    v_fine = analysis.featured.events.v_fine if analysis.featured is not None else None
    return {
        "System disks N": facts["n_system"],
        "Box width Lx": f"{facts['box_width']:g} d",
        "Pressure p": _num(facts["pressure"], "m/τ<sub>c</sub>²"),
        "Spring speed v_s": _num(facts["v_s"], "d/τ<sub>c</sub>"),
        "Duration": _num(facts["duration"], "τ<sub>c</sub>")
        + f" ({facts['n_samples']} samples, {facts['n_frames']} frames)",
        "Slip events": f"{len(tab)} ({stats.n_used} used for the averages{_excluded(stats)})",
        "Mean interval": _num(tab["interval"].mean(), "τ<sub>c</sub>"),
        "Mean spring-force drop": _num(tab["force_drop"].mean(), "m d/τ<sub>c</sub>²"),
        "Mean slip duration": _num(tab["duration"].mean(), "τ<sub>c</sub>"),
        "Fine threshold v_f": _num(v_fine, "d/τ<sub>c</sub>"),
    }


def _excluded(stats) -> str:
    if not stats.n_excluded:
        return ""
    reasons = ", ".join(f"{n} {r.replace('_', ' ')}" for r, n in stats.reasons.items())
    return f"; excluded: {reasons}"


def _num(value, unit="") -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "n/a"
    return f"{float(value):.4g} {unit}".strip()




CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em}h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:2em}
table{border-collapse:collapse;margin:.5em 0;font-size:.92em}
td,th{border:1px solid #ddd;padding:.25em .6em;text-align:right;white-space:nowrap}
th{background:#f3f3f3}td.l,th.l{text-align:left}
tr.local td{background:#fff4ec}tr.global td{background:#eef4fb}tr.wall td{background:#f2f2f2}
.accelerating{color:#b0300b;font-weight:600}.decelerating{color:#6a3d9a}.linear{color:#1f5f99}
.bar{display:inline-block;height:.7em;background:#888;vertical-align:middle}
figure{margin:1.5em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.92em;color:#333}.note{background:#fff8d6;padding:.6em 1em;
border-left:4px solid #e0b000}.muted{color:#666;font-size:.9em}
td.agrees{color:#1b7a2e}td.disagrees{color:#b0300b}td.inconclusive{color:#777}
td.untestable{color:#999}tr.why td{font-size:.85em;color:#555;border-top:none}
table.verdict{max-width:100%}summary{cursor:pointer;margin:.4em 0}
td.wrap{white-space:normal;min-width:16em}tr.failed td{background:#fde8e8}
table.sortable th{cursor:pointer}table.sortable th:hover{background:#e6e6e6}
"""
# The page's one script: a click on a header of a `sortable` table sorts its rows by that
# column (numbers by value, the first number of a cell such as "0.70 [0.37, 1.03]"; text
# otherwise; again: the other way), each row keeping the `why` row folded under it.
# Without it the page reads the same, in the order the tables were written.
SORTER = """
document.querySelectorAll("table.sortable").forEach(function (table) {
  var body = table.tBodies[0], head = body.rows[0];
  Array.prototype.forEach.call(head.cells, function (th, col) {
    th.title = "sort by this column";
    th.addEventListener("click", function () {
      var up = th.dataset.up !== "1"; th.dataset.up = up ? "1" : "0";
      var groups = [], rows = Array.prototype.slice.call(body.rows, 1);
      rows.forEach(function (r) {
        if (r.classList.contains("why") && groups.length) groups[groups.length - 1].push(r);
        else groups.push([r]);
      });
      var key = function (g) {
        var c = g[0].cells[col], t = c ? (c.dataset.sort || c.textContent) : "";
        var m = t.replace(/\u2212/g, "-").match(/-?\\d+(\\.\\d+)?(e[-+]?\\d+)?/i);
        return m ? parseFloat(m[0]) : t;
      };
      groups.sort(function (a, b) {
        var x = key(a), y = key(b), n = typeof x === "number" && typeof y === "number";
        var d = n ? x - y : String(x).localeCompare(String(y));
        return up ? d : -d;
      });
      groups.forEach(function (g) { g.forEach(function (r) { body.appendChild(r); }); });
    });
  });
});
"""


def render_page(title: str, summary: dict, figures: list[Figure], rise: pd.DataFrame, stats,
                forecast: str = "", verdict: pd.DataFrame | None = None,
                extra: str = "") -> str:  # fmt: skip
    """The whole index.html as a string; title is HTML, extra (HTML) follows the summary."""
    files = ('<a href="verdict.csv">verdict.csv</a> (the verdict above), '
             '<a href="events.csv">events.csv</a> (one row per slip), '
             '<a href="epoch.csv">epoch.csv</a> (mean and standard error of every measure '
             'at each Δt), <a href="rise.csv">rise.csv</a> (the ranking below)')  # fmt: skip
    if extra:
        files += ', <a href="realizations.csv">realizations.csv</a>'
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>stickslip report: {title}</title>",
        f"<style>{CSS}</style></head><body>",
        f"<h1>Stick-slip report: {title}</h1>",
        "<h2>Does it reproduce the paper?</h2>",
        verdict_section(verdict),
        "<h2>Run</h2>",
        _summary_table(summary),
        extra,
        f'<p class="muted">Files: {files}. PDFs of the figures are in <a href="pdf/">pdf/'
        "</a>.</p>",
        "<h2>What changes before a slip</h2>",
        _ranking_section(rise, stats),
        "<h2>Figures</h2>",
        *(_figure(f) for f in figures),
        forecast,
        f"<script>{SORTER}</script>",
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


def verdict_section(verdict: pd.DataFrame | None) -> str:
    """The verdict: a sentence per window, then a table per window (the fixed one open):
    measure, verdict, effect with its interval, the control's, where the curve bends,
    events; the paper's claim and the reason under each row."""
    if verdict is None or verdict.empty:
        return '<p class="note">No measure of the paper in the table.</p>'
    lines = "".join(f"<li>{html.escape(line)}</li>" for line in summary_lines(verdict))
    parts = [f"<ul>{lines}</ul>", '<p class="muted">Criterion: docs/events.md, section 3 '
             "(effect sizes with 95 % bootstrap intervals; Δt in τ<sub>c</sub>).</p>"]
    for window in dict.fromkeys(verdict["window"]):
        sub = verdict[verdict["window"] == window]
        table = _verdict_table(sub)
        what = html.escape(WINDOW_TITLES.get(window, ""))
        title = f"<b>{html.escape(window)}</b> window: {what} ({counts_line(sub)})"
        opened = " open" if window == "fixed" else ""
        parts.append(f"<details{opened}><summary>{title}</summary>{table}</details>")
    return "\n".join(parts)


def _verdict_table(sub: pd.DataFrame) -> str:
    head = ("<tr><th class='l'>measure</th><th class='l'>verdict</th><th>effect [95 %]</th>"
            "<th>control</th><th>bends at</th><th>events</th></tr>")  # fmt: skip
    rows = []
    for _, r in sub.iterrows():
        num = row_numbers(r)
        n = "" if pd.isna(r["n_events"]) else str(int(r["n_events"]))
        cells = (f'<td class="l"><b>{html.escape(r["measure"])}</b></td>'
                 f'<td class="l {r["verdict"]}"><b>{r["verdict"]}</b></td>'
                 f"<td>{num['effect']}</td><td>{num['control']}</td><td>{num['hinge']}</td>"
                 f"<td>{n}</td>")  # fmt: skip
        why = (f'<tr class="why"><td colspan="6" class="l wrap"><i>paper</i>: '
               f'{html.escape(str(r["paper"]))}. <i>why</i>: {html.escape(str(r["reason"]))}'
               "</td></tr>")  # fmt: skip
        rows.append(f'<tr class="{registry.group_of(r["measure"])}">{cells}</tr>{why}')
    return f"<table class='verdict sortable'>{head}{''.join(rows)}</table>"


def ensemble_summary(analysis: RunAnalysis) -> dict:
    """The headline numbers of an ensemble's page."""
    realizations, events, stats = analysis.realizations, analysis.events, analysis.stats
    ok = realizations[realizations["status"] != "failed"]
    seeds = realizations["seed"]
    return {
        "Realizations": f"{len(realizations)} (seeds {seeds.min()} to {seeds.max()}; "
                        f"{len(realizations) - len(ok)} failed)",
        "Production time": _num(ok["duration"].sum(), "τ<sub>c</sub> in all"),
        "Slip events": f"{len(events)} ({stats.n_used} used for the averages{_excluded(stats)})",
        "Mean interval": _num(events["interval"].mean(), "τ<sub>c</sub>"),
        "Mean spring-force drop": _num(events["force_drop"].mean(), "m d/τ<sub>c</sub>²"),
        "Mean slip duration": _num(events["duration"].mean(), "τ<sub>c</sub>"),
    }  # fmt: skip


def realizations_section(realizations: pd.DataFrame, note: str = "") -> str:
    """The table of the realizations: seed, slips, rate, v_f, mean drop, status."""
    head = ("<tr><th>#</th><th>seed</th><th>slips</th><th>used</th><th>rate (per 10³ "
            "τ<sub>c</sub>)</th><th>v<sub>f</sub></th><th>mean drop</th><th class='l'>"
            "status</th></tr>")  # fmt: skip
    rows = []
    for r in realizations.itertuples(index=False):
        status = html.escape(r.status + (f": {r.error}" if r.status == "failed" else ""))
        cells = [f"r{r.realization:03d}", str(r.seed), _count(r.slips), _count(r.used),
                 _fmt(r.rate), _fmt(r.v_f), _fmt(r.mean_drop)]  # fmt: skip
        tds = "".join(f"<td>{c}</td>" for c in cells)
        cls = ' class="failed"' if r.status == "failed" else ""
        rows.append(f'<tr{cls}>{tds}<td class="l wrap">{status}</td></tr>')
    failed = realizations[realizations["status"] == "failed"]
    warn = ""
    if len(failed):
        which = ", ".join(f"r{i:03d}" for i in failed["realization"])
        warn = (f'<p class="note">Failed: {which} (reason in the table); the statistics '
                "pool the other realizations.</p>")  # fmt: skip
    return (f"<h2>Realizations</h2>{warn}<table class='sortable'>{head}{''.join(rows)}</table>"
            f'<p class="muted">{html.escape(note)}</p>')  # fmt: skip


def _count(value) -> str:
    return str(int(value)) if pd.notna(value) else "n/a"


def _summary_table(summary: dict) -> str:
    rows = "".join(
        f'<tr><th class="l">{html.escape(k)}</th><td class="l">{v}</td></tr>'
        for k, v in summary.items()
    )
    return f"<table>{rows}</table>"


def _ranking_section(rise: pd.DataFrame, stats) -> str:
    if rise.empty:
        return (
            f'<p class="note">Too few slip events for statistics: {stats.n_used} usable '
            f"event(s), at least {MIN_MEAN_EVENTS} are needed whose {WINDOW:g} τ<sub>c</sub> "
            "window before the onset stays clear of the previous slip. The averages "
            "(Figs. 6-9) and the ranking are left out; run longer for more slips.</p>"
        )
    early, late = (f"{v:.3g}".replace("-", "−") for v in stats.delta_t[[0, -2]])
    return _headline(rise) + _explain(early, late) + _ranking_table(rise, early, late)


def _headline(rise: pd.DataFrame) -> str:
    out = []
    for group in ("local", "global"):
        sub = rise[rise["group"] == group]
        if sub.empty:
            continue
        acc = int((sub["shape"] == "accelerating").sum())
        lin = int((sub["shape"] == "linear").sum())
        med = np.nanmedian(sub["ratio"].to_numpy(dtype=float))
        out.append(
            f"<li><b>{group.capitalize()} measures</b>: {acc} of {len(sub)} "
            f"accelerate towards the onset, {lin} stay linear; median ratio "
            f"{med:.3g}.</li>"
        )
    return f"<ul>{''.join(out)}</ul>"


def _explain(early: str, late: str) -> str:
    return (
        f'<p class="muted">Ratio: mean at Δt = {late} τ<sub>c</sub> (the last sample before '
        f"the onset) over the mean at Δt = {early} τ<sub>c</sub>, ± standard error. Shape: "
        f"weighted quadratic fit of the mean curve over {early} ≤ Δt ≤ {late}; "
        "<i>accelerating</i> when its "
        "change steepens towards the onset (nonlinearity ≥ 0.25 and curvature ≥ 3 standard "
        "errors), <i>linear</i> otherwise. The paper's claim: local, time-differential "
        "measures (orange rows) rise sharply before slips, global measures (blue rows) stay "
        "close to linear. Bars: |log ratio|.</p>"
    )


def _ranking_table(rise: pd.DataFrame, early: str, late: str) -> str:
    head = (
        "<tr><th>#</th><th class='l'>measure</th><th class='l'>group</th>"
        f"<th>mean at {early}</th><th>mean at {late}</th><th>ratio</th>"
        "<th class='l'>|log ratio|</th>"
        "<th class='l'>shape</th><th>nonlinearity</th><th>curvature z</th></tr>"
    )
    rows = [_ranking_row(m, r) for m, r in rise.iterrows()]
    return f"<table class='sortable ranking'>{head}{''.join(rows)}</table>"


def _ranking_row(measure: str, r) -> str:
    ratio = float(r["ratio"])
    score = abs(np.log(abs(ratio))) if np.isfinite(ratio) and ratio != 0 else 0.0
    bar = f'<span class="bar" style="width:{min(score, 5.0) * 16:.0f}px"></span>'
    cells = [
        str(r["rank"]),
        f'<td class="l">{html.escape(measure)}</td>',
        f'<td class="l">{r["group"]}</td>',
        _fmt(r["early_mean"]),
        _fmt(r["late_mean"]),
        with_se(ratio, float(r["ratio_sem"])),
        f'<td class="l" data-sort="{score:.6g}">{bar}</td>',
        f'<td class="l {r["shape"]}">{r["shape"]}</td>',
        _fmt(r["nonlinearity"], 2),
        _fmt(r["curvature_z"], 2),
    ]
    tds = "".join(c if c.startswith("<td") else f"<td>{c}</td>" for c in cells)
    return f'<tr class="{r["group"]}">{tds}</tr>'


def _fmt(value, digits: int = 3) -> str:
    """A number to `digits` significant digits ('n/a' if not finite)."""
    value = float(value)
    return f"{value:.{digits}g}" if np.isfinite(value) else "n/a"


def _figure(fig: Figure) -> str:
    pdf = f' <a href="pdf/{fig.stem}.pdf">PDF</a>' if fig.has_pdf else ""
    return (
        f'<figure id="{fig.stem}"><img src="{fig.src}" alt="{html.escape(fig.paper)}">'
        f"<figcaption><b>{html.escape(fig.paper)}.</b> {fig.caption}{pdf}</figcaption>"
        "</figure>"
    )




def forecast_html(result: ForecastResult) -> str:
    """An HTML section for the run report: per split, AUC / AP per set and horizon with
    intervals and test-slip counts (sets that beat both baselines in bold, with a check
    mark), the time-to-failure R^2, lead times, importances; the figures."""
    parts = ['<section id="forecast">', "<h2>Forecasting slips</h2>"]
    parts += _split_html(result.primary)
    for kind, res in (result.other_splits or {}).items():
        parts += [f"<h3>Split by {html.escape(kind)}</h3>", *_split_html(res)]
    if result.status == "ok":
        for name, caption in (("roc", "ROC curves on the test slips (AUC in brackets)."),
                              ("lead_times", "Sustained warning lead times of the test "
                               "slips at the training threshold.")):  # fmt: skip
            src = (result.figures or {}).get(name)
            if src:
                parts.append(f'<figure><img src="{src}" alt="{name}">'
                             f"<figcaption>{caption}</figcaption></figure>")  # fmt: skip
    return "\n".join([*parts, "</section>"]) + "\n"


def _split_html(res: SplitResult) -> list[str]:
    """The tables of one split's results (a note if it has none)."""
    if res.status != "ok":
        return [f'<p class="note">{html.escape(res.message)}</p>']
    return [f"<p>{_split_text(res.split)} Label: a slip starts within the next H "
            "τ<sub>c</sub>. Cells: test ROC AUC [95 % interval over resampled test "
            "slips] / average precision; <b>bold ✓</b>: beats both baselines (time since "
            "the previous slip, spring force) in AUC and AP. Below "
            f"{MIN_TEST_SLIPS} test slips no score is given.</p>",
            _score_table(res), _ttf_table(res), _lead_table(res), _importance_table(res)]


def _split_text(split: dict) -> str:
    """How the split was made (its forecast.json description)."""
    n_train, n_test = len(split["train_events"]), len(split["test_events"])
    if split.get("kind") == "realization":
        return (f"Trained on the {n_train} slip cycles of realizations "
                f"{_numbers(split['train_realizations'])}, tested on the {n_test} of "
                f"realizations {_numbers(split['test_realizations'])}.")  # fmt: skip
    gaps = split["gap_events"]
    n_gap = len(gaps) if isinstance(gaps, list) else gaps
    return (f"Trained on {n_train} earlier slip cycles, tested on {n_test} later ones "
            f"({n_gap} left out in between, a gap of at least {split['gap_time']:.4g} "
            "τ<sub>c</sub>, within each realization).")  # fmt: skip


def _numbers(values) -> str:
    return ", ".join(str(v) for v in values)


def _score_table(res: SplitResult) -> str:
    head = "".join(f"<th>H = {h} τ<sub>c</sub> "
                   f"({'?' if r.counts is None else r.counts.test_slips} test slips)</th>"
                   for h, r in res.horizons.items())  # fmt: skip
    rows = [f'<tr><th class="l">set</th>{head}</tr>']
    for name in SETS:
        cells = "".join(_score_cell(r.sets.get(name), r.note) for r in res.horizons.values())
        rows.append(f'<tr><td class="l">{name}</td>{cells}</tr>')
    return f"<table>{''.join(rows)}</table>"


def _ttf_table(res: SplitResult) -> str:
    ttf = res.ttf
    if ttf is None or ttf.status != "ok":
        message = "" if ttf is None else ttf.message
        return f'<p class="note">Time to failure: {html.escape(message)}</p>'
    rows = ['<tr><th class="l">set</th><th>R<sup>2</sup> [95 % interval]</th></tr>']
    for name, entry in ttf.sets.items():
        rows.append(f'<tr><td class="l">{name}</td><td>{with_interval(entry, "r2")}</td></tr>')
    return (f"<p>Time to failure (the time to the next onset, boosted-tree regression) on "
            f"{ttf.test_slips} test slips:</p><table>{''.join(rows)}</table>")


def _score_cell(entry: SetScore | None, status: str = "ok") -> str:
    if entry is None or entry.auc is None:
        return f"<td>{'n/a' if status == 'ok' else html.escape(status)}</td>"
    ci = entry.auc_ci
    ci_text = f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else ""
    text = f"{entry.auc:.3f}{ci_text} / {entry.ap:.3f} ({entry.model})"
    return f"<td><b>{text} ✓</b></td>" if entry.beats_baselines else f"<td>{text}</td>"


def _lead_table(res: SplitResult) -> str:
    rows = ['<tr><th class="l">H, set</th><th>warned at onset</th><th>median lead '
            "(τ<sub>c</sub>)</th><th>test false-alarm rate</th></tr>"]  # fmt: skip
    for h, r in res.horizons.items():
        for name in ("all", "local", *BASELINES) if r.lead_times is not None else ():
            lt = r.lead_times[name]
            med = "n/a" if lt.median_sustained is None else f"{lt.median_sustained:.3g}"
            rows.append(f'<tr><td class="l">{h}, {name}</td><td>{lt.n_warned} / '
                        f"{lt.n_events}</td><td>{med}</td>"
                        f"<td>{lt.test_false_alarm_rate:.3f}</td></tr>")  # fmt: skip
    return (
        f"<p>Warnings at a threshold set for {res.false_alarm:.0%} false alarms "
        f"on the training stick samples:</p><table>{''.join(rows)}</table>"
    )


def _importance_table(res: SplitResult, top: int = 6) -> str:
    rows = ['<tr><th class="l">H</th><th class="l">measures of set "all", by drop of the '
            "test AUC when shuffled</th></tr>"]  # fmt: skip
    for h, r in res.horizons.items():
        if r.importance is None:
            continue
        best = list(r.importance.get("all", {}).items())[:top]
        text = ", ".join(f"{html.escape(m)} {d:.3f}" for m, d in best)
        rows.append(f'<tr><td class="l">{h}</td><td class="l">{text}</td></tr>')
    return f"<table>{''.join(rows)}</table>"
