"""Errors the planner raises; each names what was wrong with the request."""


class PlannerError(Exception):
    """Base class of every planner error."""


class UnknownObjectError(PlannerError, KeyError):
    """An object id the planner has no graph or cloud for."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown object"


class GraphStoreError(PlannerError):
    """A stored graph could not be read or written."""


class CloudError(PlannerError, ValueError):
    """An object cloud that is empty, not finite, badly shaped or unreadable."""


class GraspError(PlannerError, ValueError):
    """A grasp that is malformed, off the object, too wide or with a non-unit quaternion."""


class ParameterError(PlannerError, ValueError):
    """An unknown planner parameter or a value outside its range."""


class NoPlanError(PlannerError):
    """No sequence of motions was found between the two grasps."""
