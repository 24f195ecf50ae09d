"""The documentation site (mkdocs.yml): every page is in its nav, the API reference covers
the public modules, and where the docs extra is installed the site builds in strict mode
(a broken link, anchor, image or API reference fails) with the documented names in it."""

import importlib.util
import os
import posixpath
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
DOCS = ROOT / "docs"
CONFIG = ROOT / "mkdocs.yml"

# Modules the API reference must document, and a name each page must show.
API_MODULES = (
    "stickslip.analysis.slips", "stickslip.analysis.epochs",
    "stickslip.analysis.verdict", "stickslip.analysis.effects",
    "stickslip.analysis.cycles", "stickslip.analysis.windows", "stickslip.present.verdict_text",
    "stickslip.measures.pipeline",
    "stickslip.measures.registry", "stickslip.measures.networks",
    "stickslip.measures.topology", "stickslip.measures.percolation",
    "stickslip.measures.contacts", "stickslip.measures.kinematics",
    "stickslip.measures.stress", "stickslip.store.reader", "stickslip.model.config",
    "stickslip.simulate.run", "stickslip.forecast.driver", "stickslip.dem.system",
    "stickslip.analysis.spring_block",
)  # fmt: skip
DOCUMENTED = {
    "events": ("stickslip.analysis.slips.detect_slips", "stickslip.analysis.epochs.epoch_average"),
    "verdict": ("stickslip.analysis.verdict.verdict_table",
                "stickslip.analysis.effects.window_effects",
                "stickslip.present.verdict_text.markdown_table"),
    "measures": ("stickslip.measures.pipeline.measure_table",
                 "stickslip.measures.topology.wasserstein"),
    "store": ("stickslip.store.reader.open_run",),
    "config-run": ("stickslip.model.config.load", "stickslip.simulate.run.simulate"),
    "engine": ("stickslip.dem.system.System",),
    "forecast": ("stickslip.forecast.driver.forecast_run",),
    "spring-block": ("stickslip.analysis.spring_block.spring_slip",),
}  # fmt: skip


def nav_pages() -> list[str]:
    """The .md paths of mkdocs.yml's nav (plain text: the nav is its last block)."""
    text = CONFIG.read_text()
    match = re.search(r"^nav:\n((?:[ \t]+.*\n?|\n)*)", text, flags=re.M)
    assert match, "mkdocs.yml has no nav"
    return re.findall(r"^\s*-\s+(?:[^:\n]+:\s+)?(\S+\.md)\s*$", match.group(1), flags=re.M)


def pages() -> list[str]:
    return sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md"))


def test_every_page_is_in_the_nav():
    nav = nav_pages()
    missing = [p for p in pages() if p not in nav]
    assert not missing, f"docs pages missing from mkdocs.yml's nav: {missing}"
    dangling = [p for p in nav if not (DOCS / p).is_file()]
    assert not dangling, f"mkdocs.yml's nav names pages that do not exist: {dangling}"
    assert len(nav) == len(set(nav)), "a page is listed twice in mkdocs.yml's nav"
    assert nav[0] == "index.md"


def test_api_reference_covers_the_public_modules():
    directives = set()
    for page in (DOCS / "api").glob("*.md"):
        directives |= set(re.findall(r"^:::\s+(\S+)\s*$", page.read_text(), flags=re.M))
    missing = [m for m in API_MODULES if m not in directives]
    assert not missing, f"modules without an API page: {missing}"
    for module in directives:
        path = ROOT / "src" / Path(*module.split("."))
        assert path.with_suffix(".py").is_file() or (path / "__init__.py").is_file(), module


def test_site_builds_strictly(tmp_path):
    needed = ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")
    absent = [m for m in needed if importlib.util.find_spec(m.split(".")[0]) is None
              or importlib.util.find_spec(m) is None]  # fmt: skip
    if absent:
        pytest.skip(f'install .[docs] (pip install ".[docs]") to build the site: no {absent}')
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(CONFIG), "-d", str(site)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, f"strict build failed:\n{done.stdout}\n{done.stderr}"

    for page, names in DOCUMENTED.items():
        html = (site / "api" / page / "index.html").read_text()
        for name in names:
            assert f'id="{name}"' in html, f"{name} is not documented on api/{page}"
        assert 'id="stickslip.' in html
        assert not re.search(r'id="stickslip\.[\w.]*\._\w*"', html), f"private name on {page}"

    # Every page was built and is in the site's navigation (read on a page that links to
    # none of them in its text).
    here = "api/spring-block/"
    hrefs = re.findall(r'href="([^"#:]*)"', (site / here / "index.html").read_text())
    linked = {posixpath.normpath(posixpath.join(here, h)) for h in hrefs}
    for page in pages():
        stem = page.removesuffix(".md")
        url = "" if stem == "index" else stem.removesuffix("/index").removesuffix("index") + "/"
        assert (site / url / "index.html").is_file(), f"{page} was not built"
        assert posixpath.normpath(url or ".") in linked, f"{page} is not in the site's navigation"
    for image in (DOCS / "img").glob("*.png"):
        assert (site / "img" / image.name).is_file()
