"""Boolean connectives for the TDO encoding, built through Z3's C API.

The z3 Python wrappers coerce and sort-check every argument; building the
model through the C API directly is several times faster for these large
clause sets. Every argument here is already a Boolean expression.
"""

from __future__ import annotations

from collections.abc import Sequence

import z3

__all__ = ["CTX", "and_", "implies", "never", "not_", "or_"]

CTX = z3.main_ctx()


def _arr(args: Sequence[z3.BoolRef]) -> object:
    arr = (z3.Ast * len(args))()
    for i, a in enumerate(args):
        arr[i] = a.as_ast()
    return arr


def or_(*args: z3.BoolRef | Sequence[z3.BoolRef]) -> z3.BoolRef:
    flat = _flatten(args)
    if not flat:
        return z3.BoolVal(False)
    return z3.BoolRef(z3.Z3_mk_or(CTX.ref(), len(flat), _arr(flat)), CTX)


def and_(*args: z3.BoolRef | Sequence[z3.BoolRef]) -> z3.BoolRef:
    flat = _flatten(args)
    if not flat:
        return z3.BoolVal(True)
    return z3.BoolRef(z3.Z3_mk_and(CTX.ref(), len(flat), _arr(flat)), CTX)


def implies(a: z3.BoolRef, b: z3.BoolRef) -> z3.BoolRef:
    return z3.BoolRef(z3.Z3_mk_implies(CTX.ref(), a.as_ast(), b.as_ast()), CTX)


def not_(a: z3.BoolRef) -> z3.BoolRef:
    return z3.BoolRef(z3.Z3_mk_not(CTX.ref(), a.as_ast()), CTX)


def never() -> bool:
    """The stop signal of a search nobody stops."""
    return False


def _flatten(args: tuple[z3.BoolRef | Sequence[z3.BoolRef], ...]) -> list[z3.BoolRef]:
    if len(args) == 1 and isinstance(args[0], (list, tuple)):
        return list(args[0])
    return list(args)
