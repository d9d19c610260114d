"""SIMD lanes: one float64 of each of ``LANES`` systems in one machine vector.

The kernel's equations (``slung_env.physics.kernel``) are written once, over numbers read with
``ld`` / ``ld2`` and written with ``st`` / ``st2``. Compiled over a packed row (1-D state,
2-D inputs) those numbers are plain float64 and the code is the scalar per-system kernel.
Compiled over a *block* (the same arrays with one more, last, axis of ``LANES`` systems:
state (D, LANES), inputs (n, 4, LANES)) every number is a ``Lane``: an LLVM
``<LANES x double>`` vector, and every ``+ - * /`` of the equations is one SIMD
instruction over the block's systems. One source, two instantiations, chosen by numba's
types.

A ``Lane`` supports ``+ - * /`` and unary ``-`` with Lanes and plain numbers (a number is
broadcast to every lane), ``vsqrt``, ``zero_like``, ``pick`` (select by a 0/1 flag),
``vmax`` and ``where_positive`` (the cable model's one-sided tension).
The instructions carry LLVM's ``contract`` flag only (fused multiply-add, the kernel's
``fastmath={"contract"}``), so each lane computes exactly what the scalar code computes.
"""

from __future__ import annotations

import operator

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, models, overload, register_model

from .jit import LINKED

#: Systems per block: 8 float64 = one 512-bit vector (AVX-512), two 256-bit ones (AVX2).
LANES = 8
_FLAGS = ("contract",)
_VEC = ir.VectorType(ir.DoubleType(), LANES)
_I32 = ir.IntType(32)


class LaneType(types.Type):
    """numba type of ``LANES`` float64, one per system of a block."""

    def __init__(self):
        super().__init__(name=f"Lane{LANES}xf64")


lane = LaneType()


@register_model(LaneType)
class _LaneModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, _VEC)


def _number(t) -> bool:
    return isinstance(t, (types.Float, types.Integer))


def _splat_value(context, builder, value, ty):
    v = context.cast(builder, value, ty, types.float64)
    vec = ir.Constant(_VEC, ir.Undefined)
    vec = builder.insert_element(vec, v, ir.Constant(_I32, 0))
    return builder.shuffle_vector(vec, vec, ir.Constant(ir.VectorType(_I32, LANES), [0] * LANES))


@intrinsic
def splat(typingctx, x):
    """A Lane with ``x`` in every lane."""
    if not _number(x):
        return None

    def codegen(context, builder, sig, args):
        return _splat_value(context, builder, args[0], sig.args[0])
    return lane(x), codegen


def _binop(opname):
    @intrinsic
    def op(typingctx, a, b):
        if not (isinstance(a, LaneType) and isinstance(b, LaneType)):
            return None

        def codegen(context, builder, sig, args):
            return getattr(builder, opname)(args[0], args[1], flags=_FLAGS)
        return lane(lane, lane), codegen
    return op


_ADD, _SUB, _MUL, _DIV = (_binop(o) for o in ("fadd", "fsub", "fmul", "fdiv"))


def _overload_binop(pyop, vop):
    @overload(pyop, jit_options=LINKED)
    def _ov(a, b):
        if isinstance(a, LaneType) and isinstance(b, LaneType):
            return lambda a, b: vop(a, b)
        if isinstance(a, LaneType) and _number(b):
            return lambda a, b: vop(a, splat(b))
        if _number(a) and isinstance(b, LaneType):
            return lambda a, b: vop(splat(a), b)
        return None


for _pyop, _vop in ((operator.add, _ADD), (operator.sub, _SUB), (operator.mul, _MUL),
                    (operator.truediv, _DIV)):
    _overload_binop(_pyop, _vop)


@intrinsic
def _neg(typingctx, a):
    if not isinstance(a, LaneType):
        return None

    def codegen(context, builder, sig, args):
        return builder.fneg(args[0], flags=_FLAGS)
    return lane(lane), codegen


@overload(operator.neg, jit_options=LINKED)
def _ov_neg(a):
    if isinstance(a, LaneType):
        return lambda a: _neg(a)
    return None


@intrinsic
def _vsqrt(typingctx, a):
    def codegen(context, builder, sig, args):
        name = f"llvm.sqrt.v{LANES}f64"
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_VEC, [_VEC]), name)
        return builder.call(fn, [args[0]])
    return lane(lane), codegen


def vsqrt(x):
    """Square root (IEEE, correctly rounded) of a number or of each lane."""
    return x ** 0.5


@overload(vsqrt, jit_options=LINKED)
def _ov_vsqrt(x):
    if isinstance(x, LaneType):
        return lambda x: _vsqrt(x)
    import numpy as np
    return lambda x: np.sqrt(x)


def zero_like(x):
    """0.0 of the kind of ``x`` (a number or a Lane)."""
    return 0.0


@overload(zero_like, jit_options=LINKED)
def _ov_zero_like(x):
    if isinstance(x, LaneType):
        return lambda x: splat(0.0)
    return lambda x: 0.0


