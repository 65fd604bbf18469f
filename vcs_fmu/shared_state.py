"""Copy-on-write holder of an engine state in a Drake context (abstract state).

Shared by the Drake systems whose state is an engine object (a Python sensor
state, a C core instance, an FMU instance): :class:`SharedState` lets Drake copy
the abstract-state value as often as it likes while the state itself is copied
only when two contexts would otherwise share it.
"""

from __future__ import annotations

import copy
import weakref
from typing import Any

__all__ = ["SharedState", "advanced_state"]


class SharedState:
    """Copy-on-write holder of an engine state in a Drake context.

    ``state`` is any object with a ``copy()`` method returning an independent
    object in the same state. Drake copies abstract state (``copy.deepcopy``)
    into a scratch state before each unrestricted update and back into the
    context after it. A copy of this holder shares the state, and the holders
    of one state are listed (``holders``, weak references: a holder Drake
    dropped is gone from the count at once). The update changes the state in
    place when its only other holder is the context being updated (which Drake
    overwrites with the result right after): the usual case, no copy. With any
    other holder (a cloned context, a state kept for a roll-back) it copies
    first, so no context ever sees another's changes.

    No code runs when a holder is freed (no ``__del__``): an interrupt
    (Ctrl-C) arriving then would be raised inside it and swallowed by Python.
    """

    __slots__ = ("state", "holders", "__weakref__")

    def __init__(self, state: Any, holders: list | None = None) -> None:
        self.state = state
        self.holders = holders if holders is not None else []
        self.holders.append(weakref.ref(self))

    def __deepcopy__(self, memo) -> SharedState:
        return SharedState(self.state, self.holders)

    def _live_holders(self) -> int:
        """Holders of this state still alive (the list is pruned)."""
        self.holders[:] = [r for r in self.holders if r() is not None]
        return len(self.holders)

    def mutable(self, replaced: SharedState | None = None) -> Any:
        """The state, private to this holder (and ``replaced``, the holder
        this one's result will overwrite) from now on."""
        owners = self._live_holders()
        shared_with_replaced = (replaced is not None and replaced.state is self.state
                                and owners == 2)
        if owners > 1 and not shared_with_replaced:
            self.holders[:] = [r for r in self.holders if r() is not self]
            self.state = self.state.copy()
            self.holders = [weakref.ref(self)]
        return self.state


def advanced_state(context, state, index) -> Any:
    """The engine state of abstract state ``index`` that an unrestricted update may advance.

    ``state`` is the update's scratch state, which Drake fills with a copy of the
    context's holder. Its holder is unshared from the context's (a fresh copy if Drake
    handed the context's own) and its state made private (:meth:`SharedState.mutable`,
    the context's holder being the one the result replaces)."""
    value = state.get_mutable_abstract_state(index)
    holder = value.get_mutable_value()
    held = context.get_abstract_state(index).get_value()
    if holder is held:
        holder = copy.deepcopy(holder)      # never change the context's own
        value.set_value(holder)
    return holder.mutable(replaced=held)
