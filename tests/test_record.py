"""Compiled production (dem.record): the same file as sample by sample, through any
buffer sizes; touching flags equal to the geometry; the vectorised state check."""

import dataclasses

import numpy as np
import pytest

from stickslip.dem import step
from stickslip.dem.system import System
from stickslip.model.errors import InstabilityError
from stickslip.simulate.run import record_samples, simulate
from stickslip.store import RunWriter, open_run
from test_run import all_datasets, tiny


@pytest.mark.parametrize("frame_every", [1, 3])
def test_compiled_production_equals_sample_by_sample(tmp_path, frame_every):
    cfg = tiny(frame_every=frame_every)
    compiled = simulate(cfg, tmp_path / "compiled.h5", progress=False)
    seen = []  # an observer sends production through the generic per-sample path
    generic = simulate(cfg, tmp_path / "generic.h5", progress=False, observers=(seen.append,))
    assert len(seen) == -(-cfg.samples // frame_every)
    a, b = all_datasets(compiled), all_datasets(generic)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    with open_run(compiled) as run:
        assert run.n_frames == len(seen)
        assert [f.step for f in run.frames()] == [f.step for f in seen]


def sheared(cfg) -> System:
    """A tiny cell relaxed as the protocol does it, with the spring end moving."""
    system = System.from_config(cfg)
    for _ in range(cfg.relax_max_steps // 100):
        ek, ep = system.energies()
        if ek < cfg.relax_ratio * ep:
            break
        system.advance(100)
    system.attach_spring()
    system.drive_speed = cfg.v_s
    return system


def test_record_through_tiny_buffers_equals_one_pass(tmp_path):
    """Full wall and frame blocks, and contact buffers too small for one frame, change
    nothing: the kernel stops, the writer makes room, the kernel goes on."""
    cfg = tiny(frame_every=2)
    files = {}
    tiny_blocks = {"block_frames": 2, "block_samples": 3, "block_contacts": 5}  # grown
    for name, options in (("big", {}), ("tiny", tiny_blocks)):
        system = sheared(cfg)
        path = tmp_path / f"{name}.h5"
        with RunWriter.create(path, system.cell, cfg.to_toml(), cfg.to_dict(), cfg.seed,
                              frame_every=2, **options) as writer:  # fmt: skip
            for n in (7, 1, 12, 5):
                record_samples(system, writer, n, cfg.sample_every)
            assert (writer.n_samples, writer.n_frames) == (25, 13)
        files[name] = all_datasets(path)
    with open_run(tmp_path / "tiny.h5") as run:
        assert sum(len(f.contacts) for f in run.frames()) > 13 * 5
    for name in files["big"]:
        np.testing.assert_array_equal(files["big"][name], files["tiny"][name], err_msg=name)


def test_touching_flags_equal_the_overlaps_of_the_force_evaluation():
    cfg = tiny()
    system = sheared(cfg)
    system.advance(7)  # mid-way between samples: flags are those of the last step
    c = system.contacts()
    pos, r, lx = system.pos, system.cell.radii, cfg.box_width
    d = pos[system.pi] - pos[system.pj]
    d[:, 0] -= lx * np.round(d[:, 0] / lx)
    touching = np.hypot(*d.T) < r[system.pi] + r[system.pj]
    assert 20 < touching.sum() < len(touching)
    np.testing.assert_array_equal(c.i, system.pi[touching])
    np.testing.assert_array_equal(c.j, system.pj[touching])
    np.testing.assert_array_equal(c.fn, system.fn[touching])
    np.testing.assert_array_equal(c.ft, system.ft[touching])
    np.testing.assert_array_equal(c.is_wall, c.j >= system.n_sys)
    assert c.is_wall.any() and not c.is_wall.all()
    assert np.all(system.fn[~touching] == 0) and np.all(c.fn > 0)


@pytest.mark.parametrize(
    "where,value,status",
    [
        ((0, 7, 2), np.nan, step.NOT_FINITE),
        ((1, 9, 0), np.inf, step.NOT_FINITE),
        ((1, 4, 1), -np.inf, step.NOT_FINITE),
        ((0, 11, 1), -5.0, step.ESCAPED),
        ((0, 12, 1), 99.0, step.ESCAPED),
    ],
)
def test_state_check_finds_the_bad_particle(where, value, status):
    g = np.random.default_rng(1).uniform(0, 1, (5, 40, 3))
    gw = np.zeros((5, 1, 2))
    gw[0, 0, 1] = 5.0
    limits = np.array([0.1, 0.5, -1.0, 2.0])  # y must lie in [-1, 5 + 2]
    assert step.check_state(g, gw, limits) == (-1, step.OK)
    g[where] = value
    assert step.check_state(g, gw, limits) == (where[1], status)


def test_non_finite_state_stops_the_run_naming_step_and_particle():
    system = sheared(tiny())
    system.g[1, 17, 0] = np.nan  # particle 17's velocity
    with pytest.raises(InstabilityError, match=r"step \d+: a non-finite .* \(particle 17\)"):
        system.advance(10)


def test_particle_leaving_the_cell_stops_the_run_before_the_list_rebuild():
    system = sheared(tiny())
    start = system.step_count
    system.g[0, 23, 1] = system.limits[step.Y_LOW] - 1.0  # far below the bottom wall
    # it moved more than skin/2: the first step asks for a rebuild, which refuses
    message = rf"step {start}: a particle left the cell \(particle 23\)"
    with pytest.raises(InstabilityError, match=message):
        system.advance(10)


def test_a_blowup_inside_a_compiled_call_leaves_the_file_consistent(tmp_path):
    """Samples recorded before the blow-up reach the file; the counters match it."""
    cfg = tiny(frame_every=2)
    system = sheared(cfg)
    path = tmp_path / "run.h5"
    first = system.step_count
    with RunWriter.create(path, system.cell, cfg.to_toml(), cfg.to_dict(), cfg.seed,
                          frame_every=2, block_frames=2, block_samples=3) as writer:  # fmt: skip
        record_samples(system, writer, 5, cfg.sample_every)
        # particle 23 drifts down, free, and leaves the cell in the call's third sample
        system.g[:, 23, 1] = (system.limits[step.Y_LOW] + 0.5, -0.5 / 25, 0.0, 0.0, 0.0)
        with pytest.raises(InstabilityError, match=r"left the cell \(particle 23\)"):
            record_samples(system, writer, 5, cfg.sample_every)
        counts = writer.n_samples, writer.n_frames
        last = first + 7 * cfg.sample_every  # the step of the 7th and last sample kept
        # the writer knows that sample as its last: a frame of any other step is refused
        frame = system.frame()
        with pytest.raises(ValueError, match=rf"\(last sample step {last}\)"):
            writer.append_frame(dataclasses.replace(frame, step=last + 1))
    with open_run(path) as run:
        assert counts == (7, 4) == (run.n_samples, run.n_frames)
        assert run.wall["step"][-1] == last
        assert np.all(np.diff(run.wall["step"]) == cfg.sample_every)


def test_engine_fingerprint_ignores_comments_and_docstrings_only():
    from stickslip.dem import code_of

    code = 'def f(x):\n    """Twice x."""\n    return 2 * x  # doubled\n'
    assert code_of(code) == code_of("def f(x):\n\n    # a comment\n    return 2 * x\n")
    two_lines = 'def f(x):\n    """Two times x,\n    in d."""\n    return 2 * x'
    assert code_of(code) == code_of(two_lines)
    assert code_of(code) != code_of("def f(x):\n    return 2.0 * x\n")
    hash_in_string = 'def f():\n    return "#"\n'
    assert code_of(hash_in_string) == hash_in_string.strip()
    same_line = 'def f(): "doc"; return 1\n'  # the docstring shares its line with code
    assert code_of(same_line) == same_line.strip()
