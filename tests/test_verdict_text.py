"""Words from numbers (stickslip.present.verdict_text): the docs' verdict sections are the
rendering of the committed verdict tables, and numbers are rounded to their intervals."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from stickslip.analysis.verdict import COLUMNS
from stickslip.cli import main
from stickslip.present.verdict_text import (
    markdown_section,
    read_verdict,
    replace_section,
    rounded,
    section_of,
    summary_lines,
    with_se,
)

DOCS = Path(__file__).resolve().parents[1] / "docs"
TABLES = sorted((DOCS / "data").glob("*-verdict.csv"))


@pytest.mark.parametrize("path", TABLES, ids=[p.stem for p in TABLES])
def test_the_docs_sections_are_the_committed_tables(path):
    name = path.stem.removesuffix("-verdict")
    text = (DOCS / "reproduction.md").read_text()
    assert section_of(text, name) == markdown_section(read_verdict(path))


def test_there_are_committed_tables():
    assert TABLES, "docs/data holds the verdict tables the docs are generated from"


def test_rounding_to_the_interval():
    assert rounded(0.2512, 0.2101, 0.2899) == "0.251 [0.210, 0.290]"
    assert rounded(1.0, 0.999502, 1.000498) == "1.00000 [0.99950, 1.00050]"
    assert rounded(-7.3, -12.0, -2.0) == "−7.3 [−12.0, −2.0]"
    assert rounded(3.14159) == "3.14" and rounded(np.nan) == "n/a"
    assert with_se(1.0, 0.000498) == "1.00000 ± 0.00050"
    assert with_se(1.225, 0.049) == "1.225 ± 0.049" and with_se(2.0, np.nan) == "2"


def row(**kw):
    base = {c: np.nan for c in COLUMNS}
    base |= {"measure": "W2B0", "window": "fixed", "paper": "rises", "kind": "rises",
             "n_events": 30, "effect_name": "doubling", "effect": 0.3, "effect_lo": 0.1,
             "effect_hi": 0.5, "window_length": 20.0, "cycle_part": 0.15,
             "verdict": "agrees", "reason": "because"}  # fmt: skip
    return base | kw


def test_sentences_count_and_name_the_verdicts():
    table = pd.DataFrame([row(), row(measure="TP0", verdict="disagrees"),
                          row(measure="Z", verdict="inconclusive")])  # fmt: skip
    (line,) = summary_lines(table)
    assert "1 agree, 1 disagree, 1 inconclusive, 0 untestable" in line
    assert "agrees: W2B0; disagrees: TP0" in line and "30 events" in line


def test_section_replacement_and_the_command(tmp_path, capsys):
    csv = tmp_path / "verdict.csv"
    pd.DataFrame([row()]).to_csv(csv, index=False)
    doc = tmp_path / "page.md"
    doc.write_text("before\n<!-- verdict:x -->\nold\n<!-- /verdict:x -->\nafter\n")
    assert main(["verdict", str(csv), "--doc", str(doc), "--name", "x"]) == 0
    text = doc.read_text()
    assert "old" not in text and text.startswith("before\n") and text.endswith("after\n")
    assert section_of(text, "x") == markdown_section(read_verdict(csv))
    assert main(["verdict", str(csv), "--doc", str(doc), "--name", "y"]) == 2
    assert "no section <!-- verdict:y -->" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no section"):
        replace_section("text", "z", "body")
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["verdict", str(bad)]) == 2
    assert "not a verdict table" in capsys.readouterr().err
