"""Looking at an HDF5 file before trusting it, in bounded time.

- `read_superblock` reads the superblock from the raw bytes: the signature, the
  end-of-file address HDF5 recorded, the status flags (a writer has the file open, or was
  killed), and, for superblock versions 2 and 3, verifies its checksum. A file cut short
  is found here, before HDF5 sees it.
- `open_file` opens the file with h5py, limiting how often HDF5 retries a metadata read
  whose checksum fails. A reader in SWMR mode retries such a read up to 100 times,
  sleeping 1, 2, 4, ... ns in between: on a damaged or cut-short file that is 2^100 ns,
  a hang. `READ_ATTEMPTS` tries take at most 2^24 ns (17 ms) for one damaged object,
  and still let a reader ride over a live writer's half-written metadata.
- `header_reads_finish` reads every attribute and string dataset of a file in a
  subprocess, with a time limit. The one part of a file HDF5 does not checksum is its
  global heap (variable-length strings), and a damaged one can loop HDF5 forever.
"""

from __future__ import annotations

import ctypes
import os
import queue
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import h5py

SIGNATURE = b"\x89HDF\r\n\x1a\n"
WRITE_ACCESS = 0x01  # superblock status flag: a writer has the file open (or was killed)
READ_ATTEMPTS = 24
_MASK = 0xFFFFFFFF


class HDF5FileError(Exception):
    """The superblock says the file is not HDF5, or is damaged: the message says what."""


@dataclass(frozen=True)
class Superblock:
    """What the superblock records: version, end-of-file address, status flags; and the
    size the file has."""

    version: int
    eof: int
    flags: int
    size: int

    @property
    def cut_short(self) -> bool:
        return self.size < self.eof

    @property
    def open_for_writing(self) -> bool:
        return bool(self.flags & WRITE_ACCESS)


def read_superblock(path) -> Superblock:
    """The superblock of the HDF5 file at ``path`` (raises `HDF5FileError` with a reason)."""
    path = Path(path)
    size = os.stat(path).st_size
    with open(path, "rb") as fh:
        for base in _signature_offsets(size):
            fh.seek(base)
            if fh.read(8) == SIGNATURE:
                return _parse(fh.read(128), base, size)
    raise HDF5FileError("not an HDF5 file" if size else "empty file")


def _signature_offsets(size: int):
    """Where HDF5 looks for its signature: 0, 512, 1024, 2048, ..."""
    yield 0
    base = 512
    while base + 8 <= size:
        yield base
        base *= 2


def _parse(head: bytes, base: int, size: int) -> Superblock:
    """Parse the superblock whose signature ends at ``base + 8``; ``head`` follows it."""
    version = head[0] if head else 0
    if version > 3:
        raise HDF5FileError(f"unknown HDF5 superblock version {version}")
    # after the signature: version, ..., size of offsets O at `sizes`, then from `addresses`
    # the base, a second address, the end-of-file address, ...; versions 2 and 3 end with
    # a checksum of all before it
    sizes, addresses = (1, 4) if version >= 2 else (5, 16 + 4 * version)
    o = head[sizes] if len(head) > sizes else 8
    if o not in (2, 4, 8):
        raise HDF5FileError("damaged HDF5 superblock (size of addresses); nothing can be read")
    body = addresses + (4 if version >= 2 else 3) * o
    if len(head) < body + 4 * (version >= 2):
        raise HDF5FileError(
            f"cut short at {size:,} bytes, inside the HDF5 superblock; nothing can be read"
        )
    if version >= 2 and lookup3(SIGNATURE + head[:body]) != int.from_bytes(
        head[body : body + 4], "little"
    ):
        raise HDF5FileError("damaged HDF5 superblock (checksum mismatch); nothing can be read")
    eof = int.from_bytes(head[addresses + 2 * o : addresses + 3 * o], "little")
    return Superblock(version, base + eof, head[3] if version >= 2 else 0, size)


def lookup3(data: bytes, seed: int = 0) -> int:
    """Bob Jenkins's lookup3 ``hashlittle``: the checksum of HDF5's metadata."""
    a = b = c = (0xDEADBEEF + len(data) + seed) & _MASK
    tail = len(data) % 12 or (12 if data else 0)
    words = data[: len(data) - tail] + data[len(data) - tail :].ljust(12, b"\0")
    for k in range(0, len(words), 12):
        a = (a + int.from_bytes(words[k : k + 4], "little")) & _MASK
        b = (b + int.from_bytes(words[k + 4 : k + 8], "little")) & _MASK
        c = (c + int.from_bytes(words[k + 8 : k + 12], "little")) & _MASK
        if k + 12 < len(words):
            a, b, c = _mix(a, b, c)
    return _final(a, b, c) if data else c


