"""The report: figures, CSV tables and index.html, checked on disk and in headless chromium."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from stickslip.analysis.run_analysis import ANIMATION_SPAN, MAX_ANIMATION_FRAMES, analyze_run
from stickslip.analysis.slips import detect_slips
from stickslip.cli import main
from stickslip.measures.pipeline import COLUMNS, measure_table
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall
from stickslip.orchestrate.job import report_run
from stickslip.present.page import SORTER
from stickslip.present.report import write_report
from stickslip.store import RunWriter, open_run

CHROMIUM = Path("/usr/bin/chromium")
LX, NX, NY = 12.0, 12, 5
DT = 0.2
ONSETS = (40.0, 100.0, 160.0, 220.0, 280.0)  # tau_c
DURATION = 320.0
ROW = np.sqrt(3.0) / 2.0


# ----------------------------------------------------------------------------- fixture


def lattice():
    """Cell of NX*NY system disks on a triangular lattice between two wall rows."""
    sys_pos = [((c + 0.5 * (r % 2)) % LX, (r + 1) * ROW) for r in range(NY) for c in range(NX)]
    bottom = [(c + 0.0, 0.0) for c in range(NX)]
    top = [(c + 0.5 * ((NY + 1) % 2), (NY + 1) * ROW) for c in range(NX)]
    pos = np.array(sys_pos + bottom + top)
    kind = np.array([SYSTEM] * len(sys_pos) + [BOTTOM] * NX + [TOP] * NX, dtype=np.int8)
    radii = np.full(len(pos), 0.5)
    cell = Cell(radii, np.ones(len(pos)), kind, LX, 0.7, 2.0, 4.93)
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 0] -= LX * np.round(d[..., 0] / LX)
    close = np.linalg.norm(d, axis=-1) < 1.05
    i, j = np.nonzero(np.triu(close, 1))
    keep = kind[i] == SYSTEM  # i < j: no wall-wall pairs
    return cell, pos, np.stack([i[keep], j[keep]], axis=1)


def wall_series(rng):
    """Quiet stick (v_x ~ 1e-4, creeping up before each slip) and slips of ~3 tau_c."""
    t = np.arange(0.0, DURATION, DT)
    vx = 1e-4 + 2e-5 * rng.standard_normal(t.size)
    for t0 in ONSETS:
        s = t - t0
        vx += np.where((s > 0) & (s < 3.0), 2e-2 * np.sin(np.pi * s / 3.0), 0.0)
        vx += np.where(
            (s > 3.0) & (s < 12.0), 2.5e-3 * np.sin(np.pi * (s - 3.0)) * np.exp(3 - s), 0
        )
        vx += np.where(s < 0, 5e-5 * np.exp(s / 2.0), 0.0)
    x = np.cumsum(vx) * DT
    y = (NY + 1) * ROW + 0.02 * np.tanh(x) + 1e-3 * np.sin(t)
    force = 0.012 * (1.5e-3 * t + 1.0 - x)
    return t, x, y, vx, force


def since_and_until(t):
    """Time since the last onset and time until the next one (inf where none)."""
    onsets = np.array(ONSETS)
    k = np.searchsorted(onsets, t, side="left")  # an onset time still counts as before
    since = np.where(k > 0, t - onsets[np.maximum(k - 1, 0)], t + 20.0)
    until = np.where(k < onsets.size, onsets[np.minimum(k, onsets.size - 1)] - t, np.inf)
    return since, until


def make_frame(step, time, wall, pos, pairs, base, rng, until):
    """Lattice frame: tiny jitter, top wall moved with the wall, forces on fixed pairs that
    fluctuate more and more before each slip; a few contacts missing at random."""
    n = len(pos)
    p = pos + 0.01 * rng.standard_normal((n, 2))
    top = n - NX + np.arange(NX)
    p[top, 0] = (pos[top, 0] + wall.x) % LX
    p[top, 1] = wall.y
    p[:, 0] %= LX
    noise = 1e-4 * (1.0 + 30.0 * np.exp(-until / 2.0))
    present = rng.random(len(pairs)) > 0.03
    fn = np.abs(base * (1.0 + 0.01 * np.sin(time)) + noise * rng.standard_normal(len(pairs)))
    i, j = pairs[present, 0].astype(np.int32), pairs[present, 1].astype(np.int32)
    contacts = Contacts(i, j, fn[present], 0.3 * fn[present], j >= NX * NY)
    vel = noise * rng.standard_normal((n, 2))
    return Frame(step, time, p, vel, np.zeros(n), contacts, wall)


def synthetic_table(t, x, y, vx, force, rng):
    """A measure table: local measures rising sharply before onsets, global ones linear."""
    since, until = since_and_until(t)
    rise = np.exp(-until / 2.0)
    table = {"time": t, "wall_x": x, "wall_y": y, "wall_vx": vx,
             "wall_ax": np.gradient(vx, DT), "spring_force": force}  # fmt: skip
    for k, name in enumerate(COLUMNS[6:]):
        noise = 1.0 + 1e-3 * rng.standard_normal(t.size)
        if name in ("W2B0", "W2B1", "f_plr", "f_ptb", "r_bc", "f_bc", "v_mean", "v_std",
                    "Ek", "Ek_Ep"):  # fmt: skip
            table[name] = 1e-3 * (k + 1) * (1.0 + 20.0 * rise) * noise
        else:
            table[name] = (k + 1) * (1.0 + 2e-3 * since) * noise
    return pd.DataFrame(table)


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    """A run file (synthetic wall series and frames) and its measure table as CSV."""
    rng = np.random.default_rng(3)
    cell, pos, pairs = lattice()
    t, x, y, vx, force = wall_series(rng)
    _, until = since_and_until(t)
    base = rng.uniform(0.005, 0.03, len(pairs))
    path = tmp_path_factory.mktemp("run") / "synthetic.h5"
    flat = {"pressure": 0.02, "v_s": 1.5e-3, "frame_every": 1}
    with RunWriter.create(path, cell, "", flat, 1, block_frames=256) as writer:
        for s in range(t.size):
            wall = Wall(x[s], y[s], vx[s], 0.0, 0.0, 0.0, force[s], 1.5e-3 * t[s])
            writer.append_sample(10 * s, t[s], wall)
            writer.append_frame(make_frame(10 * s, t[s], wall, pos, pairs, base, rng, until[s]))
    table_path = path.with_name("synthetic.csv")
    synthetic_table(t, x, y, vx, force, rng).to_csv(table_path, index=False)
    return path, table_path


@pytest.fixture(scope="module")
def report(run_file):
    path, table_path = run_file
    return report_run(path, table=table_path, progress=False)


# ----------------------------------------------------------------------------- helpers


class Links(HTMLParser):
    """Collects every src and href of a page."""

    def __init__(self):
        super().__init__()
        self.targets = []

    def handle_starttag(self, tag, attrs):
        self.targets += [v for k, v in attrs if k in ("src", "href") and v]


def links(page: Path) -> list[str]:
    parser = Links()
    parser.feed(page.read_text(encoding="utf-8"))
    return parser.targets


IMAGE_CHECK = """<script>
window.addEventListener("load", function () {
  var bad = [], imgs = document.images;
  for (var k = 0; k < imgs.length; k++) {
    if (!(imgs[k].complete && imgs[k].naturalWidth > 0)) bad.push(imgs[k].getAttribute("src"));
  }
  var p = document.createElement("pre");
  p.id = "imagecheck";
  p.textContent = "IMAGES " + imgs.length + " BAD " + bad.length + " [" + bad.join(",") + "]";
  var right = function (sel) {
    var r = 0, cells = document.querySelectorAll(sel);
    for (var k = 0; k < cells.length; k++) r = Math.max(r, cells[k].getBoundingClientRect().right);
    return Math.round(r) + " of " + cells.length;
  };
  p.textContent += " WIDTH " + window.innerWidth + " VERDICT " +
    right("table.verdict tr:not(.why) td:nth-child(2)") + " RANKING " + right("table tr td");
  var ranking = document.querySelector("table.ranking"), ratios = [];
  ranking.rows[0].cells[5].click();  // sort by the ratio, ascending
  for (var r = 1; r < ranking.rows.length; r++) ratios.push(ranking.rows[r].cells[5].textContent);
  var verdict = document.querySelector("table.verdict"), pairs = 0;
  verdict.rows[0].cells[1].click();  // sort by the verdict: each reason stays under its row
  for (var v = 1; v < verdict.rows.length; v += 2) {
    var row = verdict.rows[v].classList, why = verdict.rows[v + 1].classList;
    if (!row.contains("why") && why.contains("why")) pairs++;
  }
  p.textContent += " RATIOS [" + ratios.join("|") + "] PAIRS " + pairs + " of " +
    (verdict.rows.length - 1) / 2;
  document.body.appendChild(p);
});
</script>"""


def dump_dom(page: Path, tmp_path: Path) -> str:
    """The DOM of ``page`` after load in headless chromium, in a 1280 px wide window."""
    args = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--window-size=1280,900",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=5000", "--dump-dom", page.resolve().as_uri()]  # fmt: skip
    done = subprocess.run(args, capture_output=True, text=True, timeout=45)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def drawn_png(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG that decodes and shows a drawing: more than a few colours
    and a few per cent of the pixels not white."""
    with Image.open(path) as im:
        assert im.format == "PNG", path
        rgb = np.asarray(im.convert("RGB"))
    inked = np.any(rgb < 250, axis=-1).mean()
    colours = np.unique(rgb.reshape(-1, 3), axis=0).shape[0]
    assert inked > 0.02 and colours > 16, (path, inked, colours)
    return rgb.shape[1], rgb.shape[0]


