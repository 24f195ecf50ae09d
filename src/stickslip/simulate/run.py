"""The run protocol of Sec. 2: relax, prepare, discard, produce; checkpoints and resume.

Phases, in order (each recorded in the run file with its first and last step):
  relax       pressure on, spring end held still, until E_k/E_p < relax_ratio
              (checked every RELAX_CHECK steps; at most relax_max_steps); with
              preparation = "frictionless" without friction (mu = mu_wall = 0); with
              relax_wall_speed > 0 the top wall's descent is slowed by a drag
  prepare     the spring end moves at v_s: prepare_steps steps of shearing
  discard     discard_steps more steps
  production  `samples` samples, one every sample_every steps; the wall series at every
              sample, particles and contacts at every frame_every-th sample

A restart checkpoint (RUN.h5.ckpt: the complete engine state plus the protocol counters)
is written atomically every checkpoint_every * sample_every steps and at every phase
end; in production the same state is also stored in the run file as a snapshot, from
which `stickslip.simulate.replay` recomputes any frame that was not stored. `resume` continues
from the checkpoint; the finished file then holds exactly the samples of an
uninterrupted run (the engine is deterministic and advance(a + b) == advance(a);
advance(b) bit for bit).

engine="lammps" runs the same protocol on stickslip.backends.lammps.LammpsSystem: every
sample is a frame (frame_every = 1; there are no snapshots to replay from), integration
is velocity Verlet, nothing but the run file is saved, and such a run cannot be resumed.
Under mpirun every rank runs the protocol; only rank 0 writes the file.

Progress: with bars shown, the kernels are first compiled (or loaded from numba's cache)
on a small cell of their own, under a bar of their own ("compiling kernels": tens of
seconds for the first run of a build), and every phase's bar shows its rate and the
remaining time only once they are measured on compiled steps (`PhaseBar`). A full disk
ends the run with a `DiskFullError` that says how many samples the file keeps.
"""

from __future__ import annotations

import dataclasses
import importlib
import tempfile
import time
import tomllib
import warnings
from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from stickslip.backends import made_by_lammps
from stickslip.dem import record
from stickslip.dem.system import System
from stickslip.dem.threads import engine_threads, usable_cores
from stickslip.measures.pipeline import warm_up
from stickslip.measures.strided import identity
from stickslip.model.config import Config, from_dict, relax_drag, same_physics
from stickslip.model.engine import Engine
from stickslip.model.errors import DiskFullError, StickslipError, StickslipWarning, disk_full
from stickslip.model.frame import Frame
from stickslip.simulate.rows import RowRecorder
from stickslip.store import RunFileError, RunWriter, UnreadableRunError, open_run
from stickslip.store.checkpoint import load_checkpoint, save_checkpoint

PHASES = ("relax", "prepare", "discard", "production")
ENGINES = {"stickslip": "stickslip.dem.system:System",
           "lammps": "stickslip.backends.lammps:LammpsSystem"}  # --engine: its class
RELAX_CHECK = 100  # steps between E_k/E_p checks while relaxing
RECORD_CHUNK = 256  # production samples per compiled call (and progress update) at most
MEASURE_EVERY = 10  # samples between the forecast's measure rows made during production
# the cell that compile_kernels compiles the engine's kernels on (tests/test_run.py's tiny
# cell), and the steps it runs there in each setting of the protocol
WARM_CELL = {"n_particles": 60, "box_width": 8.0, "top_wall_particles": 7, "threads": 1}
WARM_STEPS = 20


@dataclasses.dataclass
class Progress:
    """Where the protocol stands: saved in every checkpoint."""

    phase: int = 0  # index into PHASES; len(PHASES) when finished
    phase_steps: int = 0  # steps done in the current phase
    phase_start: int = 0  # global step at which the current phase began
    samples: int = 0  # production samples written
    frames: int = 0  # frames written

    @property
    def name(self) -> str:
        return PHASES[self.phase] if self.phase < len(PHASES) else "done"


def checkpoint_path(path: Path) -> Path:
    return path.with_name(path.name + ".ckpt")


