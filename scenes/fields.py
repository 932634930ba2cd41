"""The scene format, declared once: each table's keys, types, defaults, bounds and meaning.

The loader validates against these declarations and ``scenes.schema`` turns them into the JSON Schema,
so the two cannot drift apart.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

FORMAT_VERSION = 1

# Limits: refused with a message, so that a typo never becomes an out-of-memory.
MAX_RESOLUTION = 8192          # per side
MAX_PIXELS = 4096 * 4096
MAX_SPP = 65536
MAX_SAMPLES = 1 << 31          # pixels x spp in one render
MAX_DEPTH = 64
MAX_LIGHTS = 64
MAX_SHAPES = 100_000
MAX_TRIANGLES = 5_000_000
MAX_MESH_BYTES = 512 << 20
MAX_VERTICES = 3 * MAX_TRIANGLES  # per mesh file, checked from the header before anything is read
MAX_INLINE = 100_000              # inline vertices or faces per mesh (larger meshes belong in a file)
# The work a scene can ask for (SPEC.md section 5): both renderers skip a reflected or refracted ray whose
# weight is below MIN_WEIGHT and spawn at most MAX_SPECULAR_RAYS of them per camera sample; a scene whose
# worst case (ray_bound) exceeds MAX_RAYS is refused before anything renders.
MIN_WEIGHT = 1e-4
MAX_SPECULAR_RAYS = 65536
MAX_RAYS = 10 ** 11


def ray_bound(pixels: int, spp: int, max_depth: int, n_lights: int, has_glass: bool, has_mirror: bool) -> int:
    """An upper bound on the rays of one render: every tree node traces its ray and one shadow ray per light.
    Glass splits each node in two (at most 2^(depth+1) - 1 nodes, and the budget); mirrors make a chain."""
    if has_glass:
        nodes = min(2 ** (max_depth + 1) - 1, 1 + MAX_SPECULAR_RAYS)
    elif has_mirror:
        nodes = max_depth + 1
    else:
        nodes = 1
    return pixels * spp * nodes * (1 + n_lights)
MAX_COORD = 1e9                # |coordinate| anywhere in a scene
MAX_RADIOMETRIC = 1e30         # intensities, irradiances, radiances (scaled scenes need large ones)


@dataclass(frozen=True)
class F:
    """One key of a table."""

    kind: str  # float, int, str, bool, vec3, rgb, size2, enum, vec3list, facelist
    doc: str
    default: Any = None
    required: bool = False
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # lo itself is excluded
    nonzero: bool = False  # vectors: zero length refused
    choices: tuple[str, ...] = ()


RGB_DOC = "linear RGB triple"

CAMERA = {
    "eye": F("vec3", "camera position", required=True),
    "look_at": F("vec3", "point the camera looks at", required=True),
    "up": F("vec3", "up direction (need not be orthogonal to the view)", default=(0.0, 1.0, 0.0), nonzero=True),
    "fov_y": F("float", "vertical field of view in degrees", required=True, lo=0.0, hi=170.0, lo_open=True),
    "width": F("int", "image width in pixels", required=True, lo=1, hi=MAX_RESOLUTION),
    "height": F("int", "image height in pixels", required=True, lo=1, hi=MAX_RESOLUTION),
}

RENDER = {
    "max_depth": F("int", "specular bounces allowed: a mirror or glass hit by a ray of this depth is black",
                   default=5, lo=0, hi=MAX_DEPTH),
    "spp": F("int", "default samples per pixel (a perfect square for the 'centers' pattern)", default=1,
             lo=1, hi=MAX_SPP),
    "pattern": F("enum", "sample pattern: 'centers' (k x k sub-pixel centres) or 'jittered'",
                 default="centers", choices=("centers", "jittered")),
    "background": F("rgb", "radiance returned by rays that miss every shape", default=(0.0, 0.0, 0.0), lo=0.0),
    "ambient": F("rgb", "Whitted's ambient term: radiance times albedo added at diffuse hits, unshadowed",
                 default=(0.0, 0.0, 0.0), lo=0.0),
}

LIGHTS = {
    "point": {
        "position": F("vec3", "light position", required=True),
        "intensity": F("rgb", "radiant intensity I: irradiance I cos(theta) / r^2", required=True, lo=0.0),
    },
    "directional": {
        "direction": F("vec3", "direction the light travels (from the light into the scene)", required=True,
                       nonzero=True),
        "irradiance": F("rgb", "irradiance E on a surface facing the light", required=True, lo=0.0),
    },
}

MATERIALS = {
    "diffuse": {
        "albedo": F("rgb", "Lambertian albedo; BRDF albedo / pi", required=True, lo=0.0, hi=1.0),
    },
    "checker": {
        "albedo0": F("rgb", "albedo of the square at the rectangle's (-u, -v) corner", required=True, lo=0.0, hi=1.0),
        "albedo1": F("rgb", "albedo of the other squares", required=True, lo=0.0, hi=1.0),
        "square": F("float", "side of one square in world units", required=True, lo=0.0, lo_open=True),
    },
    "mirror": {
        "reflectance": F("rgb", "constant reflectance of a perfect mirror", default=(1.0, 1.0, 1.0), lo=0.0, hi=1.0),
    },
    "glass": {
        "ior_inside": F("float", "index of refraction on the side opposite the normal", default=1.5,
                        lo=0.0, hi=10.0, lo_open=True),
        "ior_outside": F("float", "index of refraction on the side the normal points to", default=1.0,
                         lo=0.0, hi=10.0, lo_open=True),
    },
}

SHAPES = {
    "sphere": {
        "material": F("str", "name of a material", required=True),
        "center": F("vec3", "centre", required=True),
        "radius": F("float", "radius", required=True, lo=0.0, lo_open=True),
    },
    "rectangle": {
        "material": F("str", "name of a material", required=True),
        "center": F("vec3", "centre", required=True),
        "normal": F("vec3", "front-side normal", required=True, nonzero=True),
        "u_axis": F("vec3", "direction of the first side (made orthogonal to the normal)", required=True,
                    nonzero=True),
        "size": F("size2", "side lengths along u and along v = normal x u", required=True, lo=0.0, lo_open=True),
    },
    "mesh": {
        "material": F("str", "name of a material", required=True),
        "file": F("str", "PLY or OBJ file in the scene's folder (or below it)"),
        "vertices": F("vec3list", "inline vertex positions"),
        "faces": F("facelist", "inline triangles as vertex-index triples, counter-clockwise seen from the front"),
        "scale": F("float", "uniform scale applied to the vertices, before translate", default=1.0, lo=0.0,
                   lo_open=True),
        "translate": F("vec3", "offset added after scaling", default=(0.0, 0.0, 0.0)),
    },
}

TOP = {
    "format": F("int", f"format version; must be {FORMAT_VERSION}", required=True, lo=FORMAT_VERSION,
                hi=FORMAT_VERSION),
    "description": F("str", "one line on what the scene checks", default=""),
}
