"""Work sharing for numba's parallel loops: units claimed at run time, not split up front.

numba splits a ``prange`` evenly among its threads before the loop starts, and its
OpenMP layer keeps that split even with ``numba.set_parallel_chunksize`` (measured:
eight units on two threads run as 0-3 on one and 4-7 on the other, whatever each unit
costs). A loop whose units cost unequal amounts, or that runs on cores of unequal
speed, then waits for its slowest half. Here each thread takes the next unclaimed unit
from a shared counter until none is left (``n_threads`` is ``numba.get_num_threads()``,
passed in: called inside a kernel it keeps numba from caching the kernel)::

    counter = np.zeros(1, np.int64)
    for _ in numba.prange(n_threads):
        while True:
            unit = fetch_add(counter, 0, 1)
            if unit >= n_units:
                break
            ...  # unit's work

Each unit is taken exactly once, by whichever thread is free first. Units must write
disjoint outputs, as any ``prange`` body must; what they compute does not depend on
which thread runs them.

numba's parfor passes see only assignments and item stores as writes, not this call: a
read such as ``counter[0]`` after the loop, in the same function, may be moved before
the loop (it returned 0). Return the array itself instead, or do not read it.
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["fetch_add"]


@intrinsic
def fetch_add(typingctx, arr, index, value):
    """Atomically add ``value`` to ``arr[index]`` and return its old value (int64 arrays).

    For use inside numba-compiled code only. The ordering is LLVM's ``monotonic``: the
    counter hands out distinct values, and publishes no other memory (the parallel loop's
    end does that).
    """
    if not (isinstance(arr, types.Array) and arr.dtype == types.int64 and isinstance(index, types.Integer)
            and isinstance(value, types.Integer)):
        return None
    sig = types.int64(arr, types.intp, types.int64)

    def codegen(context, builder, signature, args):
        ary_t = signature.args[0]
        ary = context.make_array(ary_t)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, ary_t, ary, [args[1]])
        return builder.atomic_rmw("add", ptr, args[2], "monotonic")

    return sig, codegen