class Simulation:
    """One run of the protocol writing one trajectory file.

    observers: callables receiving every stored Frame (for in-situ analysis).
    engine: "stickslip" (stickslip.dem) or "lammps" (stickslip.backends.lammps).
    measure_every: the stride of the forecast's measure rows, measured during production
    into the run's sidecar (stickslip.measures.strided); 0: none. Only the stickslip
    engine measures them. measure_aside: measure them in a second process, beside the
    engine (for a spare core: see `spare_core`); the same rows either way.
    """

    def __init__(
        self,
        cfg: Config,
        path,
        *,
        observers: tuple[Callable[[Frame], None], ...] = (),
        progress: bool = True,
        engine: str = "stickslip",
        measure_every: int = MEASURE_EVERY,
        measure_aside: bool = False,
    ):
        self.engine_class = engine_class(engine)
        self.cfg = self.engine_class.config_for(cfg)
        self.engine = engine
        self.path = Path(path)
        self.observers = observers
        self.show_progress = progress
        self.system: Engine | None = None
        self.writer: RunWriter | None = None
        self.at = Progress()
        self.measure_every = int(measure_every) if self.engine_class.records_in_place else 0
        self.rows: RowRecorder | None = None
        self.measure_aside = bool(measure_aside)
        self.kept = Progress()  # where the last checkpoint stands (what a resume keeps)
        self._compiled = False
        self._phases = {"relax": self._relax, "prepare": self._prepare,
                        "discard": self._discard, "production": self._production}  # fmt: skip

    # ---- starting -----------------------------------------------------------------------
    def start(self, *, force: bool = False) -> None:
        """Fresh run: refuses an existing file or checkpoint unless force."""
        ckpt = checkpoint_path(self.path)
        if not force and (self.path.exists() or ckpt.exists()):
            raise RunFileError(
                f"{self.path}: already exists (use --resume to continue it or "
                "--force to replace it)"
            )
        ckpt.unlink(missing_ok=True)
        self._compile()
        self.system = self.engine_class.from_config(self.cfg)
        failure = None
        if self.system.is_root:
            try:
                self.writer = RunWriter.create(
                    self.path,
                    self.system.cell,
                    self.cfg.to_toml(),
                    self.cfg.to_dict(),
                    self.cfg.seed,
                    frame_every=self.cfg.frame_every,
                    overwrite=force,
                    engine=self.system.version,
                )
            except StickslipError as exc:
                failure = exc
            if self.measure_every and failure is None:
                self.rows = RowRecorder.fresh(self.path, *self._rows_args(),
                                              aside=self.measure_aside)  # fmt: skip
        else:  # an MPI rank other than 0 writes nothing
            self.writer, self.observers, self.show_progress = _NullWriter(), (), False
        self._all_ranks_stop_on(failure)

    def _all_ranks_stop_on(self, failure: StickslipError | None) -> None:
        """Raise `failure` on rank 0 and a matching error on every other MPI rank (which
        would otherwise wait for rank 0 in the next collective)."""
        failed = self.system.any_rank(failure is not None)
        if failure is not None:
            raise failure
        if failed:
            raise StickslipError(f"{self.path}: rank 0 could not create the run file")

    def resume(self) -> None:
        """Continue from the checkpoint; a run with no checkpoint yet starts again."""
        if not self.engine_class.can_checkpoint:
            raise StickslipError(f"{self.path}: --engine {self.engine} cannot resume a run "
                                 "(it writes no checkpoint); start it again with "
                                 "--force")  # fmt: skip
        if _made_by_lammps(self.path):
            raise StickslipError(f"{self.path}: a run made with --engine lammps cannot be "
                                 "resumed; start it again with --force")  # fmt: skip
        ckpt = checkpoint_path(self.path)
        if not ckpt.exists():
            if not self.path.exists():
                raise RunFileError(f"{self.path}: nothing to resume (no such run)")
            if is_finished(self.path):
                raise RunFileError(f"{self.path}: the run is already complete")
            self.start(force=True)  # killed before its first checkpoint
            return
        arrays, meta = load_checkpoint(ckpt)
        saved = from_dict(tomllib.loads(meta["config"]), source=str(ckpt))
        if not same_physics(saved, self.cfg, ignore=("samples",)):  # a run may be extended
            raise StickslipError(
                f"{ckpt}: was made with a different config; resume it with "
                "the same config, or start again with --force"
            )
        self._compile()
        self.system = self.engine_class.from_config(self.cfg)
        self.system.restore(arrays, source=str(ckpt))
        if self.cfg.skin > saved.skin:  # its pair list misses pairs the wider skin needs
            self.system.rebuild()
        self.at = Progress(**meta["progress"])
        self.kept = dataclasses.replace(self.at)
        self.writer = RunWriter.reopen(
            self.path, self.at.samples, self.at.frames, n_phases=self.at.phase, tail=arrays
        )
        if self.measure_every:
            self.rows = RowRecorder.resumed(self.path, *self._rows_args(), done=self.at.samples,
                                            aside=self.measure_aside)  # fmt: skip
            if self.rows is not None and self.at.name == "production":
                self.rows.after_sample(self.at.samples, self.system.frame)

    def _compile(self) -> None:
        """With bars shown: compile the engine's kernels (and the measures production
        computes here) before the bars start timing (see compile_kernels). Without, the
        first steps compile them, as they would anyway: nothing then waits on a bar."""
        if self._compiled or not self.show_progress or self.engine_class is not System:
            return
        compile_kernels(self.cfg, measures=bool(self.measure_every and not self.measure_aside))
        self._compiled = True

    def _rows_args(self) -> tuple:
        """What a RowRecorder of this run is made with, after its path."""
        return (self.system.cell, self.measure_every, self.cfg.samples,
                identity(self.cfg.to_dict()))  # fmt: skip

    # ---- running ------------------------------------------------------------------------
    def run(self) -> Path | None:
        """Run every remaining phase; the file is closed (and complete) on return. Returns
        its path (None on MPI ranks that do not write). A full disk raises DiskFullError
        (the file then holds the samples of the last checkpoint, and resumes from it)."""
        try:
            try:
                while self.at.phase < len(PHASES):
                    self._phases[self.at.name]()
                    self._end_phase()
            finally:
                if self.rows is not None:
                    self.rows.stop()
                if self.writer is not None:
                    self.writer.close()
        except (OSError, StickslipError) as exc:
            if not disk_full(exc):  # ENOSPC, also when raised again while closing
                raise
            raise self._disk_full() from exc
        if isinstance(self.writer, _NullWriter):
            return None
        checkpoint_path(self.path).unlink(missing_ok=True)
        return self.path

    def _disk_full(self) -> DiskFullError:
        if self.system is not None and self.system.can_checkpoint:
            return DiskFullError(self.path, self.kept.samples, self.at.name)
        return DiskFullError(self.path, self.kept.samples, self.at.name,  # LAMMPS
                             "start it again with --force (a run with --engine lammps "
                             "cannot be resumed)")  # fmt: skip

    def _relax(self) -> None:
        cfg, system = self.cfg, self.system
        system.drive_speed = 0.0
        system.wall_drag = relax_drag(cfg)
        system.set_friction(cfg.preparation != "frictionless")
        with self._bar(None) as bar:
            while self.at.phase_steps < cfg.relax_max_steps:
                ek, ep = system.energies()
                bar.set_postfix_str(f"Ek/Ep={ek / ep:.2e}" if ep > 0 else "Ek/Ep=inf", False)
                if ep > 0 and ek / ep < cfg.relax_ratio:
                    return
                self._advance(RELAX_CHECK, bar)
                self._checkpoint_if_due(RELAX_CHECK)
        ek, ep = system.energies()
        if cfg.relax_max_steps > 0 and not (ep > 0 and ek / ep < cfg.relax_ratio):
            ratio = f"{ek / ep:.2g}" if ep > 0 else "inf"
            warnings.warn(f"{self.path}: the relaxation stopped at relax_max_steps = "
                          f"{cfg.relax_max_steps} with E_k/E_p = {ratio}, above relax_ratio = "
                          f"{cfg.relax_ratio:g} (the bed was still settling)",
                          StickslipWarning, stacklevel=2)  # fmt: skip

    def _prepare(self) -> None:
        self._shear(self.cfg.prepare_steps)

    def _discard(self) -> None:
        self._shear(self.cfg.discard_steps)

    def _shear(self, total: int) -> None:
        self.system.drive_speed = self.cfg.v_s
        self.system.wall_drag = 0.0
        chunk = self.cfg.sample_every * 100
        with self._bar(total) as bar:
            while self.at.phase_steps < total:
                n = min(chunk, total - self.at.phase_steps)
                self._advance(n, bar)
                self._checkpoint_if_due(n)

    def _production(self) -> None:
        cfg = self.cfg
        self.system.drive_speed = cfg.v_s
        in_place = self.system.records_in_place and not self.observers
        if self.rows is not None and not self.measure_aside and not self._compiled:
            warm_up()  # compile the measures before the bar starts timing
        with self._bar(cfg.samples * cfg.sample_every) as bar:
            while self.at.samples < cfg.samples:
                n = min(RECORD_CHUNK, cfg.samples - self.at.samples, self._to_next_state())
                if self.rows is not None:  # end the chunk where a measure row needs a frame
                    n = min(n, self.rows.next_stop(self.at.samples) - self.at.samples)
                if in_place:  # compiled: the engine writes into the file's buffer
                    record_samples(self.system, self.writer, n, cfg.sample_every)
                else:
                    for sample in range(self.at.samples, self.at.samples + n):
                        self._sample(sample)
                if self.rows is not None:
                    self.rows.after_sample(self.at.samples + n, self.system.frame)
                self.at.frames = self.writer.n_frames
                self.at.samples += n
                self.at.phase_steps += n * cfg.sample_every
                bar.update(n * cfg.sample_every)
                self._snapshot_if_due()
                self._checkpoint_if_due(n * cfg.sample_every)

    def _snapshot_every(self) -> int:
        """Production samples between replay snapshots (0: only checkpoints store them)."""
        return self.cfg.snapshot_every if self.system.can_checkpoint else 0

    def _to_next_state(self) -> int:
        """Samples until production next takes the engine's state (checkpoint, snapshot)."""
        at = self.at.samples
        every = [e for e in (self.cfg.checkpoint_every, self._snapshot_every()) if e]
        return min(e - at % e for e in every)

    def _snapshot_if_due(self) -> None:
        """Store a replay snapshot at a multiple of `snapshot_every` where no checkpoint
        (which stores its own) falls, nor the end of production."""
        at, cfg, every = self.at.samples, self.cfg, self._snapshot_every()
        if every and at % every == 0 and at % cfg.checkpoint_every and at < cfg.samples:
            self.writer.append_snapshot(at, self.system.state())

    def _sample(self, sample: int) -> None:
        """One production sample the generic way (any engine; observers get every Frame)."""
        system, writer = self.system, self.writer
        system.advance(self.cfg.sample_every)
        writer.append_sample(system.step_count, system.time, system.wall)
        if writer.is_frame_sample(sample):
            frame = system.frame()
            writer.append_frame(frame)
            for observe in self.observers:
                observe(frame)

    def _advance(self, n: int, bar) -> None:
        self.system.advance(n)
        self.at.phase_steps += n
        bar.update(n)

    def _checkpoint_if_due(self, last: int) -> None:
        """Checkpoint when the last `last` steps crossed a multiple of the interval; call
        it only once the protocol counters describe the engine's state."""
        every = self.cfg.checkpoint_every * self.cfg.sample_every
        if (self.at.phase_steps - last) // every != self.at.phase_steps // every:
            self.checkpoint()

    def _end_phase(self) -> None:
        system = self.system
        self.writer.mark_phase(self.at.name, self.at.phase_start, system.step_count)
        if self.at.name == "relax":
            system.attach_spring()
            system.set_friction(True)
        self.at = dataclasses.replace(
            self.at, phase=self.at.phase + 1, phase_steps=0, phase_start=system.step_count
        )
        self.checkpoint()

    def checkpoint(self) -> None:
        """Flush the file, then save the restart state (atomic replace); an engine that
        cannot checkpoint (LAMMPS) only flushes the file."""
        if not self.system.can_checkpoint:
            self.writer.flush()
            self.kept = dataclasses.replace(self.at)
            return
        state = self.system.state()
        if self.at.name == "production":
            self.writer.append_snapshot(self.at.samples, state)
        tail = self.writer.tail()  # flushes the file
        if self.rows is not None:  # the rows, then the checkpoint that vouches for them
            self.rows.save()
        meta = {"config": self.cfg.to_toml(), "progress": dataclasses.asdict(self.at)}
        save_checkpoint(checkpoint_path(self.path), state | tail, meta)
        self.kept = dataclasses.replace(self.at)

    def _bar(self, total):
        return PhaseBar(
            total=total,
            desc=f"{self.at.name:>10}",
            unit="step",
            unit_scale=True,
            initial=self.at.phase_steps,
            disable=not self.show_progress,
            dynamic_ncols=True,
            smoothing=0.1,
            mininterval=1.0,
        )


