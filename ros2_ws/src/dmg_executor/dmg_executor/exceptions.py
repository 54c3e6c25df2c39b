"""Errors the executor raises; each names what was wrong."""

import math


class ExecutorError(Exception):
    """Base class of every executor error."""


class BagError(ExecutorError):
    """A bag that is missing, truncated, corrupt or cannot be written."""


class NoIKSolution(ExecutorError):  # noqa: N818 (the name issue 12 gives it, like pink's NoSolutionFound)
    """Inverse kinematics did not bring a tcp to its target within tolerance.

    Attributes:
        side: the arm whose tcp missed its target ("right" or "left"; the worse one when both missed).
        position_error: distance of the tcp from its target [m].
        orientation_error: angle between the tcp's orientation and the target's [rad].
        waypoint: index of the waypoint in a path, None for a single target.
    """

    def __init__(
        self, side: str, position_error: float, orientation_error: float, waypoint: int | None = None
    ) -> None:
        self.side = side
        self.position_error = float(position_error)
        self.orientation_error = float(orientation_error)
        self.waypoint = waypoint
        where = "" if waypoint is None else f" at waypoint {waypoint}"
        super().__init__(
            f"no IK solution{where}: the {side} tcp stays {1000 * self.position_error:.2f} mm and "
            f"{math.degrees(self.orientation_error):.2f} deg from its target"
        )


class PathDiscontinuityError(ExecutorError):
    """IK reached every waypoint of a path, but the joints jump between two consecutive ones.

    Attributes:
        waypoint: index of the waypoint reached by the jump (the step is from waypoint - 1).
        joint: the joint that moved most.
        step: its change between the two waypoints [rad].
        max_step: the largest change allowed [rad].
    """

    def __init__(self, waypoint: int, joint: str, step: float, max_step: float) -> None:
        self.waypoint, self.joint, self.step, self.max_step = waypoint, joint, float(step), float(max_step)
        super().__init__(
            f"IK path discontinuous at waypoint {waypoint}: {joint} moves {self.step:.3f} rad from "
            f"waypoint {waypoint - 1} (at most {self.max_step:.3f} rad allowed)"
        )


class TrajectoryLimitError(ExecutorError, ValueError):
    """A path that cannot be time-parametrised, or a trajectory that breaks a joint limit.

    Attributes:
        joint: the joint concerned (None when the whole path is at fault).
        kind: "position", "velocity", "acceleration" or "parametrisation".
        value: the offending value [rad, rad/s or rad/s^2] (None if not applicable).
        limit: the limit it breaks, same unit (None if not applicable).
        time: when along the trajectory [s] (None if not applicable).
    """

    def __init__(
        self,
        message: str,
        joint: str | None = None,
        kind: str = "parametrisation",
        value: float | None = None,
        limit: float | None = None,
        time: float | None = None,
    ) -> None:
        self.joint, self.kind, self.value, self.limit, self.time = joint, kind, value, limit, time
        super().__init__(message)


class CollisionError(ExecutorError):
    """A configuration or trajectory in which two geometry objects intersect.

    Attributes:
        pair: the two geometry object names (robot links, "table", "object").
        time: when along the trajectory [s], or None.
        waypoint: index of the waypoint in a path, or None.
    """

    def __init__(self, pair: tuple[str, str], time: float | None = None, waypoint: int | None = None) -> None:
        self.pair, self.time, self.waypoint = tuple(pair), time, waypoint
        where = "" if time is None else f" at t = {time:.3f} s"
        where += "" if waypoint is None else f" at waypoint {waypoint}"
        super().__init__(f"collision between {pair[0]} and {pair[1]}{where}")


class TagNotVisible(ExecutorError):  # noqa: N818 (the name DESIGN.md gives it: "tag not visible")
    """The object's AprilTag is not in the image (turned away, occluded, out of view or too small).

    Attributes:
        tag_id: the tag looked for.
        family: its family ("36h11").
        seen: ids of the tags of that family that were detected instead (empty if none).

    With `no_image` (what is missing, e.g. no colour image received) the tag was not looked for.
    """

    def __init__(
        self, tag_id: int, family: str = "36h11", seen: tuple[int, ...] = (), no_image: str | None = None
    ) -> None:
        self.tag_id, self.family, self.seen = int(tag_id), str(family), tuple(int(i) for i in seen)
        if no_image is not None:  # not looked for at all: say what is missing instead
            super().__init__(f"tag {family}:{self.tag_id} not looked for: {no_image}")
            return
        others = (
            f"; saw only {', '.join(map(str, self.seen))}" if self.seen else "; no tag of that family seen"
        )
        super().__init__(f"tag {family}:{self.tag_id} not visible in the image{others}")


class PushPlanningError(ExecutorError):
    """A push that cannot be planned (out of reach, no IK, a collision): which motion, which phase, why.

    Attributes:
        motion_index: the motion's index in the plan.
        phase: the phase that failed ("select contact", "approach", "contact", "push", ...).
        reason: what went wrong.
    """

    def __init__(self, motion_index: int, phase: str, reason: str) -> None:
        self.motion_index, self.phase, self.reason = int(motion_index), str(phase), str(reason)
        super().__init__(f"motion {motion_index}, phase {phase}: {reason}")
