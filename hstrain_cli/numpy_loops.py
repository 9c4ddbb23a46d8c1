"""numpy's own float64 loops of ``exp``, ``power``, ``expm1``, ``log`` and ``sin``, callable from
numba kernels.

numpy computes ``exp`` and ``**`` of float64 arrays with its own vectorised code (AVX-512 on
this machine), whose last bit differs from the C library's ``exp`` and ``pow`` that numba calls
for about one value in twenty. A closed loop with switching control turns one such bit into a
different run, so a kernel that must give numpy's results bit for bit calls numpy's own inner
loop. A ufunc keeps its loops in its C structure (``PyUFuncObject`` of numpy's C API:
``functions``, ``data``, ``ntypes``, ``types``); ``inner_loop`` reads the pointer of one type
signature from it, and checks that calling it reproduces the ufunc on a probe of values.

A loop travels into a kernel as its address, an integer argument (in ``LOOPS``), and is called
through ``call_loop``; never as a global: a cached kernel must not hold the address numpy had in
the process that compiled it (docs/performance.md), and an integer crosses into a kernel about
ten times faster than a ctypes function object.
"""

from __future__ import annotations

import ctypes

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = [
    "EXP",
    "EXPM1",
    "LOG",
    "LOOPS",
    "POWER",
    "SIN",
    "apply_loop",
    "apply_loop2",
    "inner_loop",
    "loop_one",
]


@intrinsic
def call_loop(typingctx, address, data, n, pointers, steps):
    """Call the ufunc inner loop at ``address`` over n elements: void loop(char **args,
    npy_intp *dimensions, npy_intp *steps, void *data), with the operands' addresses
    ``pointers`` and their strides ``steps`` (tuples of integers, inputs then output) laid
    out on the stack."""
    signature = types.void(address, data, n, pointers, steps)

    def codegen(context, builder, sig, llargs):
        byte_pointer = ir.IntType(8).as_pointer()
        intp = context.get_value_type(types.intp)
        count = len(sig.args[3])
        args = cgutils.alloca_once(builder, byte_pointer, size=count)
        strides = cgutils.alloca_once(builder, intp, size=count)
        dims = cgutils.alloca_once(builder, intp)
        builder.store(builder.sext(llargs[2], intp) if llargs[2].type != intp else llargs[2], dims)
        for a in range(count):
            pointer = builder.extract_value(llargs[3], a)
            builder.store(
                builder.inttoptr(pointer, byte_pointer), builder.gep(args, [ir.Constant(intp, a)])
            )
            builder.store(
                builder.extract_value(llargs[4], a), builder.gep(strides, [ir.Constant(intp, a)])
            )
        loop_type = ir.FunctionType(
            ir.VoidType(),
            [byte_pointer.as_pointer(), intp.as_pointer(), intp.as_pointer(), byte_pointer],
        )
        loop = builder.inttoptr(llargs[0], loop_type.as_pointer())
        builder.call(loop, [args, dims, strides, builder.inttoptr(llargs[1], byte_pointer)])
        return context.get_dummy_value()

    return signature, codegen


@intrinsic
def call_loop_one(typingctx, address, data, x):
    """f(x) for one float64 x with the ufunc inner loop at ``address`` (n = 1, the operands on
    the stack)."""
    signature = types.float64(address, data, x)

    def codegen(context, builder, sig, llargs):
        byte_pointer = ir.IntType(8).as_pointer()
        intp = context.get_value_type(types.intp)
        double = ir.DoubleType()
        values = cgutils.alloca_once(builder, double, size=2)
        builder.store(llargs[2], values)
        output = builder.gep(values, [ir.Constant(intp, 1)])
        args = cgutils.alloca_once(builder, byte_pointer, size=2)
        builder.store(builder.bitcast(values, byte_pointer), args)
        builder.store(
            builder.bitcast(output, byte_pointer), builder.gep(args, [ir.Constant(intp, 1)])
        )
        dims = cgutils.alloca_once_value(builder, ir.Constant(intp, 1))
        strides = cgutils.alloca_once(builder, intp, size=2)
        for a in range(2):
            builder.store(ir.Constant(intp, 8), builder.gep(strides, [ir.Constant(intp, a)]))
        loop_type = ir.FunctionType(
            ir.VoidType(),
            [byte_pointer.as_pointer(), intp.as_pointer(), intp.as_pointer(), byte_pointer],
        )
        loop = builder.inttoptr(llargs[0], loop_type.as_pointer())
        builder.call(loop, [args, dims, strides, builder.inttoptr(llargs[1], byte_pointer)])
        return builder.load(output)

    return signature, codegen


class UFuncHead(ctypes.Structure):
    """The leading fields of numpy's ``PyUFuncObject`` (numpy/ufuncobject.h)."""

    _fields_ = [
        ("ob_refcnt", ctypes.c_ssize_t),
        ("ob_type", ctypes.c_void_p),
        ("nin", ctypes.c_int),
        ("nout", ctypes.c_int),
        ("nargs", ctypes.c_int),
        ("identity", ctypes.c_int),
        ("functions", ctypes.POINTER(ctypes.c_void_p)),
        ("data", ctypes.POINTER(ctypes.c_void_p)),
        ("ntypes", ctypes.c_int),
        ("reserved1", ctypes.c_int),
        ("name", ctypes.c_char_p),
        ("types", ctypes.POINTER(ctypes.c_char)),
    ]


