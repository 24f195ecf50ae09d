"""Behaviour pinned across refactors: a short run's file and measures table hash to the
digests recorded before the refactor (tests/data/pinned.json).

IEEE arithmetic without fast-math gives the same bits on every x86-64 processor, but the
maths library and the code numba generates for a processor may differ: the digests are
compared where they were recorded (same architecture, processor model and vector
instructions, numpy and numba versions) and the test skips elsewhere, saying why; under
CI (CI=true) a numpy or numba other than the recorded one is a failure instead, since CI
installs the recorded versions (constraints.txt at the repository root pins them).
`python tests/test_pinned.py --record` rewrites the file; do that only for a change of
results that is a documented decision of its own.
"""

import hashlib
import json
import os
import platform
import re
import sys
from pathlib import Path

import h5py
import numba
import numpy as np
import pytest

from stickslip.measures.pipeline import measure_table
from stickslip.model.config import Config
from stickslip.simulate.run import simulate
from stickslip.store import open_run

PINNED = Path(__file__).parent / "data" / "pinned.json"
CONSTRAINTS = Path(__file__).parents[1] / "constraints.txt"
# frozen with the digests (not shared with other tests, whose small configs may change)
CONFIG = dict(
    n_particles=60,
    box_width=8.0,
    top_wall_particles=7,
    relax_ratio=1e-2,
    relax_max_steps=20000,
    prepare_steps=300,
    discard_steps=100,
    samples=40,
    checkpoint_every=20,
    threads=1,
    skin=0.1,  # the snapshots hold the pair list, which the skin sets (nothing else does)
)


def platform_key() -> str:
    """Architecture, processor (model and the vector instructions numba may use) and the
    numpy and numba versions: where the same code must give the same bits."""
    return (f"{platform.machine()} {_processor()} numpy {np.__version__} "
            f"numba {numba.__version__}")  # fmt: skip


def _processor() -> str:
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown processor"
    model = next((line.split(":", 1)[1].strip() for line in info.splitlines()
                  if line.startswith("model name")), "unknown")  # fmt: skip
    flags = next((line.split(":", 1)[1].split() for line in info.splitlines()
                  if line.startswith("flags")), [])  # fmt: skip
    vector = [f for f in ("sse4_2", "avx", "avx2", "fma", "avx512f") if f in flags]
    return f"{model} ({' '.join(vector)})"


def recorded_versions(key: str) -> dict[str, str]:
    """{"numpy": ..., "numba": ...}: the versions named in a platform key."""
    return dict(re.findall(r"\b(numpy|numba) (\S+)", key))


def under_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("true", "1")


def run_digests(tmp: Path) -> dict[str, str]:
    """sha256 of every dataset of the run file (not the versions, times and names that
    describe where it ran) and of every column of the measures table."""
    path = simulate(Config(**CONFIG), tmp / "run.h5", progress=False)
    out = {}
    with h5py.File(path, "r") as h5:

        def grab(name, obj):
            if isinstance(obj, h5py.Dataset) and not name.startswith("parameters"):
                out[f"file/{name}"] = _digest(obj[()])

        h5.visititems(grab)
    with open_run(path) as run:
        table = measure_table(run.cell, run.frames())
    for column in table.columns:
        out[f"measures/{column}"] = _digest(table[column].to_numpy())
    return out


def _digest(values) -> str:
    array = np.ascontiguousarray(values)
    return hashlib.sha256(str(array.dtype).encode() + array.tobytes()).hexdigest()[:20]


def test_short_run_is_bitwise_the_pinned_one(tmp_path):
    pinned = json.loads(PINNED.read_text())
    recorded = recorded_versions(pinned["platform"])
    here = {"numpy": np.__version__, "numba": numba.__version__}
    if under_ci() and recorded != here:
        pytest.fail(
            f"CI has {here}, the digests were recorded with {recorded}: install "
            "with -c constraints.txt (or record the digests again, as a decision)"
        )
    if pinned["platform"] != platform_key():
        pytest.skip(f"digests recorded on {pinned['platform']}, this is {platform_key()}")
    got = run_digests(tmp_path)
    assert sorted(got) == sorted(pinned["digests"])
    changed = [k for k in got if got[k] != pinned["digests"][k]]
    assert not changed, f"results changed: {changed}"


def test_constraints_pin_the_versions_the_digests_were_recorded_with():
    """CI installs with constraints.txt: it must name the numpy and numba of pinned.json
    (and the llvmlite of that numba), or CI never runs the comparison above."""
    pins = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", CONSTRAINTS.read_text(), re.M))
    recorded = recorded_versions(json.loads(PINNED.read_text())["platform"])
    assert set(recorded) == {"numpy", "numba"}
    assert {k: pins.get(k) for k in recorded} == recorded
    if numba.__version__ == pins["numba"]:  # llvmlite is the one this numba was built on
        import llvmlite

        assert pins.get("llvmlite") == llvmlite.__version__


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        digests = run_digests(Path(tmp))
    PINNED.write_text(json.dumps({"platform": platform_key(), "digests": digests}, indent=1))
    print(f"recorded {len(digests)} digests in {PINNED}")
