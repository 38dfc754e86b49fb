"""Bases for objects that own a connection, socket or file: ``with obj:`` closes it."""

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


class StoppingDevice(Closing):
    """A device connection whose :meth:`close` stops the device first, then releases the
    connection even if the stop failed; once."""

    _closed = False

    @abc.abstractmethod
    def stop(self) -> None:
        """Bring the device to rest (by its own means)."""

    @abc.abstractmethod
    def _disconnect(self) -> None:
        """Release the connection."""

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.stop()
        finally:
            self._disconnect()
