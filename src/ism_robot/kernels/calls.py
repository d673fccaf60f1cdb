"""Compiled functions passed by address: where their code is, and a call through it.

The drivers take the reaching laws (:mod:`.pieces`) and a robot's generated dynamics
(:mod:`.dynamics`) as addresses of compiled code rather than as numba first-class functions, so
one compiled driver serves every law and every robot, and a call from Python converts no
function object. Both go through the two helpers here.
"""

from __future__ import annotations


def address_of(dispatcher, signature) -> int:
    """The address of ``dispatcher``'s code compiled for ``signature`` (it must be compiled:
    with an explicit signature, or by ``dispatcher.compile(signature)``)."""
    result = dispatcher.overloads[signature.args]
    return int(result.library.get_pointer_to_function(result.fndesc.llvm_func_name))


def call_at(context, builder, address, restype, argtypes, args):
    """Inside an intrinsic's codegen: call the function of numba type ``restype(*argtypes)`` at
    the integer ``address`` with the lowered ``args``, in numba's own calling convention (as numba
    calls a first-class function). Returns ``(status, value)``."""
    pointer_type = context.call_conv.get_function_type(restype, argtypes).as_pointer()
    pointer = builder.inttoptr(address, pointer_type)
    return context.call_conv.call_function(builder, pointer, restype, argtypes, args)
