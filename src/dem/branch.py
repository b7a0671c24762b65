"""A branch-weight hint for the compiled kernels.

:func:`likely` tells LLVM that a condition is almost always true (``llvm.expect``), so that
the code of the rare branch is laid out as cold. That matters where the rare branch calls a
function (``math.exp``, ``math.log``): a call clobbers the caller-saved registers, and without
the hint the register allocator keeps the hot loop's values on the stack all the way round
rather than saving them only on the rare path. The hint changes no result.
"""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic


@intrinsic
def likely(typingctx, cond):
    """``cond``, with the hint that it is almost always true (``llvm.expect.i1``)."""
    if not isinstance(cond, types.Boolean):
        return None

    def codegen(context, builder, signature, args):
        i1 = ir.IntType(1)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(i1, [i1, i1]), "llvm.expect.i1"
        )
        return builder.call(fn, [args[0], ir.Constant(i1, 1)])

    return types.boolean(cond), codegen
