"""The release files at the repository root agree with the package: one version
(pyproject.toml's, which the installed metadata carries), the license everywhere the
same, and a CITATION.cff that parses."""

import re
import tomllib
from pathlib import Path

import pytest

import stickslip
from stickslip.cli import main

ROOT = Path(__file__).parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
CITATION = ROOT / "CITATION.cff"


def top_level_scalars(text: str) -> dict[str, str]:
    """The top-level `key: value` lines of a YAML file, quotes removed (enough to read
    its version and license where no YAML parser is installed)."""
    found = re.findall(r"^([A-Za-z][\w-]*):[ \t]+(.+?)[ \t]*$", text, re.M)
    return {k: v.strip("\"'") for k, v in found}


def test_the_package_version_is_pyprojects():
    assert stickslip.__version__ == PYPROJECT["version"]


def test_the_command_line_names_the_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"stickslip {PYPROJECT['version']}"


def test_citation_names_the_package_version_and_license():
    scalars = top_level_scalars(CITATION.read_text(encoding="utf-8"))
    assert scalars["cff-version"] == "1.2.0"
    assert scalars["title"] == PYPROJECT["name"] == "stickslip"
    assert scalars["version"] == stickslip.__version__
    assert scalars["license"] == PYPROJECT["license"]["text"] == "BSD-3-Clause"


def test_citation_is_valid_yaml_with_what_cff_requires():
    yaml = pytest.importorskip("yaml", reason="PyYAML is not installed: the parse of "
                               "CITATION.cff is not checked (its scalars are, above)")  # fmt: skip
    data = yaml.safe_load(CITATION.read_text(encoding="utf-8"))
    assert {"cff-version", "message", "title", "authors"} <= set(data)
    assert str(data["version"]) == stickslip.__version__  # a string, not a YAML number
    assert data["authors"] == [{"name": "The stickslip developers"}]
    [paper] = [r for r in data["references"] if r["type"] == "article"]
    assert paper["title"] == "On intermittency in sheared granular systems"
    assert [a["family-names"] for a in paper["authors"]] == ["Kramár", "Cheng", "Basak",
                                                               "Kondic"]  # fmt: skip
    assert paper["journal"] == "Soft Matter"


def test_license_is_bsd_3_clause_of_the_developers():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License")
    assert "Copyright (c) 2026 the stickslip developers" in text
    assert text.count("\n1. ") == text.count("\n2. ") == text.count("\n3. ") == 1
    assert "Neither the name of the copyright holder" in text


def test_the_changelog_has_this_version_and_an_unreleased_section():
    text = (ROOT / "CHANGELOG.md").read_text()
    headings = re.findall(r"^## \[([^\]]+)\]", text, re.M)
    assert headings[0] == "Unreleased"
    assert stickslip.__version__ in headings