class PhaseBar(tqdm):
    """A phase's bar that shows a rate and the remaining time only once they are measured
    on compiled steps: its first update (the phase's first chunk, which may have compiled
    a kernel, started the engine's threads or the writer's) is counted but not timed, and
    until the first display after a timed update the bar shows counts and elapsed time
    only. Otherwise a tqdm bar (mininterval, smoothing: as given)."""

    UNTIMED = "{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"
    UNTIMED_OPEN = "{desc}: {n_fmt}{unit} [{elapsed}{postfix}]"  # no total (relax)

    def __init__(self, *args, bar_format=None, **kwargs):
        untimed = self.UNTIMED if kwargs.get("total") else self.UNTIMED_OPEN
        super().__init__(*args, bar_format=untimed, **kwargs)
        self.timed_format = bar_format  # None: tqdm's own, with rate and remaining time
        self.timing = "untimed"  # then "timing" (counting timed steps), then "timed"

    def update(self, n=1):
        if self.disable:
            return super().update(n)
        if self.timing == "untimed":  # the clock of the rate starts after these n
            self.timing = "timing"
            self.n += n
            self.last_print_n, self.last_print_t = self.n, self._time()
            self.refresh()
            return True
        shown = super().update(n)  # a display here follows a rate measured since then
        if shown and self.timing == "timing":
            self.timing = "timed"
            self.bar_format = self.timed_format
            self.refresh()
        return shown


