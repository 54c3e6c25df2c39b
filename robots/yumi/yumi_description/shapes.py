"""World poses and sizes of the YuMi's primitive collision shapes, for rendering and filtering."""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from yumi_description.model import check_configuration

# Leave these out when rendering from the Kinect: its rays start inside its own housing.
CAMERA_LINKS: tuple[str, ...] = ("kinect_link",)


@dataclass(frozen=True)
class LinkShape:
    """One primitive of the collision model placed in the world at some configuration."""

    name: str  # geometry name, e.g. 'yumi_link_2_r_0'
    link: str  # the link that carries it
    kind: str  # 'box' | 'cylinder' | 'sphere' | 'capsule'
    # box: (x, y, z) full extents; cylinder and capsule: (radius, length); sphere: (radius,)
    size: tuple[float, ...]
    world_T_shape: np.ndarray  # noqa: N815  (4x4; cylinders and capsules have their axis along z)


def shape_kind_and_size(geometry: coal.CollisionGeometry) -> tuple[str, tuple[float, ...]]:
    """('box'|'cylinder'|'sphere'|'capsule', size in metres) of a coal primitive."""
    if isinstance(geometry, coal.Box):
        return "box", tuple(float(v) for v in 2.0 * np.asarray(geometry.halfSide))
    if isinstance(geometry, coal.Cylinder):
        return "cylinder", (float(geometry.radius), float(2.0 * geometry.halfLength))
    if isinstance(geometry, coal.Capsule):
        return "capsule", (float(geometry.radius), float(2.0 * geometry.halfLength))
    if isinstance(geometry, coal.Sphere):
        return "sphere", (float(geometry.radius),)
    raise TypeError(f"unsupported collision geometry {type(geometry).__name__}")


def link_shapes(
    model: pin.Model,
    geom_model: pin.GeometryModel,
    q: np.ndarray,
    skip_links: tuple[str, ...] = (),
) -> list[LinkShape]:
    """Every collision primitive at configuration q (skip_links: links to leave out, e.g. 'table')."""
    q = check_configuration(model, q)
    data = model.createData()
    geom_data = pin.GeometryData(geom_model)
    pin.updateGeometryPlacements(model, data, geom_model, geom_data, q)
    shapes = []
    for k, obj in enumerate(geom_model.geometryObjects):
        link = model.frames[obj.parentFrame].name
        if link in skip_links:
            continue
        kind, size = shape_kind_and_size(obj.geometry)
        shapes.append(LinkShape(obj.name, link, kind, size, geom_data.oMg[k].homogeneous.copy()))
    return shapes
