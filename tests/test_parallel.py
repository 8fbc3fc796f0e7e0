"""kernels.parallel: the shared counter that hands out work units at run time."""

import numba
import numpy as np
import pytest

from mlspipe.kernels.parallel import fetch_add


@numba.njit(parallel=True)
def _claim_all(n_units, n_threads, taken, by):
    """Every thread claims units until none is left; taken[u] counts the claims of unit u."""
    counter = np.zeros(1, np.int64)
    for t in numba.prange(n_threads):
        while True:
            u = fetch_add(counter, 0, 1)
            if u >= n_units:
                break
            taken[u] += 1
            by[u] = t
    return counter  # not counter[0]: see kernels.parallel on reading the counter after the loop


@pytest.mark.parametrize("n_units", [0, 1, 7, 1000])
def test_each_unit_is_claimed_once(n_units):
    n_threads = numba.get_num_threads()
    for _ in range(20):
        taken = np.zeros(n_units, np.int64)
        by = np.full(n_units, -1, np.int64)
        final = _claim_all(n_units, n_threads, taken, by)
        assert (taken == 1).all()
        assert ((by >= 0) & (by < n_threads)).all()
        # each thread's last claim found nothing left: the counter passed n_units once per thread
        assert final[0] == n_units + n_threads


@numba.njit
def _fetch_add_serial(a, i, v):
    return fetch_add(a, i, v)


def test_fetch_add_returns_the_old_value():
    a = np.array([5, 10], np.int64)
    assert _fetch_add_serial(a, 1, 3) == 10
    assert _fetch_add_serial(a, 1, -4) == 13
    assert a.tolist() == [5, 9]