def compile_kernels(cfg: Config, *, measures: bool = False, progress: bool = True) -> float:
    """Compile (or load from numba's cache) every kernel that a run of cfg calls, on a
    small cell of its own (WARM_CELL) through each setting of the protocol and a
    production into a temporary file, under a bar labelled "compiling kernels"; with
    `measures`, also the measures production computes (measures.pipeline.warm_up).
    Returns the seconds it took. It touches no state of any run (the kernels' types do
    not depend on the cell's size, so the run then compiles nothing); a config whose
    small cell cannot be built or run leaves the compiling to the run's first steps."""
    start = time.perf_counter()
    stages = ["engine", "recorder"] + (["measures"] if measures else [])
    with tqdm(total=len(stages), desc="compiling kernels", disable=not progress,
              bar_format="{desc} ({n}/{total}) [{elapsed}{postfix}]", dynamic_ncols=True,
              leave=False,
              mininterval=1.0) as bar:  # fmt: skip
        try:
            bar.set_postfix_str(stages[0])
            small = cfg.replace(**WARM_CELL)
            system = System.from_config(small)
            system.energies()
            system.wall_drag = relax_drag(small)  # as the relaxation ...
            system.set_friction(small.preparation != "frictionless")
            system.advance(WARM_STEPS)
            system.attach_spring()  # ... and the shear after it
            system.set_friction(True)
            system.drive_speed, system.wall_drag = small.v_s, 0.0
            system.advance(WARM_STEPS)
            system.frame()
            bar.update()
            bar.set_postfix_str(stages[1])
            with tempfile.TemporaryDirectory(prefix="stickslip-kernels-") as tmp:
                with RunWriter.create(Path(tmp) / "kernels.h5", system.cell, small.to_toml(),
                                      small.to_dict(), small.seed, frame_every=1,
                                      background=False) as writer:  # fmt: skip
                    record_samples(system, writer, 2, small.sample_every)
            bar.update()
            if measures:
                bar.set_postfix_str(stages[2])
                warm_up()
                bar.update()
            bar.set_postfix_str("done")
        except (StickslipError, ValueError, OSError):  # e.g. a cell too small for cfg
            pass  # the run's first steps compile what is left
    return time.perf_counter() - start


