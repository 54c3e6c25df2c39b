"""DMGParams: the online DMG's parameters with the paper's defaults (Sec. V-A and V-B).

Every parameter has a range (`bounded`, beside its default); `validate` refuses a value outside it,
NaN, infinity, a fraction for a whole number (`be: 2.7` is refused, not read as 2) or a Theta step
that does not divide 360 degrees, with a ParameterError that names the value, its unit and its
range. The ranges keep every request finite: the largest graph one request can grow is bounded by
max_it, and the node's time budget (planner_node's `request_timeout_s`) bounds its time.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import yaml

from dmg_planner.exceptions import ParameterError


def bounded(default, lo, hi, unit: str = ""):
    """A parameter field with its default and its closed range [lo, hi] in `unit`."""
    return dataclasses.field(default=default, metadata={"range": (lo, hi), "unit": unit})


@dataclass
class DMGParams:
    """Parameters of graph generation (Algorithms 1, 2) and planning; defaults: full shape, Sec. V-A.

    `be`, `theta_step_deg`, `contact_tol` and `palm_margin` are STRUCTURAL: a stored graph's arrays
    and gripper model are built with them, so they are fixed by the request that creates a graph.
    """

    le: float = bounded(0.012, 0.002, 0.1, "m")  # edge length
    be: int = bounded(5, 1, 36)  # branching factor: expansion angles per node (a whole number)
    tnp: float = bounded(0.8, 0.1, 1.0)  # push point normal threshold of (3)
    xi: float = bounded(1.0, 0.1, 1.0)  # adjustment xi of (3) where f(pp) >= f_certain
    xi_uncertain: float = bounded(1.0, 0.1, 1.0)  # xi where f(pp) < f_certain (partial shape: 0.5)
    f_certain: float = bounded(0.9, 0.0, 1.0)  # f at or above which a point counts as seen
    zeta: float = bounded(0.002, 0.0002, 0.02, "m")  # component (planarity) threshold of (4)
    lam: float = bounded(0.0, 0.0, 0.1, "m")  # node reuse radius lambda; 0 means le / 2
    theta_step_deg: float = bounded(10.0, 0.1, 90.0, "deg")  # discretisation of Theta; divides 360
    max_it: int = bounded(200, 0, 20000)  # maximum iterations of Algorithm 1 per request (whole)
    alpha: float = bounded(0.5, 0.0, 1.0)  # weight of the nodes' f in the edge certainty g
    f_relax: float = bounded(0.6, 0.0, 1.0)  # the secondary finger may leave its component where f < this
    final_approach: bool = True  # beyond the paper: last translation to the exact desired contacts
    prefer_opposite: bool = True  # beyond the paper: the FIFO serves nodes with an opposite first
    surface_projection: bool = True  # beyond the paper: p_b of (5) moved onto its point's tangent plane
    merge_pushes: bool = True  # beyond the paper: consecutive collinear translations become one push
    pusher_reach: bool = True  # beyond the paper: an edge needs a push point some pusher can reach
    shortcut: bool = True  # beyond the paper: M with the fewest motions along the path (shortcut.py)
    # beyond the paper: the initial grasp is held now (measured, as in the closed loop's replans): where
    # the cloud blocks the gripper at its own angle, the cloud is wrong there, and that angle counts as free
    held_start: bool = False
    goal_radius: float = bounded(
        0.0, 0.0, 0.1, "m"
    )  # final approach: radius of edges to a desired node; 0: 1.5 le
    contact_tol: float = bounded(
        0.002, 0.0, 0.01, "m"
    )  # cloud points closer than this outside a pad do not collide
    palm_margin: float = bounded(
        0.002, 0.0, 0.02, "m"
    )  # the palm starts this much short of the finger length

    def __post_init__(self):
        self.validate()

    @property
    def lam_m(self) -> float:
        """lambda in metres (le / 2 unless set)."""
        return self.lam if self.lam > 0 else self.le / 2

    @property
    def goal_radius_m(self) -> float:
        """Radius of the final-approach edges in metres."""
        return self.goal_radius if self.goal_radius > 0 else 1.5 * self.le

    @property
    def n_theta(self) -> int:
        """Number of angles on the Theta grid."""
        return int(round(360.0 / self.theta_step_deg))

    def xi_of(self, f_pp: float) -> float:
        """xi of (3) for a push point of certainty f_pp."""
        return self.xi if f_pp >= self.f_certain else self.xi_uncertain

    def validate(self) -> None:
        """Raise ParameterError if a value is not a number in its range; whole numbers become int."""
        for f in dataclasses.fields(self):
            setattr(self, f.name, checked_value(f, getattr(self, f.name)))
        step = self.theta_step_deg
        if abs(self.n_theta * step - 360.0) > 1e-6 * 360.0:
            raise ParameterError(
                f"theta_step_deg={step:g} deg must divide 360 deg (360 / {step:g} = {360.0 / step:.4g})"
            )

    def replace(self, **overrides) -> DMGParams:
        """A copy with some parameters changed (each checked as validate does); unknown names raise ParameterError."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ParameterError(f"unknown planner parameter(s) {unknown}; known: {sorted(names)}")
        return DMGParams(**{**dataclasses.asdict(self), **overrides})

    def as_dict(self) -> dict:
        """The parameters as a plain dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_yaml(cls, path: str | Path, base: DMGParams | None = None) -> DMGParams:
        """Parameters from a YAML mapping (a `preset: partial` key starts from PARTIAL_SHAPE)."""
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as e:
            raise ParameterError(f"cannot read parameters from {path}: {e}") from e
        if not isinstance(data, dict):
            raise ParameterError(f"{path}: expected a mapping of parameter names to values")
        preset = data.pop("preset", None)
        start = base or (preset_params(preset) if preset else cls())
        return start.replace(**data)


STRUCTURAL = ("be", "theta_step_deg", "contact_tol", "palm_margin")  # fixed by a graph's first request
FIELDS = {f.name: f for f in dataclasses.fields(DMGParams)}
RANGES = {name: f.metadata["range"] for name, f in FIELDS.items() if "range" in f.metadata}


def checked_value(f: dataclasses.Field, v):
    """v as parameter f's type (bool, int or float) if it is a finite number in f's range, else ParameterError."""
    name, kind = f.name, type(f.default)
    if kind is bool:
        if isinstance(v, bool) or (isinstance(v, numbers.Real) and v in (0, 1)):
            return bool(v)
        raise ParameterError(f"parameter {name}={v!r} must be a boolean (true/false or 1/0)")
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            raise ParameterError(f"parameter {name}={v!r} is not a number") from None
    lo, hi = f.metadata["range"]
    unit = f" {f.metadata['unit']}" if f.metadata["unit"] else ""
    allowed = f"{'a whole number' if kind is int else 'a number'} in [{lo:g}, {hi:g}]{unit}"
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
        raise ParameterError(f"parameter {name}={v!r} is not a finite number: use {allowed}")
    if kind is int and float(v) != math.floor(v):
        raise ParameterError(f"parameter {name}={v!r} is not a whole number: use {allowed}")
    if not lo <= v <= hi:
        raise ParameterError(f"parameter {name}={v:g}{unit} is out of range: use {allowed}")
    return int(v) if kind is int else float(v)


FULL_SHAPE = DMGParams()
PARTIAL_SHAPE = DMGParams(le=0.010, be=8, zeta=0.003, xi=1.0, xi_uncertain=0.5, max_it=300)


def preset_params(name: str) -> DMGParams:
    """The parameter set `full` (Sec. V-A) or `partial` (Sec. V-B)."""
    presets = {"full": FULL_SHAPE, "partial": PARTIAL_SHAPE}
    if name not in presets:
        raise ParameterError(f"unknown preset {name!r}; use full or partial")
    return presets[name].replace()