@intrinsic
def _select(typingctx, flag, x, y):
    def codegen(context, builder, sig, args):
        nonzero = builder.fcmp_unordered("!=", args[0], ir.Constant(_VEC, [0.0] * LANES))
        return builder.select(nonzero, args[1], args[2])
    return lane(lane, lane, lane), codegen


def pick(flag, x, y):
    """``x`` where ``flag`` != 0, else ``y`` (lane by lane for a Lane flag; x, y numbers
    or Lanes of the flag's kind)."""
    return x if flag != 0.0 else y


@overload(pick, jit_options=LINKED)
def _ov_pick(flag, x, y):
    if isinstance(flag, LaneType):
        return lambda flag, x, y: _select(flag, x, y)
    return lambda flag, x, y: x if flag != 0.0 else y


@intrinsic
def _vmax(typingctx, a, b):
    def codegen(context, builder, sig, args):
        less = builder.fcmp_ordered("<", args[0], args[1])        # NaN in a: a
        return builder.select(less, args[1], args[0])
    return lane(lane, lane), codegen


def vmax(a, b):
    """``b`` where ``a < b``, else ``a`` (lane by lane; a NaN in ``a`` stays)."""
    return b if a < b else a


@overload(vmax, jit_options=LINKED)
def _ov_vmax(a, b):
    if isinstance(a, LaneType) and isinstance(b, LaneType):
        return lambda a, b: _vmax(a, b)
    if isinstance(a, LaneType):
        return lambda a, b: _vmax(a, splat(b))
    return lambda a, b: b if a < b else a


@intrinsic
def _where_positive(typingctx, a, x):
    def codegen(context, builder, sig, args):
        off = builder.fcmp_ordered("<=", args[0], ir.Constant(_VEC, [0.0] * LANES))
        return builder.select(off, ir.Constant(_VEC, [0.0] * LANES), args[1])
    return lane(lane, lane), codegen


def where_positive(a, x):
    """``x`` where ``a > 0``, else 0.0 (lane by lane; a NaN in ``a`` keeps ``x``, so a
    non-finite state stays visible)."""
    return 0.0 if a <= 0.0 else x


@overload(where_positive, jit_options=LINKED)
def _ov_where_positive(a, x):
    if isinstance(a, LaneType):
        return lambda a, x: _where_positive(a, x)
    return lambda a, x: 0.0 if a <= 0.0 else x


# ----------------------------------------------------------------------------- array access
def _lane_pointer(context, builder, aryty, ary, inds):
    a = context.make_array(aryty)(context, builder, ary)
    inds = [*inds, context.get_constant(types.intp, 0)]
    ptr = cgutils.get_item_pointer2(context, builder, data=a.data,
                                    shape=cgutils.unpack_tuple(builder, a.shape),
                                    strides=cgutils.unpack_tuple(builder, a.strides),
                                    layout=aryty.layout, inds=inds, wraparound=False)
    return builder.bitcast(ptr, _VEC.as_pointer())


def _block(a, nidx) -> bool:
    return isinstance(a, types.Array) and a.ndim == nidx + 1 and a.layout == "C"


@intrinsic
def _vload(typingctx, a, i, k):
    """Lanes ``a[i, :]`` (k None) or ``a[i, k, :]`` (a C-contiguous block)."""
    nidx = 1 if isinstance(k, types.NoneType) else 2
    if not _block(a, nidx):
        return None

    def codegen(context, builder, sig, args):
        inds = [context.cast(builder, args[j], sig.args[j], types.intp) for j in range(1, nidx + 1)]
        return builder.load(_lane_pointer(context, builder, sig.args[0], args[0], inds), align=8)
    return lane(a, i, k), codegen


@intrinsic
def _vstore(typingctx, a, i, k, x):
    nidx = 1 if isinstance(k, types.NoneType) else 2
    if not (_block(a, nidx) and isinstance(x, LaneType)):
        return None

    def codegen(context, builder, sig, args):
        inds = [context.cast(builder, args[j], sig.args[j], types.intp) for j in range(1, nidx + 1)]
        builder.store(args[3], _lane_pointer(context, builder, sig.args[0], args[0], inds), align=8)
        return context.get_dummy_value()
    return types.none(a, i, k, x), codegen


def ld(a, i):
    """``a[i]`` of a row (a number) or of a block (the Lane ``a[i, :]``)."""
    return a[i]


def st(a, i, x):
    """``a[i] = x`` on a row or a block."""
    a[i] = x


def ld2(a, i, k):
    """``a[i, k]`` of a row's 2-D array (a number) or of a block (the Lane ``a[i, k, :]``)."""
    return a[i, k]


def st2(a, i, k, x):
    """``a[i, k] = x`` on a row's 2-D array or a block."""
    a[i, k] = x


@overload(ld, jit_options=LINKED)
def _ov_ld(a, i):
    if isinstance(a, types.Array) and a.ndim == 2:
        return lambda a, i: _vload(a, i, None)
    return lambda a, i: a[i]


@overload(st, jit_options=LINKED)
def _ov_st(a, i, x):
    if isinstance(a, types.Array) and a.ndim == 2:
        return lambda a, i, x: _vstore(a, i, None, x)

    def impl(a, i, x):
        a[i] = x
    return impl


