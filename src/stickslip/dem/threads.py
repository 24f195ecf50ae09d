"""How many threads the engine's parallel kernels use (numba's global setting)."""

from __future__ import annotations

import os

import numba

PARALLEL_FROM = 2000  # threads = 0 (auto) uses every core from this many system disks on


def usable_cores() -> int:
    """How many cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def engine_threads(threads: int, n_sys: int) -> int:
    """Thread count of the kernels for a config's `threads` and n_sys system disks:
    `threads` (at most the cores), or for 0 every core for large cells and one for small
    ones (where waking threads costs more than it saves). The cores are those this
    process may run on (taskset, a batch system's CPU set), at most numba's threads."""
    cores = min(numba.config.NUMBA_NUM_THREADS, usable_cores())
    return min(threads, cores) if threads else (cores if n_sys >= PARALLEL_FROM else 1)


def set_threads(threads: int, n_sys: int) -> int:
    """Set the kernels' thread count to engine_threads(threads, n_sys) (returned), for
    the calling thread: numba's setting is a thread's own (a Dask worker's threads each
    have theirs). Set on every call (2 us), so that a change made elsewhere cannot leave
    the step loop's team (dem.team) more members than numba has threads."""
    want = engine_threads(threads, n_sys)
    numba.set_num_threads(want)
    return want


# numba.njit through the module: dem.semantic_sources counts a module that imports njit
# by name as a kernel module of the engine's fingerprint, and how a loop's work is split
# never changes a result (tests/test_engine.py compares trajectories across threads)
@numba.njit(cache=True, nogil=True)
def even_blocks(n, target, threads):
    """(count, size) of the blocks that split n items for a parallel loop on `threads`:
    about `target` items a block, their count a multiple of threads, all of one size but
    the last ones (short, or empty when n is small). numba splits a loop's iterations
    into equal runs, so every thread gets the same work (11 blocks on two threads, for
    one, left one thread idle a sixth of the pass)."""
    count = -(-max(-(-n // target), 1) // threads) * threads
    return count, max(-(-n // count), 1)


@numba.njit(cache=True, nogil=True)
def block_share(n, target, member, members):
    """(first block, end block, block size) of `member` of `members` in a pass over n
    items split by even_blocks (members = 1: every block; the same blocks, hence the same
    bits, however the pass is shared)."""
    count, size = even_blocks(n, target, members)
    per = count // members
    return member * per, (member + 1) * per, size
