"""Tests of atomic restart checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

from stickslip.store.checkpoint import META_KEY, CheckpointError, load_checkpoint, save_checkpoint


def state(seed: int) -> tuple[dict[str, np.ndarray], dict]:
    rng = np.random.default_rng(seed)
    arrays = {
        "positions": rng.normal(size=(30, 2)),
        "gear": rng.normal(size=(5, 30, 3)),
        "tangential": rng.normal(size=77).astype(np.float32),
        "pairs": rng.integers(0, 30, (77, 2)).astype(np.int32),
        "rng_key": np.array([2**64 - 1, 3], np.uint64),
        "sticking": rng.random(77) < 0.5,
        "empty": np.zeros((0, 2)),
    }
    meta = {
        "phase": "production",
        "sample": seed,
        "step": 10 * seed,
        "dt": 0.1 / 3,
        "rng_state": '{"state": 123456789012345678901234567890}',
        "done": False,
    }
    return arrays, meta


def assert_state_equal(got, want) -> None:
    arrays, meta = got
    assert meta == want[1]
    assert arrays.keys() == want[0].keys()
    for name, value in want[0].items():
        assert arrays[name].dtype == value.dtype and arrays[name].shape == value.shape
        assert arrays[name].tobytes() == value.tobytes()


def test_round_trip_is_bit_exact(tmp_path):
    path = tmp_path / "run.ckpt.npz"
    save_checkpoint(path, *state(1))
    assert_state_equal(load_checkpoint(path), state(1))
    save_checkpoint(path, *state(2))
    assert_state_equal(load_checkpoint(path), state(2))


def test_failed_save_keeps_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "run.ckpt.npz"
    save_checkpoint(path, *state(1))

    def crash(fh, **_):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError("disk gone")

    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(OSError, match="disk gone"):
        save_checkpoint(path, *state(2))
    monkeypatch.undo()
    assert_state_equal(load_checkpoint(path), state(1))
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_half_written_temp_file_is_ignored_and_removed(tmp_path):
    path = tmp_path / "run.ckpt.npz"
    save_checkpoint(path, *state(1))
    stale = tmp_path / f".{path.name}.x1y2.tmp"  # left by a save killed before its rename
    stale.write_bytes(b"PK\x03\x04 truncated")
    assert_state_equal(load_checkpoint(path), state(1))
    assert not stale.exists()


def test_clear_errors(tmp_path):
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_text("hello")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(junk)
    plain = tmp_path / "plain.npz"
    np.savez(plain, x=np.arange(3))
    with pytest.raises(CheckpointError, match="not a stickslip checkpoint"):
        load_checkpoint(plain)
    with pytest.raises(ValueError, match="reserved"):
        save_checkpoint(tmp_path / "c.npz", {META_KEY: np.zeros(1)}, {})


def test_damaged_checkpoints_are_refused_never_trusted(tmp_path):
    """Cut short anywhere or with bytes changed anywhere (the zip's CRC-32 covers every
    array): a one-line CheckpointError naming the file, or the state exactly as saved
    (damage to bytes that hold no data, e.g. a zip time stamp)."""
    path = tmp_path / "ckpt.npz"
    save_checkpoint(path, *state(1))
    good = path.read_bytes()
    rng = np.random.default_rng(4)
    damaged, refused = tmp_path / "damaged.npz", 0
    for k in range(120):
        data = bytearray(good[: rng.integers(0, len(good))] if k % 2 else good)
        if k % 2 == 0:
            at = int(rng.integers(0, len(data) - 4))
            data[at : at + 4] = bytes(b ^ 0xFF for b in data[at : at + 4])
        damaged.write_bytes(bytes(data))
        try:
            loaded = load_checkpoint(damaged)
        except CheckpointError as exc:
            assert str(exc).startswith(f"{damaged}: ") and "\n" not in str(exc)
            refused += 1
        else:
            assert_state_equal(loaded, state(1))
    assert refused >= 110
