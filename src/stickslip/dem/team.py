"""A team of threads that stays in one parallel region for many steps (numba kernels).

numba opens a parallel region for every parallel loop, and a region costs about 3 us on
two threads: two a step are a tenth of a step of the paper cell. A team opens one region
a call of the step loop, one member a thread, and the members meet at a barrier between
the phases of a step instead.

    for t in prange(threads):          # one member a thread
        if rendezvous(sync, threads):  # every member runs at once, or none goes on
            ... phase ...; barrier(sync, threads); ... phase ...

The barrier spins on atomics (LLVM's seq_cst: what a member wrote before it is seen by
every member after it), then yields its core. A member that waits for the others without
end would hang the run, so the rendezvous gives up after a bounded wait, and then every
member does: the caller runs the loop on its own thread (numba may run the members one
after the other, as it does for a loop inside another parallel region).
"""

from __future__ import annotations

import sys

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

ARRIVED, COUNT, GENERATION = range(3)  # slots of the int64 sync array (3 long)
SYNC_SLOTS = 3
POISON = -(1 << 40)  # ARRIVED once a member gave up: nobody can reach the team's size
PATIENCE = 20_000_000  # spins of the rendezvous before it gives up (about 50 ms)
SPINS = 2_000  # spins at a barrier (a few us) before a waiting member yields its core
# the C library's call that hands the core to another runnable thread
YIELD = "SwitchToThread" if sys.platform == "win32" else "sched_yield"


def _slot_pointer(context, builder, sig, args):
    array_type = sig.args[0]
    array = context.make_array(array_type)(context, builder, args[0])
    return cgutils.get_item_pointer(context, builder, array_type, array, [args[1]])


@intrinsic
def atomic_add(typingctx, array, index, value):
    """array[index] += value atomically (seq_cst); returns the old value."""
    if array.dtype != types.int64:
        return None

    def codegen(context, builder, sig, args):
        ptr = _slot_pointer(context, builder, sig, args)
        return builder.atomic_rmw("add", ptr, args[2], "seq_cst")

    return types.int64(array, index, types.int64), codegen


@intrinsic
def atomic_load(typingctx, array, index):
    """array[index], read atomically (seq_cst)."""
    if array.dtype != types.int64:
        return None

    def codegen(context, builder, sig, args):
        ptr = _slot_pointer(context, builder, sig, args)
        return builder.load_atomic(ptr, "seq_cst", 8)

    return types.int64(array, index), codegen


@intrinsic
def compare_exchange(typingctx, array, index, expected, value):
    """array[index] = value if it holds `expected` (atomically, seq_cst); returns what
    it held."""
    if array.dtype != types.int64:
        return None

    def codegen(context, builder, sig, args):
        ptr = _slot_pointer(context, builder, sig, args)
        pair = builder.cmpxchg(ptr, args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(pair, 0)

    return types.int64(array, index, types.int64, types.int64), codegen


@intrinsic
def yield_core(typingctx):
    """Let another runnable thread have this core (sched_yield; returns at once if none
    is waiting): a member waiting at a barrier must not keep the others' threads, or the
    run's writer thread, off a core."""

    def codegen(context, builder, sig, args):
        call = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.IntType(32), []), YIELD
        )
        builder.call(call, [])
        return context.get_dummy_value()

    return types.none(), codegen


@njit(inline="always")
def rendezvous(sync, size):
    """True once all `size` members have arrived (they all get True); False for every
    member if one waited PATIENCE spins first (then it poisons ARRIVED: no member goes
    on, and those that come later see the poison)."""
    seen = atomic_add(sync, ARRIVED, 1) + 1
    spins = 0
    while seen != size:
        if seen < 0:
            return False
        spins += 1
        if spins > PATIENCE and compare_exchange(sync, ARRIVED, seen, POISON) == seen:
            return False
        seen = atomic_load(sync, ARRIVED)
    return True


@njit(inline="always")
def barrier(sync, size):
    """Wait until all `size` members have reached this barrier (a central, counting
    barrier: the last to come resets the count and opens the next generation)."""
    generation = atomic_load(sync, GENERATION)
    if atomic_add(sync, COUNT, 1) == size - 1:
        atomic_add(sync, COUNT, -size)
        atomic_add(sync, GENERATION, 1)
    else:
        spins = 0
        while atomic_load(sync, GENERATION) == generation:
            spins += 1
            if spins > SPINS:
                yield_core()