def pdf_page_size(path: Path) -> tuple[float, float]:
    """(width, height) in points of a PDF that has exactly one page."""
    data = path.read_bytes()
    assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF"), path
    assert len(re.findall(rb"/Type\s*/Page\b(?!s)", data)) == 1, path
    box = re.search(rb"/MediaBox\s*\[\s*0\s+0\s+([\d.]+)\s+([\d.]+)\s*\]", data)
    assert box, path
    return float(box.group(1)), float(box.group(2))


# ----------------------------------------------------------------------------- tests


def test_default_folder_and_files(report, run_file):
    assert report == run_file[0].with_name("synthetic-report") / "index.html"
    out = report.parent
    pngs = sorted(p.stem for p in out.glob("*.png"))
    assert pngs == sorted([
        "fig02_wall", "fig03_event_wall", "fig04_networks", "fig04_persistence", "fig05_event",
        "fig06_wall_mean", "fig07_global", "fig08_global_derivatives", "fig09_local",
        "figA1_contacts", "figA2_stress", "figA3_energy",
    ])  # fmt: skip
    for png in out.glob("*.png"):
        width, height = drawn_png(png)
        # its PDF: one page of the same figure (PNG at 110 dpi, PDF in points)
        assert pdf_page_size(out / "pdf" / f"{png.stem}.pdf") == pytest.approx(
            (width * 72 / 110, height * 72 / 110), abs=72 / 110
        ), png.stem
    # slip.gif: one GIF frame per table row from Delta t = -8 to +3 tau_c around the
    # first slip (every other row: at most MAX_ANIMATION_FRAMES), each drawn anew
    t = pd.read_csv(run_file[1])["time"].to_numpy()
    t0 = ONSETS[0] + DT  # its onset (test_csv_tables)
    lo = int(np.searchsorted(t, t0 + ANIMATION_SPAN[0] - 1e-9))
    hi = int(np.searchsorted(t, t0 + ANIMATION_SPAN[1] + 1e-9))
    stride = -(-(hi - lo) // MAX_ANIMATION_FRAMES)
    gif = out / "slip.gif"
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    with Image.open(gif) as im:
        assert im.n_frames == len(range(lo, hi, stride)) > 1
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert first.shape == last.shape and not np.array_equal(first, last)


def test_csv_tables(report):
    out = report.parent
    events = pd.read_csv(out / "events.csv")
    assert len(events) == len(ONSETS)
    # every slip's v_x is 2e-2 sin(pi s / 3) from s = t - t0 = 0: at t0 itself v_x is
    # still the stick's (below v_f), at t0 + DT it is 4e-3 > v*_f = 2e-3. Rough and fine
    # onset are therefore both the first sample after t0.
    np.testing.assert_allclose(events["onset_time"], np.array(ONSETS) + DT, rtol=0, atol=1e-9)
    assert events["onset"].tolist() == events["rough_onset"].tolist()
    assert events["onset"].tolist() == [round(t0 / DT) + 1 for t0 in ONSETS]
    epoch = pd.read_csv(out / "epoch.csv")
    assert len(epoch) == 101 and epoch["delta_t"].iloc[0] == pytest.approx(-20.0)
    assert {"W2B0_mean", "W2B0_sem", "TP0_mean", "sxy_abs_mean"} <= set(epoch.columns)
    rise = pd.read_csv(out / "rise.csv", index_col="measure")
    assert list(rise["rank"]) == list(range(1, len(rise) + 1))
    assert rise.loc["W2B0", "group"] == "local" and rise.loc["TP0", "group"] == "global"
    assert rise.loc["W2B0", "shape"] == "accelerating"
    assert rise.loc["TP0", "shape"] == "linear"
    assert rise.loc["W2B0", "rank"] < rise.loc["TP0", "rank"]
    verdict = pd.read_csv(out / "verdict.csv")
    assert {"measure", "window", "paper", "n_events", "effect", "effect_lo", "effect_hi",
            "control_effect", "control_lo", "control_hi", "verdict", "reason"} <= set(verdict)
    assert not verdict.duplicated(["measure", "window"]).any()
    assert (verdict["n_events"].fillna(0) <= len(ONSETS)).all()
    tested = verdict[verdict["verdict"] != "untestable"]
    assert set(tested["verdict"]) == {"inconclusive"}  # 5 slips: too few to tell
    assert all("too few events" in reason for reason in tested["reason"])
    untestable = verdict[verdict["verdict"] == "untestable"]  # each says why
    assert untestable["reason"].str.len().min() > 10


def test_page_links_exist_and_are_relative(report):
    out = report.parent
    text = report.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text
    assert text.count("<script") == 1 and SORTER in text  # only the tables' sorter
    for target in links(report):
        assert not re.match(r"^[a-z]+:", target) and not target.startswith("/"), target
        assert (out / target).exists(), target
    for word in ("System disks N", "Slip events", "Mean interval", "accelerating", "slip.gif"):
        assert word in text
    assert text.index("Does it reproduce the paper?") < text.index("<h2>Run</h2>")


def test_page_in_headless_chromium(report, tmp_path):
    if not CHROMIUM.exists():
        pytest.skip("headless browser check needs Debian's chromium at /usr/bin/chromium")
    check = report.with_name("browser-check.html")
    check.write_text(report.read_text(encoding="utf-8").replace("</body>",
                     IMAGE_CHECK + "</body>"), encoding="utf-8")  # fmt: skip
    try:
        dom = dump_dom(check, tmp_path)
    finally:
        check.unlink()
    found = re.search(r"IMAGES (\d+) BAD (\d+) \[(.*?)\]", dom)
    assert found, dom[-2000:]
    assert int(found.group(1)) == len(list(report.parent.glob("*.png"))) + 1  # PNGs + GIF
    assert found.group(2) == "0", found.group(3)
    assert "What changes before a slip" in dom
    layout = re.search(r"WIDTH (\d+) VERDICT (\d+) of (\d+) RANKING (\d+) of (\d+)", dom)
    assert layout, dom[-2000:]
    width, verdict_right, n_verdict, table_right, n_cells = map(int, layout.groups())
    assert width == 1280 and n_verdict > 0 and n_cells > 0
    assert verdict_right <= width  # the verdict column is on screen at 1280 px
    assert table_right <= width  # and so is every table cell
    sorted_by = re.search(r"RATIOS \[(.*?)\] PAIRS (\d+) of (\d+)", dom)
    assert sorted_by, dom[-2000:]
    cells = sorted_by.group(1).split("|")
    ratios = [float(cell.replace("\u2212", "-").split()[0]) for cell in cells]
    assert len(ratios) > 5 and ratios == sorted(ratios)  # a click on "ratio" sorts by it
    assert sorted_by.group(2) == sorted_by.group(3)  # every reason still under its row


@pytest.mark.parametrize("n_slips", [0, 1])
def test_too_few_events_still_renders(run_file, tmp_path, n_slips):
    path, table_path = run_file
    table = pd.read_csv(table_path)
    t = table["time"].to_numpy()
    vx = np.full(t.size, 1e-4)
    vx[(t > 100) & (t < 103)] = 2e-2 if n_slips else 1e-4
    events = detect_slips(t, vx, x=table["wall_x"], y=table["wall_y"],
                          spring_force=table["spring_force"])  # fmt: skip
    assert len(events) == n_slips
    page = write_report(analyze_run(path, table, events, animate=False), tmp_path / "few")
    text = page.read_text(encoding="utf-8")
    assert "Too few slip events" in text
    for target in links(page):
        assert (page.parent / target).exists(), target
    drawn_png(page.parent / "fig02_wall.png")
    assert pdf_page_size(page.parent / "pdf" / "fig02_wall.pdf")
    assert pd.read_csv(page.parent / "events.csv").shape[0] == n_slips


def test_forecast_section_is_embedded_when_present(run_file, tmp_path):
    from stickslip.forecast.evaluation import too_few
    from stickslip.forecast.results import ForecastResult

    path, table_path = run_file
    out = tmp_path / "rep"
    (out / "forecast").mkdir(parents=True)
    result = ForecastResult(too_few((1.0, 2.0), 3, 6), n_events=3, figures={})
    (out / "forecast" / "forecast.json").write_text(json.dumps(result.to_json()))
    page = report_run(path, out, table=table_path, progress=False)
    text = page.read_text()
    assert '<section id="forecast">' in text and "Forecasting slips" in text
    assert result.message in text


def test_report_command_measures_by_replay_and_writes_the_report(run_file, tmp_path, capsys):
    """`stickslip report RUN.h5`: slips from the wall series, every measure in the 20
    tau_c before each slip from the run's frames, the report in RUN-report/ beside it
    (--no-animation: without the GIF, which the default-folder test checks)."""
    path = tmp_path / "copy.h5"
    shutil.copyfile(run_file[0], path)
    assert main(["report", str(path), "-q", "--no-animation"]) == 0
    page = tmp_path / "copy-report" / "index.html"
    assert capsys.readouterr().out == f"report: {page}\n"
    out = page.parent
    with open_run(path) as run:
        wall = {k: np.asarray(run.wall[k]) for k in ("time", "vx", "x", "y", "spring_force")}
        events = detect_slips(wall["time"], wall["vx"], x=wall["x"], y=wall["y"],
                              spring_force=wall["spring_force"])  # fmt: skip
        onsets = events.onsets
        # the measures of the 101 samples up to each onset, from the stored frames
        windows = [measure_table(run.cell, run.frames(o - 100, o + 2)).iloc[:101]
                   for o in onsets]  # fmt: skip
    written = pd.read_csv(out / "events.csv")
    assert written["onset"].tolist() == onsets.tolist() and len(onsets) == len(ONSETS)
    np.testing.assert_array_equal(written["onset_time"], events.table["onset_time"])
    np.testing.assert_array_equal(written["end"], events.table["end"])
    epoch = pd.read_csv(out / "epoch.csv", index_col="delta_t")
    np.testing.assert_allclose(epoch.index, np.arange(-100, 1) * DT, atol=1e-9)
    rise = pd.read_csv(out / "rise.csv", index_col="measure")
    for measure in ("W2B0", "Z", "TP0", "RMN", "wall_vx"):
        stack = np.stack([w[measure].to_numpy(float) for w in windows])
        np.testing.assert_allclose(epoch[f"{measure}_mean"], stack.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(epoch[f"{measure}_sem"],
                                   stack.std(axis=0, ddof=1) / np.sqrt(len(onsets)),
                                   rtol=1e-9, atol=1e-300)  # fmt: skip
        # the ranking's ratio: mean at Delta t = -0.2 over mean at -20 (NaN for 0 / 0)
        with np.errstate(invalid="ignore"):
            ratio = stack[:, -2].mean() / stack[:, 0].mean()
        assert rise.loc[measure, "ratio"] == pytest.approx(ratio, rel=1e-12, nan_ok=True), measure
    text = page.read_text(encoding="utf-8")
    assert not (out / "slip.gif").exists() and "slip.gif" not in text
    assert "Slip events</th><td class=\"l\">5 (5 used for the averages)" in text
    assert "copy.h5" in text and "Too few slip events" not in text
    for target in links(page):
        assert (out / target).exists(), target
    assert list(rise["rank"]) == list(range(1, len(rise) + 1))
    verdict = pd.read_csv(out / "verdict.csv")
    before = verdict[verdict["window"] != "after"]
    # one shear stress: |sxy| = |syx| is ranked twice, judged once
    assert set(before["measure"]) == set(rise.index) - {"syx_abs"}
    fixed = before[(before["window"] == "fixed") & (before["verdict"] != "untestable")]
    assert (fixed["n_events"] == len(ONSETS)).all()
    assert set(fixed["verdict"]) == {"inconclusive"}  # 5 slips: too few to tell
