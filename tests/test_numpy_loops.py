"""numpy's own exp, power, expm1, log and sin loops called from numba give numpy's bytes
(numpy_loops).

The kernels rely on this for results bit for bit those of the NumPy references; the C library's
functions (what numba's ``math.exp`` calls) differ from numpy's vectorised ones in the last bit
on some CPUs, which these tests also show where it happens.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hstrain_cli.numpy_loops import (
    EXP,
    EXPM1,
    LOG,
    LOOPS,
    POWER,
    SIN,
    apply_loop,
    apply_loop2,
    inner_loop,
    loop_one,
)


def values(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-40.0, 10.0, n)
    x[: min(n, 6)] = [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-310][: min(n, 6)]
    return x


UNARY = ((EXP, np.exp), (EXPM1, np.expm1), (LOG, np.log), (SIN, np.sin))


@pytest.mark.parametrize("n", [1, 3, 7, 8, 9, 16, 17, 1000])
@pytest.mark.parametrize(("which", "ufunc"), UNARY, ids=["exp", "expm1", "log", "sin"])
def test_a_unary_loop_is_numpys_at_every_length_and_one_value_at_a_time(n, which, ufunc) -> None:
    # lengths around the 8-wide vector width: the tail of a loop is numpy's too
    x = values(n, n)
    if ufunc is np.log:
        x = np.abs(x)
    out = np.empty(n)
    with np.errstate(all="ignore"):
        apply_loop(LOOPS, which, x, out)
        expected = ufunc(x)
        one = np.array([loop_one(LOOPS, which, value) for value in x])
    assert out.tobytes() == expected.tobytes()
    assert np.array_equal(one, expected, equal_nan=True)


def test_a_strided_view_and_a_two_dimensional_array() -> None:
    x = values(400).reshape(20, 20)
    out = np.empty((20, 20))
    with np.errstate(all="ignore"):
        apply_loop(LOOPS, EXP, x, out)
        assert out.tobytes() == np.exp(x).tobytes()
        column, out_column = x[:, 3], np.empty(20)  # stride 160 bytes
        apply_loop(LOOPS, EXP, column, out_column)
        assert out_column.tobytes() == np.exp(column).tobytes()


@pytest.mark.parametrize("broadcast", [False, True])
def test_the_power_loop_is_numpys_also_for_a_broadcast_exponent(broadcast) -> None:
    rng = np.random.default_rng(4)
    base = np.abs(values(500, 4))
    exponent = rng.uniform(-2.0, 2.0, 500)
    if broadcast:  # one gain set for a whole batch: a stride-0 view, as per_loop_arrays makes
        exponent = np.broadcast_to(np.array(1.37), (500,))
    out = np.empty(500)
    with np.errstate(all="ignore"):
        apply_loop2(LOOPS, POWER, base, exponent, out)
        assert out.tobytes() == (base**exponent).tobytes()


def test_a_missing_type_signature_is_refused() -> None:
    with pytest.raises(RuntimeError, match="no dD loop"):
        inner_loop(np.exp, "dD")


def test_where_numpy_and_the_c_library_differ_the_loop_is_numpys() -> None:
    # on an AVX-512 machine a few percent of exp values differ from libm's in the last bit;
    # wherever they do, the loop gives numpy's (elsewhere the test is vacuous and says so)
    x = np.random.default_rng(8).uniform(-30.0, 5.0, 20000)
    libm = np.array([math.exp(v) for v in x])
    out = np.empty_like(x)
    apply_loop(LOOPS, EXP, x, out)
    differ = libm != np.exp(x)
    assert out.tobytes() == np.exp(x).tobytes()
    if not differ.any():
        pytest.skip("numpy's exp equals the C library's here (no AVX-512 code path)")
    assert (out[differ] != libm[differ]).all()
