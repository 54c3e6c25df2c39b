"""Errors the executor raises; each names what was wrong."""


class ExecutorError(Exception):
    """Base class of every executor error."""


class BagError(ExecutorError):
    """A bag that is missing, truncated, corrupt or cannot be written."""
