"""A tiny plug-in registry: name -> callable, filled by a decorator."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


class Registry(dict):
    """A ``dict`` of named plug-ins with a ``register(name)`` decorator and a helpful lookup.

    Example::

        FUSION_MODES = Registry("fusion mode")

        @FUSION_MODES.register("naive")
        def naive(...): ...
    """

    def __init__(self, kind: str) -> None:
        super().__init__()
        self.kind = kind

    def register(self, name: str) -> Callable[[T], T]:
        def deco(obj: T) -> T:
            if name in self:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            self[name] = obj
            return obj

        return deco

    def get_named(self, name: str):
        """The plug-in called ``name``; KeyError listing the known names otherwise."""
        try:
            return self[name]
        except KeyError:
            known = ", ".join(sorted(self))
            raise KeyError(f"unknown {self.kind} {name!r}; known: {known}") from None
