"""Errors the planner raises; each names what was wrong with the request."""


class PlannerError(Exception):
    """Base class of every planner error."""


class UnknownObjectError(PlannerError, KeyError):
    """An object id the planner has no graph or cloud for."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown object"


class GraphStoreError(PlannerError):
    """A stored graph could not be read or written."""
