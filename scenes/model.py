"""The validated, immutable scene model. Only ``scenes.load`` builds these."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping, Union

import numpy as np

Vec3 = tuple[float, float, float]
RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Camera:
    eye: Vec3
    look_at: Vec3
    up: Vec3
    fov_y: float
    width: int
    height: int


@dataclass(frozen=True)
class RenderSettings:
    max_depth: int
    spp: int
    pattern: str
    background: RGB
    ambient: RGB


@dataclass(frozen=True)
class PointLight:
    position: Vec3
    intensity: RGB
    kind: str = "point"


@dataclass(frozen=True)
class DirectionalLight:
    direction: Vec3  # unit, the way the light travels
    irradiance: RGB
    kind: str = "directional"


Light = Union[PointLight, DirectionalLight]


@dataclass(frozen=True)
class Diffuse:
    albedo: RGB
    kind: str = "diffuse"


@dataclass(frozen=True)
class Checker:
    albedo0: RGB
    albedo1: RGB
    square: float
    kind: str = "checker"


@dataclass(frozen=True)
class Mirror:
    reflectance: RGB
    kind: str = "mirror"


@dataclass(frozen=True)
class Glass:
    ior_inside: float
    ior_outside: float
    kind: str = "glass"


Material = Union[Diffuse, Checker, Mirror, Glass]


@dataclass(frozen=True)
class Sphere:
    material: str
    center: Vec3
    radius: float
    kind: str = "sphere"


@dataclass(frozen=True)
class Rectangle:
    """A finite rectangle; ``u``/``v`` are unit and orthogonal, (u, v, normal) right-handed."""

    material: str
    center: Vec3
    normal: Vec3
    u: Vec3
    v: Vec3
    size: tuple[float, float]
    kind: str = "rectangle"


@dataclass(frozen=True, eq=False)
class Mesh:
    """Triangles in world space (scale and translate applied). Arrays are read-only."""

    material: str
    vertices: np.ndarray  # (N, 3) float64
    faces: np.ndarray  # (M, 3) int32
    source: str  # file name, or "inline"
    kind: str = "mesh"


Shape = Union[Sphere, Rectangle, Mesh]


@dataclass(frozen=True, eq=False)
class Scene:
    path: Path
    name: str
    description: str
    camera: Camera
    render: RenderSettings
    lights: tuple[Light, ...]
    materials: Mapping[str, Material]
    shapes: tuple[Shape, ...]
    digest: str  # sha256 of the scene's meaning (its parsed content and mesh data), not its bytes
    source_text: str
    warnings: tuple = field(default=())

    def __post_init__(self):
        object.__setattr__(self, "materials", MappingProxyType(dict(self.materials)))

    def material_of(self, shape: Shape) -> Material:
        return self.materials[shape.material]

    def describe_shape(self, i: int) -> dict:
        """Shape i as a ray-tree node names it (both renderers' explain): a label (its kind, its index in the
        file, its material), its material's index, name and kind; i < 0 (nothing hit) gives none of them."""
        if i < 0:
            return {"shape_name": None, "material": -1, "material_name": None, "material_kind": None}
        s = self.shapes[i]
        return {"shape_name": f"{s.kind} {i} ({s.material})", "material": list(self.materials).index(s.material),
                "material_name": s.material, "material_kind": self.materials[s.material].kind}