def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & _MASK


def _mix(a: int, b: int, c: int) -> tuple[int, int, int]:
    v = [a, b, c]
    for k, shift in enumerate((4, 6, 8, 16, 19, 4)):
        x, y, z = k % 3, (k + 1) % 3, (k + 2) % 3
        v[x] = ((v[x] - v[z]) & _MASK) ^ _rot(v[z], shift)
        v[z] = (v[z] + v[y]) & _MASK
    return v[0], v[1], v[2]


def _final(a: int, b: int, c: int) -> int:
    c = ((c ^ b) - _rot(b, 14)) & _MASK
    a = ((a ^ c) - _rot(c, 11)) & _MASK
    b = ((b ^ a) - _rot(a, 25)) & _MASK
    c = ((c ^ b) - _rot(b, 16)) & _MASK
    a = ((a ^ c) - _rot(c, 4)) & _MASK
    b = ((b ^ a) - _rot(a, 14)) & _MASK
    return ((c ^ b) - _rot(b, 24)) & _MASK


def _read_attempts_setter():
    """HDF5's H5Pset_metadata_read_attempts (h5py does not wrap it), or None."""
    try:
        fn = ctypes.CDLL(h5py.h5p.__file__).H5Pset_metadata_read_attempts
    except (OSError, AttributeError):
        return None
    fn.argtypes, fn.restype = [ctypes.c_int64, ctypes.c_uint], ctypes.c_int
    return fn


_SET_READ_ATTEMPTS = _read_attempts_setter()


def bounded_retries() -> bool:
    """True if SWMR readers opened here give up on damaged metadata within milliseconds."""
    return _SET_READ_ATTEMPTS is not None


def open_file(path, *, swmr: bool, cache: dict | None = None) -> h5py.File:
    """h5py.File for reading, with at most `READ_ATTEMPTS` tries of a metadata read.

    Raises OSError (from HDF5) if it cannot be opened.
    """
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    mdc, slots, nbytes, w0 = fapl.get_cache()
    cache = cache or {}
    fapl.set_cache(mdc, cache.get("rdcc_nslots", slots), cache.get("rdcc_nbytes", nbytes), w0)
    if _SET_READ_ATTEMPTS is not None and _SET_READ_ATTEMPTS(fapl.id, READ_ATTEMPTS) < 0:
        raise OSError("cannot limit HDF5's metadata read attempts")
    flags = h5py.h5f.ACC_RDONLY | (h5py.h5f.ACC_SWMR_READ if swmr else 0)
    return h5py.File(h5py.h5f.open(os.fsencode(path), flags, fapl=fapl))


_PROBE = """
import importlib.util, sys
import h5py
spec = importlib.util.spec_from_file_location("h5check", sys.argv[1])
check = sys.modules["h5check"] = importlib.util.module_from_spec(spec)
spec.loader.exec_module(check)
print("ready", flush=True)

def read(name, obj):
    for key in obj.attrs:
        obj.attrs[key]
    if isinstance(obj, h5py.Dataset) and h5py.check_string_dtype(obj.dtype) and obj.size < 99:
        obj[()]

try:
    with check.open_file(sys.argv[2], swmr=sys.argv[3] == "1") as h5:
        read("/", h5)
        h5.visititems(read)
except Exception:
    pass  # the caller meets the same error at once
print("finished")
"""
_PROBED: set[tuple] = set()


def header_reads_finish(path, *, swmr: bool, timeout: float = 5.0) -> bool:
    """False if reading every attribute and string dataset of the file does not finish
    within ``timeout`` seconds (in a subprocess, timed from when it has imported h5py; a
    success is remembered while the file is unchanged). A read that fails quickly counts
    as finishing: the caller meets the same error at once. RuntimeError if the
    subprocess cannot run."""
    st = os.stat(path)
    key = (os.fspath(path), st.st_ino, st.st_size, st.st_mtime_ns, swmr)
    if key in _PROBED:
        return True
    argv = [sys.executable, "-c", _PROBE, __file__, os.fspath(path), str(int(swmr))]
    with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as child:
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=_read_lines, args=(child.stdout, lines), daemon=True).start()
        try:
            ready, finished = lines.get(timeout=120), _get(lines, timeout)
        finally:
            child.kill()
        if ready != "ready":
            raise RuntimeError(f"the HDF5 probe failed: {child.stderr.read().strip()[-300:]}")
    if finished != "finished":
        return False
    _PROBED.add(key)
    return True


def _read_lines(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line.strip())
    lines.put(None)


def _get(lines: queue.Queue, timeout: float):
    try:
        return lines.get(timeout=timeout)
    except queue.Empty:
        return None