@overload(ld2, jit_options=LINKED)
def _ov_ld2(a, i, k):
    if isinstance(a, types.Array) and a.ndim == 3:
        return lambda a, i, k: _vload(a, i, k)
    return lambda a, i, k: a[i, k]


@overload(st2, jit_options=LINKED)
def _ov_st2(a, i, k, x):
    if isinstance(a, types.Array) and a.ndim == 3:
        return lambda a, i, k, x: _vstore(a, i, k, x)

    def impl(a, i, k, x):
        a[i, k] = x
    return impl


# ----------------------------------------------------------------------------- transposition
# A block's systems are rows of the batch: moving LANES rows into a (D, LANES) block and back
# is a transposition, done here 4 x 4 doubles at a time (four 256-bit loads, eight shuffles,
# four stores) instead of one scalar load and store per number. Only data moves: the bits
# are the rows' own.
_V4 = ir.VectorType(ir.DoubleType(), 4)
assert LANES % 4 == 0, "the transposition moves 4 lanes at a time"


def _transpose4(builder, r):
    """The 4 columns of the 4 x 4 doubles whose rows are the <4 x double> ``r``."""
    m = lambda *ix: ir.Constant(ir.VectorType(_I32, 4), list(ix))   # noqa: E731
    t0 = builder.shuffle_vector(r[0], r[1], m(0, 4, 2, 6))
    t1 = builder.shuffle_vector(r[0], r[1], m(1, 5, 3, 7))
    t2 = builder.shuffle_vector(r[2], r[3], m(0, 4, 2, 6))
    t3 = builder.shuffle_vector(r[2], r[3], m(1, 5, 3, 7))
    lo, hi = m(0, 1, 4, 5), m(2, 3, 6, 7)
    return (builder.shuffle_vector(t0, t2, lo), builder.shuffle_vector(t1, t3, lo),
            builder.shuffle_vector(t0, t2, hi), builder.shuffle_vector(t1, t3, hi))


def _c2d(a) -> bool:
    return (isinstance(a, types.Array) and a.ndim == 2 and a.layout == "C"
            and a.dtype == types.float64)


def transposable(S, sb) -> bool:
    """Whether ``rows_to_block`` / ``block_to_rows`` take arrays of these numba types."""
    return _c2d(S) and _c2d(sb)


def _transposer(to_block):
    @intrinsic
    def move(typingctx, S, b0, sb):
        if not (transposable(S, sb) and isinstance(b0, types.Integer)):
            return None

        def codegen(context, builder, sig, args):
            intp = context.get_value_type(types.intp)
            S_ = context.make_array(sig.args[0])(context, builder, args[0])
            sb_ = context.make_array(sig.args[2])(context, builder, args[2])
            b0 = context.cast(builder, args[1], sig.args[1], types.intp)
            D = cgutils.unpack_tuple(builder, S_.shape)[1]
            c = lambda v: ir.Constant(intp, v)                      # noqa: E731
            D4 = builder.sub(D, builder.srem(D, c(4)))

            def row_ptr(ln, j):                  # &S[b0 + ln, j]
                row = builder.mul(builder.add(b0, c(ln)), D)
                return builder.gep(S_.data, [builder.add(row, j)])

            def lane_ptr(j, ln):                 # &sb[j, ln]
                return builder.gep(sb_.data, [builder.add(builder.mul(j, c(LANES)), c(ln))])

            with cgutils.for_range_slice(builder, c(0), D4, c(4), intp=intp) as (j, _):
                for g in range(0, LANES, 4):
                    if to_block:
                        src = [row_ptr(g + k, j) for k in range(4)]
                        dst = [lane_ptr(builder.add(j, c(k)), g) for k in range(4)]
                    else:
                        src = [lane_ptr(builder.add(j, c(k)), g) for k in range(4)]
                        dst = [row_ptr(g + k, j) for k in range(4)]
                    rows = [builder.load(builder.bitcast(p, _V4.as_pointer()), align=8)
                            for p in src]
                    for col, p in zip(_transpose4(builder, rows), dst):
                        builder.store(col, builder.bitcast(p, _V4.as_pointer()), align=8)
            with cgutils.for_range_slice(builder, D4, D, c(1), intp=intp) as (j, _):
                for ln in range(LANES):
                    if to_block:
                        builder.store(builder.load(row_ptr(ln, j)), lane_ptr(j, ln))
                    else:
                        builder.store(builder.load(lane_ptr(j, ln)), row_ptr(ln, j))
            return context.get_dummy_value()
        return types.none(S, b0, sb), codegen
    return move


#: ``rows_to_block(S, b0, sb)``: ``sb[j, ln] = S[b0 + ln, j]`` for a full block of LANES rows
#: (S (B, D) and sb (D, LANES) C-contiguous float64; the caller keeps b0 + LANES <= B).
#: ``block_to_rows(S, b0, sb)``: the way back, ``S[b0 + ln, j] = sb[j, ln]``.
rows_to_block = _transposer(True)
block_to_rows = _transposer(False)
