"""What the command line says when something goes wrong: one line, what happened, what to do."""

import errno
import pickle

import h5py
import numpy as np
import pytest

from stickslip.cli import error_line, main, parser
from stickslip.model.errors import DiskFullError
from stickslip.simulate.run import checkpoint_path
from stickslip.store import RunWriter
from stickslip.store.checkpoint import load_checkpoint

TINY = ["n_particles=60", "box_width=8.0", "top_wall_particles=7", "relax_ratio=1e-2",
        "relax_max_steps=20000", "prepare_steps=300", "discard_steps=100", "samples=120",
        "checkpoint_every=20", "threads=1"]  # fmt: skip
SETS = [arg for kv in TINY for arg in ("--set", kv)]
FULL_AT = 60  # the simulated disk fills when the file is to hold this many samples

# what h5py raises when a write finds the disk full (its text spans two lines)
H5PY_ENOSPC = ("Can't synchronously write data (file write failed: time = Tue Dec 22 "
               "08:24:07 2026\n, filename = '{path}', file descriptor = 3, errno = 28, "
               "error message = 'No space left on device', buf = 0x7ff7a8075d21, total "
               "write size = 85891, bytes this sub-write = 85891, offset = 2035712)")  # fmt: skip


def all_datasets(path):
    out = {}
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                      if isinstance(obj, h5py.Dataset) and not name.startswith("parameters")
                      else None)  # fmt: skip
    return out


@pytest.fixture
def disk_fills(monkeypatch):
    """The writer's I/O thread finds the disk full once a block would take the file to
    FULL_AT samples, as h5py reports it (the main thread sees it at its next flush)."""
    write = RunWriter._write_block

    def write_or_fail(self, block):
        if self.n_samples >= FULL_AT and block.ns:
            raise OSError(errno.ENOSPC, H5PY_ENOSPC.format(path=self._h5.filename))
        write(self, block)

    monkeypatch.setattr(RunWriter, "_write_block", write_or_fail)
    return monkeypatch


def test_a_full_disk_is_one_line_naming_the_file_its_samples_and_the_resume(
    tmp_path, capsys, disk_fills
):
    run = tmp_path / "run.h5"
    assert main(["simulate", "demo", "-o", str(run), "-q", *SETS]) == 2
    err = capsys.readouterr().err
    _, meta = load_checkpoint(checkpoint_path(run))
    held = meta["progress"]["samples"]
    assert 0 < held < FULL_AT  # the last checkpoint before the disk filled
    assert err == (f"stickslip: error: {run}: the disk is full after {held} samples (the "
                   "file is intact up to them); free space and rerun the same command "
                   "with --resume\n")  # fmt: skip
    assert "Traceback" not in err and "errno" not in err
    # with --resume the same command is the one that resumes
    assert main(["simulate", "demo", "-o", str(run), "-q", "--resume", *SETS]) == 2
    assert capsys.readouterr().err.endswith("; free space and rerun the same command to resume\n")
    disk_fills.undo()  # space freed: the advised command finishes the run ...
    assert main(["simulate", "demo", "-o", str(run), "-q", "--resume", *SETS]) == 0
    whole = tmp_path / "whole.h5"
    assert main(["simulate", "demo", "-o", str(whole), "-q", *SETS]) == 0
    a, b = all_datasets(whole), all_datasets(run)  # ... as if the disk had never filled
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_a_full_disk_in_the_main_job_advises_the_same_command(tmp_path, capsys, disk_fills):
    out = tmp_path / "job"
    assert main(["run", "demo", "-o", str(out), "-q", "--no-forecast", *SETS]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"stickslip: error: {out / 'run.h5'}: ")
    assert err.endswith("; free space and rerun the same command to resume\n")


def test_a_full_disk_elsewhere_is_one_line_naming_the_file():
    args = parser().parse_args(["info", "x.h5"])
    h5 = OSError(errno.ENOSPC, H5PY_ENOSPC.format(path="/data/table.h5"))
    assert error_line(h5, args) == ("/data/table.h5: the disk is full; free space and rerun "
                                    "the same command")  # fmt: skip
    plain = OSError(errno.ENOSPC, "No space left on device", "/data/t.parquet")
    assert error_line(plain, args).startswith("/data/t.parquet: the disk is full;")
    other = OSError("Unable to open file\n(truncated file)")
    assert error_line(other, args) == "Unable to open file (truncated file)"


def test_a_full_disk_error_survives_a_dask_task():
    exc = pickle.loads(pickle.dumps(DiskFullError("r000/run.h5", 1200, "production")))
    assert str(exc) == ("r000/run.h5: the disk is full after 1,200 samples (the file is "
                        "intact up to them); free space and resume the run")  # fmt: skip
    early = DiskFullError("run.h5", 0, "prepare").advising("rerun it")
    assert str(early) == ("run.h5: the disk is full in the prepare phase, before the first "
                          "sample (the file is intact up to its last checkpoint); free "
                          "space and rerun it")  # fmt: skip


@pytest.mark.parametrize("argv,advice", [
    (["run"], " (rerun the same command to resume)"),
    (["simulate", "demo", "-o", "run.h5"], " (resume with --resume)"),
    (["info", "run.h5"], "")])  # fmt: skip
def test_an_interrupted_command_says_how_to_go_on(monkeypatch, capsys, argv, advice):
    from stickslip import cli

    def interrupted(args):
        raise KeyboardInterrupt

    for command in ("cmd_run", "cmd_simulate", "cmd_info"):
        monkeypatch.setattr(cli, command, interrupted)
    assert main(argv) == 130
    assert capsys.readouterr().err == f"stickslip: interrupted{advice}\n"