def record_samples(system, writer: RunWriter, n_samples: int, sample_every: int) -> None:
    """Advance an engine that records in place (dem.system.System) by n_samples samples of
    sample_every steps, its compiled producer writing each sample as append_sample and
    append_frame would, block by block of the writer. Keep n_samples to a fraction of a
    second of engine time (the protocol uses at most RECORD_CHUNK): the writer's flush
    interval is checked at the end."""
    at = writer.recording_counter()
    n = len(system.cell.radii)
    while at[record.DONE] < n_samples:
        with writer.buffer(n, system.max_contacts) as block:
            block.full = system.record(n_samples, sample_every, writer.frame_every,
                                       block.buffers, block.fill, at)  # fmt: skip
    writer.done_recording()


def engine_class(name: str) -> type[Engine]:
    """The engine class of `--engine name` (ENGINES; its module imported on first use)."""
    if name not in ENGINES:
        raise StickslipError(f"unknown engine {name!r} (choose from {', '.join(ENGINES)})")
    module, attr = ENGINES[name].split(":")
    return getattr(importlib.import_module(module), attr)


class _NullWriter:
    """What MPI ranks other than 0 write to: nothing (rank 0 writes the file). Only
    LAMMPS runs have such ranks, and LAMMPS does not record in place."""

    frame_every = 1
    n_frames = 0

    def is_frame_sample(self, sample: int) -> bool:
        return True

    def append_sample(self, *args) -> None:
        pass

    append_frame = mark_phase = flush = close = append_sample


