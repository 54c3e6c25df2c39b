"""Errors perception raises; each names what was wrong with the input."""


class ShapeError(ValueError):
    """A shape family or parameter that does not exist or makes no sense (dmg_perception.shapes)."""


class PerceptionError(Exception):
    """Base class of every perception error."""


class CloudError(PerceptionError, ValueError):
    """A point cloud that is empty, not finite or of the wrong shape."""


class UnknownClassError(PerceptionError, KeyError):
    """An object class the shape prior was not trained for."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown object class"


class CameraError(PerceptionError, ValueError):
    """A depth image or camera model that is malformed or does not match the other."""


class WeightsError(PerceptionError):
    """Shape prior weights that are missing or do not fit the model."""


class CompletionCancelledError(PerceptionError):
    """A completion stopped before its end because its caller asked (a node shutting down)."""


__all__ = [
    "PerceptionError",
    "CloudError",
    "UnknownClassError",
    "CameraError",
    "WeightsError",
    "CompletionCancelledError",
    "ShapeError",
]
