"""The controllers' one exception, in a module of its own: every controllers module raises
it, and none needs another's module for it."""

__all__ = ["ControllerError"]


class ControllerError(ValueError):
    """A controller cannot be built or does not fit the interface; the message says why."""
