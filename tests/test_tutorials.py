"""The tutorials (tutorials/*.py, plain-text notebooks in jupytext's percent format) run as
notebooks: each is converted with jupytext and executed by nbclient in a fresh ipykernel,
its working directory a temporary folder (nothing lands in the repository); a cell that
raises fails the test, and the outputs must show what the tutorial is about."""

import importlib.util
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
TUTORIALS = ROOT / "tutorials"
NEEDED = ("jupytext", "nbclient", "nbformat", "ipykernel")

# tutorial -> (strings its outputs must contain, files it must have written in its folder)
EXPECTED = {
    "01_paper_in_ten_minutes": (
        ("fixed window (the paper's 20 tau_c before each onset", "inconclusive",
         "fig06_wall_mean.png"),
        ("paper-in-ten-minutes/report/verdict.csv", "paper-in-ten-minutes/report/epoch.csv"),
    ),
    "02_one_force_network": (
        ("Z   = 3   by hand 2 x 12 / 8 = 3", "TP0 and TP1 agree with the hand count",
         "r_bc = 0.166667   by hand 2 / 12 = 0.166667"),
        (),
    ),
    "03_your_own_data": (
        ("2 slips detected", "24 samples, 18 system particles"),
        ("my_data/run.h5", "my_data/slips.png"),
    ),
}  # fmt: skip


def _missing() -> list[str]:
    return [m for m in NEEDED if importlib.util.find_spec(m) is None]


def _text(nb) -> str:
    """Every stream and plain-text output of the executed notebook, in cell order."""
    parts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                parts.append(out.get("text", ""))
            elif "data" in out:
                parts.append(out["data"].get("text/plain", ""))
    return "\n".join(parts)


def _images(nb) -> int:
    return sum("image/png" in out.get("data", {}) for cell in nb.cells
               for out in cell.get("outputs", []))  # fmt: skip


def test_every_tutorial_is_tested():
    assert sorted(p.stem for p in TUTORIALS.glob("[0-9][0-9]_*.py")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=[pytest.mark.slow] if name.startswith("01") else [])
    for name in EXPECTED
])  # fmt: skip
def test_tutorial_runs_as_a_notebook(name, tmp_path):
    missing = _missing()
    if missing:
        pytest.skip(f"running the tutorials needs {', '.join(missing)}: "
                    'pip install "stickslip[test]"')  # fmt: skip
    import jupytext
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel
    from nbclient import NotebookClient

    try:  # ipykernel brings it; a venv finds its own first
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        pytest.skip("no Jupyter kernel named python3: python -m ipykernel install --sys-prefix")

    nb = jupytext.read(TUTORIALS / f"{name}.py")
    assert sum(c.cell_type == "markdown" for c in nb.cells) >= 3, "explain each step"
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})  # fmt: skip
    before = sorted(TUTORIALS.rglob("*"))
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError, naming the cell, if one raises
    seconds = time.perf_counter() - start
    assert sorted(TUTORIALS.rglob("*")) == before, "a tutorial wrote into tutorials/"
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    text = _text(nb)
    strings, files = EXPECTED[name]
    for expected in strings:
        assert expected in text, f"{name}: no output shows {expected!r}"
    for path in files:
        assert (tmp_path / path).is_file(), f"{name}: did not write {path} in its folder"
    assert _images(nb) >= 1, f"{name}: no figure shown"
    print(f"{name}: {seconds:.1f} s")