def _made_by_lammps(path: Path) -> bool:
    if not path.is_file():
        return False
    try:
        with open_run(path) as run:
            return made_by_lammps(run.versions.get("engine"))
    except UnreadableRunError:  # nothing in it to tell (resume decides what to do)
        return False


def spare_core(cfg: Config) -> bool:
    """Whether a run of cfg leaves a core of this process's idle: its engine runs one
    thread (dem.threads) and the process may use more than one core."""
    return usable_cores() > 1 and engine_threads(cfg.threads, cfg.n_particles) == 1


def is_finished(path) -> bool:
    """Whether a run file holds a finished run; False also if nothing in it can be read
    (killed while it was being created, it holds nothing to keep). A damaged file that
    can still be read in part raises, so that it is salvaged, not overwritten."""
    try:
        with open_run(path) as run:
            return any(p["name"] == "production" for p in run.phases)
    except UnreadableRunError:
        return False


def simulate(
    cfg: Config,
    path,
    *,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    observers=(),
    engine: str = "stickslip",
    measure_every: int = MEASURE_EVERY,
    measure_aside: bool = False,
) -> Path | None:
    """Run the whole protocol of cfg into the trajectory file `path`; returns the path
    (None on the MPI ranks of a LAMMPS run that do not write). measure_every,
    measure_aside: see Simulation."""
    sim = Simulation(cfg, path, observers=observers, progress=progress, engine=engine,
                     measure_every=measure_every, measure_aside=measure_aside)  # fmt: skip
    if resume:
        sim.resume()
    else:
        sim.start(force=force)
    return sim.run()