def inner_loop(ufunc: np.ufunc, types: str):
    """numpy's inner loop of ``ufunc`` for the type signature ``types`` (one character per
    argument, inputs then outputs, e.g. ``"dd"`` for float64 -> float64): the addresses of the
    loop and of its data.

    Raises RuntimeError if the ufunc's structure is not as numpy's C API describes it.
    """
    head = UFuncHead.from_address(id(ufunc))
    expected = (ufunc.nin, ufunc.nout, ufunc.ntypes, ufunc.__name__.encode())
    if (head.nin, head.nout, head.ntypes, head.name) != expected:
        raise RuntimeError(f"numpy {np.__version__}: np.{ufunc.__name__} has an unknown layout")
    want = [np.dtype(c).num for c in types]
    nargs = ufunc.nin + ufunc.nout
    for i in range(head.ntypes):
        codes = [head.types[i * nargs + a][0] for a in range(nargs)]
        if codes == want:
            return head.functions[i], (head.data[i] or 0) if head.data else 0
    raise RuntimeError(f"numpy {np.__version__}: np.{ufunc.__name__} has no {types} loop")


EXP, POWER, EXPM1, LOG, SIN = range(0, 10, 2)
"""Where each function's loop address sits in ``LOOPS`` (its data follows it)."""


@njit(cache=True, _nrt=False, inline="always")
def loop_one(loops, which, x):
    """f(x) of one float64 with numpy's loop of f = ``which`` (EXP, LOG, ...) of ``loops``."""
    return call_loop_one(loops[which], loops[which + 1], x)


@njit(cache=True, _nrt=False)
def apply_loop(loops, which, x, out):
    """out[i] = f(x[i]) with numpy's loop of the unary f = ``which`` of ``loops``, for 1-D
    arrays (any stride) or C-contiguous ones of any shape; x must hold out.size values (not
    checked: the callers pass arrays they have just made)."""
    x_step = x.strides[-1] if x.ndim == 1 else x.itemsize
    out_step = out.strides[-1] if out.ndim == 1 else out.itemsize
    pointers, steps = (x.ctypes.data, out.ctypes.data), (x_step, out_step)
    call_loop(loops[which], loops[which + 1], out.size, pointers, steps)


@njit(cache=True, _nrt=False)
def apply_loop2(loops, which, a, b, out):
    """out[i] = f(a[i], b[i]) with numpy's loop of the binary f = ``which``, for 1-D arrays of
    out.size values (any stride; not checked)."""
    pointers = (a.ctypes.data, b.ctypes.data, out.ctypes.data)
    steps = (a.strides[0], b.strides[0], out.strides[0])
    call_loop(loops[which], loops[which + 1], out.size, pointers, steps)


def probe_values() -> np.ndarray:
    """Values a loop is checked on: both signs, tiny to overflowing, zeros, inf and NaN."""
    rng = np.random.default_rng(0)
    wide = np.concatenate([rng.uniform(-50, 50, 997), rng.uniform(-745, 710, 997)])
    return np.concatenate([wide, [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-300, -1e-300]])


UNARY = ((EXP, np.exp), (EXPM1, np.expm1), (LOG, np.log), (SIN, np.sin))
"""The unary loops of LOOPS and their ufuncs."""


def checked_loops() -> tuple[int, ...]:
    """LOOPS: the loop and data addresses of exp, power, expm1, log and sin, each loop checked
    against its ufunc on arrays and on one value at a time."""
    found = {EXP: inner_loop(np.exp, "dd"), POWER: inner_loop(np.power, "ddd")}
    found |= {which: inner_loop(ufunc, "dd") for which, ufunc in UNARY}
    loops = tuple(address for which in sorted(found) for address in found[which])
    x = probe_values()
    base = np.abs(x[::-1]) / 7.0
    with np.errstate(all="ignore"):
        for which, ufunc in UNARY:
            operand = base if ufunc is np.log else x
            out = np.empty_like(x)
            apply_loop(loops, which, operand, out)
            one = np.array([loop_one(loops, which, value) for value in operand[::97]])
            expected = ufunc(operand)
            if not (same(out, expected) and same(one, expected[::97])):
                raise RuntimeError(
                    f"numpy {np.__version__}: its {ufunc.__name__} loop cannot be called directly"
                )
        out = np.empty_like(x)
        apply_loop2(loops, POWER, base, x / 40.0, out)
        if not same(out, base ** (x / 40.0)):
            raise RuntimeError(f"numpy {np.__version__}: its power loop cannot be called directly")
    return loops


def same(ours: np.ndarray, theirs: np.ndarray) -> bool:
    """The same values, NaN where the other has NaN."""
    return np.array_equal(ours, theirs, equal_nan=True)


LOOPS = checked_loops()
"""The argument of every kernel that calls one of numpy's loops (``apply_loop``, ``loop_one``
with EXP, POWER, EXPM1, LOG or SIN)."""
