"""A base for objects that own a connection, socket or file: ``with obj:`` closes it."""

from __future__ import annotations

import abc
from typing import Self


class Closing(abc.ABC):
    """``__enter__`` returns the object itself; ``__exit__`` calls :meth:`close`."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release what the object owns; safe to call more than once."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
