"""What the run protocol needs of an engine: `stickslip.dem.system.System` and
`stickslip.backends.lammps.LammpsSystem` both implement `Engine`, and
`stickslip.simulate.run.Simulation` calls it without asking which one it has; the flags
`can_checkpoint` and `records_in_place` say whether it also is a `CheckpointingEngine`
(ours) and a `RecordingEngine` (ours).

Units are reduced (d, m, tau_c). MPI lives behind the protocol: an engine that runs on
several ranks says which one writes (`is_root`) and combines a flag over them
(`any_rank`); a single-process engine is its own root.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from stickslip.model.frame import Cell, Frame, Wall


@runtime_checkable
class Engine(Protocol):
    """A sheared cell that the run protocol advances, samples and checkpoints."""

    cell: Cell
    drive_speed: float  # the spring end's speed, d / tau_c (0 while relaxing)
    wall_drag: float  # drag on the top wall's y velocity, m / tau_c (relax_wall_speed)

    @classmethod
    def from_config(cls, cfg) -> Engine:
        """A fresh cell of cfg (a Config), packed as stickslip.dem.packing does."""

    @classmethod
    def config_for(cls, cfg):
        """The config this engine runs in place of cfg (what it cannot do, changed)."""

    @property
    def version(self) -> str:
        """What computed the run, stored in the run file (the engine's fingerprint)."""

    @property
    def is_root(self) -> bool:
        """True on the process that writes the run file."""

    @property
    def can_checkpoint(self) -> bool:
        """Whether `state` and `restore` make a bitwise restart (resume and replay)."""

    @property
    def records_in_place(self) -> bool:
        """Whether `record` writes samples straight into the writer's buffers."""

    @property
    def step_count(self) -> int: ...

    @property
    def time(self) -> float: ...

    @property
    def wall(self) -> Wall: ...

    def advance(self, n_steps: int) -> None: ...

    def attach_spring(self) -> None:
        """Start the pulling spring at the wall's current x (end of the relaxation)."""

    def set_friction(self, on: bool) -> None:
        """Coulomb friction as configured, or none (a frictionless preparation)."""

    def energies(self) -> tuple[float, float]:
        """(E_k, E_p) of the system particles, m d^2 / tau_c^2."""

    def frame(self) -> Frame | None:
        """The current sample (None on ranks that are not the root)."""

    def any_rank(self, flag: bool) -> bool:
        """`flag` or'ed over every rank of the engine (for errors on one rank)."""


@runtime_checkable
class CheckpointingEngine(Engine, Protocol):
    """An engine whose state restarts it bit for bit (`can_checkpoint`): resume, replay."""

    def state(self) -> dict[str, np.ndarray]: ...

    def restore(self, arrays: dict[str, np.ndarray], source: str = "restart state") -> None: ...


@runtime_checkable
class RecordingEngine(CheckpointingEngine, Protocol):
    """An engine that writes samples into the writer's buffers itself (`records_in_place`)."""

    @property
    def max_contacts(self) -> int:
        """An upper bound of the contacts of a frame (the listed pairs)."""

    def record(self, n_samples: int, sample_every: int, frame_every: int, out, fill,
               at) -> bool:  # fmt: skip
        """Advance and write samples into `out` (dem.record.Buffers) at `fill`; True when
        it stopped because `out` is full."""
