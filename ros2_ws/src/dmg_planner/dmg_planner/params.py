"""DMGParams: the online DMG's parameters with the paper's defaults (Sec. V-A and V-B)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from dmg_planner.exceptions import ParameterError


@dataclass
class DMGParams:
    """Parameters of graph generation (Algorithms 1, 2) and planning; defaults: full shape, Sec. V-A."""

    le: float = 0.012  # edge length [m]
    be: int = 5  # branching factor: expansion angles per node
    tnp: float = 0.8  # push point normal threshold of (3)
    xi: float = 1.0  # adjustment xi of (3) where f(pp) >= f_certain
    xi_uncertain: float = 1.0  # xi where f(pp) < f_certain (partial shape: 0.5)
    f_certain: float = 0.9  # f at or above which a point counts as seen
    zeta: float = 0.002  # component (planarity) threshold of (4) [m]
    lam: float = 0.0  # node reuse radius lambda [m]; 0 means le / 2
    theta_step_deg: float = 10.0  # discretisation of Theta [deg]
    max_it: int = 200  # maximum iterations of Algorithm 1 per request
    alpha: float = 0.5  # weight of the nodes' f in the edge certainty g
    f_relax: float = 0.6  # the secondary finger may leave its component where f is below this
    final_approach: bool = True  # beyond the paper: last translation to the exact desired contacts
    prefer_opposite: bool = True  # beyond the paper: the FIFO serves nodes with an opposite first
    surface_projection: bool = True  # beyond the paper: p_b of (5) moved onto its point's tangent plane
    goal_radius: float = 0.0  # final approach: radius of edges to a desired node [m]; 0: 1.5 le
    contact_tol: float = 0.002  # cloud points closer than this outside a finger pad do not collide [m]
    palm_margin: float = 0.002  # the palm starts this much short of the usable finger length [m]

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
        """Raise ParameterError if a value is out of range."""
        for name in ("le", "tnp", "xi", "xi_uncertain", "zeta", "theta_step_deg", "alpha", "f_certain"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise ParameterError(f"parameter {name}={v!r} is not a finite number")
        if self.le <= 0 or self.zeta <= 0 or self.lam < 0:
            raise ParameterError("le and zeta must be > 0 and lam >= 0")
        if int(self.be) != self.be or self.be < 1:
            raise ParameterError(f"be={self.be} must be a positive integer")
        if int(self.max_it) != self.max_it or self.max_it < 0:
            raise ParameterError(f"max_it={self.max_it} must be a non-negative integer")
        for name in ("tnp", "xi", "xi_uncertain", "alpha", "f_certain", "f_relax"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ParameterError(f"parameter {name}={getattr(self, name)} must lie in [0, 1]")
        if 360.0 % self.theta_step_deg > 1e-9 or self.theta_step_deg <= 0:
            raise ParameterError(f"theta_step_deg={self.theta_step_deg} must divide 360")
        self.be, self.max_it = int(self.be), int(self.max_it)

    def replace(self, **overrides) -> DMGParams:
        """A copy with some parameters changed; unknown names raise ParameterError."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ParameterError(f"unknown planner parameter(s) {unknown}; known: {sorted(names)}")
        values = dataclasses.asdict(self)
        for k, v in overrides.items():
            values[k] = type(getattr(self, k))(v) if not isinstance(getattr(self, k), bool) else bool(v)
        return DMGParams(**values)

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


FULL_SHAPE = DMGParams()
PARTIAL_SHAPE = DMGParams(le=0.010, be=8, zeta=0.003, xi=1.0, xi_uncertain=0.5, max_it=300)


def preset_params(name: str) -> DMGParams:
    """The parameter set `full` (Sec. V-A) or `partial` (Sec. V-B)."""
    presets = {"full": FULL_SHAPE, "partial": PARTIAL_SHAPE}
    if name not in presets:
        raise ParameterError(f"unknown preset {name!r}; use full or partial")
    return presets[name].replace()
