"""Words from numbers: the verdict's summary sentences and Markdown tables, generated from
a verdict table (stickslip.analysis.verdict.COLUMNS, as in verdict.csv), so that no hand-typed
number or claim can disagree with it.

    stickslip verdict VERDICT.csv                       # print the Markdown
    stickslip verdict VERDICT.csv --doc DOC.md --name N  # rewrite DOC.md's section N

A section of a Markdown page is what lies between ``<!-- verdict:N -->`` and
``<!-- /verdict:N -->``.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd

from stickslip.analysis.verdict import VERDICTS

WINDOW_TITLES = {
    "fixed": "the paper's 20 tau_c before each onset, events clear of the previous slip",
    "cycle": "the same part of the cycle as the paper's window, 0.15 of the mean interval",
    "all": "the paper's 20 tau_c over every event, as the paper averaged",
    "after": "from each slip's end on, where TP1's aftershock waves are",
}


# ----------------------------------------------------------------------------- numbers


def rounded(value: float, lo: float = math.nan, hi: float = math.nan) -> str:
    """A value with its interval, rounded to the interval's half-width: two significant
    digits of it ("0.25 [0.21, 0.29]"); the value alone to 3 digits without one."""
    if not np.isfinite(value):
        return "n/a"
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        return _g(value, 3)
    digits = max(0, 1 - int(math.floor(math.log10((hi - lo) / 2))))
    return f"{_fixed(value, digits)} [{_fixed(lo, digits)}, {_fixed(hi, digits)}]"


def with_se(value: float, se: float) -> str:
    """A value ± its standard error, both to two significant digits of the error
    ("1.00000 ± 0.00050"); the value alone to 3 digits without one."""
    if not np.isfinite(value):
        return "n/a"
    if not (np.isfinite(se) and se > 0):
        return _g(value, 3)
    digits = max(0, 1 - int(math.floor(math.log10(se))))
    return f"{_fixed(value, digits)} ± {_fixed(se, digits)}"


def _fixed(x: float, digits: int) -> str:
    """x to `digits` decimals, in scientific notation when that would need more than
    six or x is 1e4 or more."""
    if abs(x) >= 1e4 or digits > 6:
        return f"{x:.2e}".replace("-", "−")
    return f"{x:.{digits}f}".replace("-", "−")


def _g(x: float, n: int) -> str:
    return f"{x:.{n}g}".replace("-", "−")


def row_numbers(r) -> dict[str, str]:
    """The key numbers of a verdict row as text: effect, control, hinge, ratio."""
    return {
        "effect": f"{r['effect_name']} {rounded(r['effect'], r['effect_lo'], r['effect_hi'])}"
        if isinstance(r["effect_name"], str) and r["effect_name"] else "",
        "control": rounded(r["control_effect"], r["control_lo"], r["control_hi"]),
        "hinge": rounded(r["hinge"], r["hinge_lo"], r["hinge_hi"]),
        "ratio_m5": rounded(r["ratio_m5"], r["ratio_m5_lo"], r["ratio_m5_hi"]),
    }


# ----------------------------------------------------------------------------- sentences


def counts_line(sub: pd.DataFrame) -> str:
    """'3 agree, 5 disagree, 10 inconclusive, 1 untestable'."""
    counts = sub["verdict"].value_counts()
    words = {"agrees": "agree", "disagrees": "disagree"}
    return ", ".join(f"{int(counts.get(v, 0))} {words.get(v, v)}" for v in VERDICTS)


def summary_lines(verdict: pd.DataFrame) -> list[str]:
    """One sentence per window: what it covers, its events, its counts and the measures
    behind each verdict; and v_x's ratio beside the paper's doubling."""
    lines = []
    for window, sub in verdict.groupby("window", sort=False):
        n = int(sub["n_events"].max()) if sub["n_events"].notna().any() else 0
        length = sub["window_length"].iloc[0]
        part = sub["cycle_part"].iloc[0]
        cover = (f"{_g(length, 3)} tau_c, {part:.1%} of a cycle" if np.isfinite(part)
                 else f"{_g(length, 3)} tau_c")  # fmt: skip
        named = "; ".join(f"{v}: {', '.join(sub.loc[sub['verdict'] == v, 'measure'])}"
                          for v in ("agrees", "disagrees") if (sub["verdict"] == v).any())
        text = (f"{window} window ({WINDOW_TITLES.get(window, window)}; {cover}; {n} events): "
                f"{counts_line(sub)}" + (f" ({named})" if named else "") + ".")
        lines.append(text)
    vx = verdict[(verdict["measure"] == "wall_vx") & (verdict["window"] == "fixed")]
    if len(vx) and np.isfinite(vx["ratio_m5"].iloc[0]):
        r = vx.iloc[0]
        lines.append(f"Mean v_x at -0.2 over its mean at -5: "
                     f"{rounded(r['ratio_m5'], r['ratio_m5_lo'], r['ratio_m5_hi'])} "
                     "(the paper: it roughly doubles).")  # fmt: skip
    return lines


# ----------------------------------------------------------------------------- Markdown


def markdown_table(verdict: pd.DataFrame, window: str) -> str:
    """The Markdown table of one window's rows: measure, verdict, effect, control,
    hinge, events, and why."""
    head = ("| measure | verdict | effect [95 % interval] | control | bends at (tau_c) | "
            "events | why |\n|---|---|---|---|---|---|---|")  # fmt: skip
    rows = []
    for _, r in verdict[verdict["window"] == window].iterrows():
        num = row_numbers(r)
        n = "" if pd.isna(r["n_events"]) else str(int(r["n_events"]))
        why = str(r["reason"]).replace("|", "/")
        rows.append(f"| {r['measure']} | **{r['verdict']}** | {num['effect']} | "
                    f"{num['control']} | {num['hinge']} | {n} | {why} |")  # fmt: skip
    return "\n".join([head, *rows])


def markdown_section(verdict: pd.DataFrame) -> str:
    """Every window's summary sentence and table, in the table's order."""
    parts = ["\n".join(f"- {line}" for line in summary_lines(verdict))]
    for window in dict.fromkeys(verdict["window"]):
        parts.append(f"**{window}** window ({WINDOW_TITLES.get(window, window)}):\n\n"
                     + markdown_table(verdict, window))  # fmt: skip
    return "\n\n".join(parts) + "\n"


def replace_section(text: str, name: str, body: str) -> str:
    """text with its section `name` replaced by body; ValueError when it has none."""
    begin, end = f"<!-- verdict:{name} -->", f"<!-- /verdict:{name} -->"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise ValueError(f"no section {begin} ... {end}")
    return pattern.sub(lambda _: f"{begin}\n{body}{end}", text, count=1)


def section_of(text: str, name: str) -> str:
    """The body of section `name` (between its markers)."""
    begin, end = f"<!-- verdict:{name} -->\n", f"<!-- /verdict:{name} -->"
    start = text.index(begin) + len(begin)
    return text[start : text.index(end, start)]


def read_verdict(path) -> pd.DataFrame:
    """A verdict.csv as written by the report."""
    return pd.read_csv(path)
