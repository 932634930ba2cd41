"""Known-answer scenes as TOML text, shared by the tracer's and the reference's tests.

Each builder returns scene text whose pixels have a closed-form value (derivations beside each one).
"""
from __future__ import annotations

import math
import textwrap


def _fmt(v) -> str:
    return "[" + ", ".join(repr(float(c)) for c in v) + "]"


def _floor(light: str, width: int, height: int, albedo: float) -> str:
    """A diffuse floor y = 0 (100 x 100) seen from straight above, under the given [[lights]] table."""
    return textwrap.dedent(f"""
        format = 1
        [camera]
        eye = [0.0, 3.0, 0.0]
        look_at = [0.0, 0.0, -0.001]
        up = [0.0, 0.0, -1.0]
        fov_y = 50.0
        width = {width}
        height = {height}
        [render]
        max_depth = 0
    """) + textwrap.dedent(light).lstrip("\n") + textwrap.dedent(f"""\
        [materials.floor]
        type = "diffuse"
        albedo = [{albedo}, {albedo}, {albedo}]
        [[shapes]]
        type = "rectangle"
        material = "floor"
        center = [0.0, 0.0, 0.0]
        normal = [0.0, 1.0, 0.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [100.0, 100.0]
    """)


def lit_plane(width=16, height=12, light=(0.3, 2.0, -0.2), intensity=10.0, albedo=0.5) -> str:
    """A diffuse floor y = 0 seen from above under one point light: L = albedo / pi * I cos / r^2."""
    return _floor(f"""
        [[lights]]
        type = "point"
        position = {_fmt(light)}
        intensity = [{intensity}, {intensity}, {intensity}]
    """, width, height, albedo)


def closed_sphere() -> str:
    """pbrt's test: a light of intensity pi at the centre of a diffuse sphere (albedo 0.5, radius 1),
    seen from inside: 0.5 / pi * pi * cos(0) / 1^2 = 0.5 everywhere."""
    return textwrap.dedent("""
        format = 1
        [camera]
        eye = [0.2, -0.1, 0.3]
        look_at = [1.0, 0.2, -0.5]
        fov_y = 90.0
        width = 24
        height = 18
        [[lights]]
        type = "point"
        position = [0.0, 0.0, 0.0]
        intensity = [3.141592653589793, 3.141592653589793, 3.141592653589793]
        [materials.white]
        type = "diffuse"
        albedo = [0.5, 0.5, 0.5]
        [[shapes]]
        type = "sphere"
        material = "white"
        center = [0.0, 0.0, 0.0]
        radius = 1.0
    """)


def _glass_interface(wall_z: float, ior: float) -> str:
    # A glass rectangle z = -1 facing the camera (+z); a diffuse wall of albedo 1 lit by ambient 1 alone
    # (radiance exactly 1, unshadowed) at wall_z; background 0. The centre pixel's ray is exactly -z.
    facing = 1.0 if wall_z < -1 else -1.0
    return textwrap.dedent(f"""
        format = 1
        [camera]
        eye = [0.0, 0.0, 0.0]
        look_at = [0.0, 0.0, -1.0]
        fov_y = 1.0
        width = 3
        height = 3
        [render]
        max_depth = 2
        ambient = [1.0, 1.0, 1.0]
        [materials.glass]
        type = "glass"
        ior_inside = {ior}
        ior_outside = 1.0
        [materials.wall]
        type = "diffuse"
        albedo = [1.0, 1.0, 1.0]
        [[shapes]]
        type = "rectangle"
        material = "glass"
        center = [0.0, 0.0, -1.0]
        normal = [0.0, 0.0, 1.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [50.0, 50.0]
        [[shapes]]
        type = "rectangle"
        material = "wall"
        center = [0.0, 0.0, {wall_z}]
        normal = [0.0, 0.0, {facing}]
        u_axis = [1.0, 0.0, 0.0]
        size = [50.0, 50.0]
    """)


def fresnel_reflection(ior=1.5) -> str:
    """The wall is behind the camera: the centre pixel sees only the reflected ray, F = ((n-1)/(n+1))^2."""
    return _glass_interface(1.0, ior)


def fresnel_transmission(ior=1.5) -> str:
    """The wall is behind the glass: the centre pixel sees (1 - F) / n^2 (radiance compressed entering)."""
    return _glass_interface(-2.0, ior)


def normal_fresnel(ior: float) -> float:
    return ((ior - 1) / (ior + 1)) ** 2


def fresnel(cos_i: float, n1: float, n2: float) -> float:
    """Exact unpolarised Fresnel reflectance (1 past the critical angle)."""
    sin2_t = (n1 / n2) ** 2 * (1 - cos_i * cos_i)
    if sin2_t >= 1:
        return 1.0
    cos_t = math.sqrt(1 - sin2_t)
    rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
    rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t)
    return 0.5 * (rs * rs + rp * rp)


def inside_glass(angle_deg: float, ior=1.5) -> str:
    """The camera sits inside glass (below the surface y = 0, whose normal points up) and looks up at
    ``angle_deg`` from the normal. Above: an ambient-lit wall (radiance 1). Below: nothing (background 0).
    The pixel is (1 - F) * n^2 under the critical angle asin(1 / n), and exactly 0 past it (TIR)."""
    a = math.radians(angle_deg)
    d = (math.sin(a), math.cos(a), 0.0)
    return textwrap.dedent(f"""
        format = 1
        [camera]
        eye = [0.0, -1.0, 0.0]
        look_at = {_fmt((d[0], -1.0 + d[1], 0.0))}
        up = [0.0, 0.0, 1.0]
        fov_y = 0.01
        width = 1
        height = 1
        [render]
        max_depth = 2
        ambient = [1.0, 1.0, 1.0]
        [materials.glass]
        type = "glass"
        ior_inside = {ior}
        ior_outside = 1.0
        [materials.wall]
        type = "diffuse"
        albedo = [1.0, 1.0, 1.0]
        [[shapes]]
        type = "rectangle"
        material = "glass"
        center = [0.0, 0.0, 0.0]
        normal = [0.0, 1.0, 0.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [1000.0, 1000.0]
        [[shapes]]
        type = "rectangle"
        material = "wall"
        center = [0.0, 1.0, 0.0]
        normal = [0.0, -1.0, 0.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [1000.0, 1000.0]
    """)


def slab_offset(theta_deg: float, thickness: float, ior: float) -> float:
    """Lateral displacement of a ray through a flat slab: t sin(theta) (1 - cos(theta) / sqrt(n^2 - sin^2))."""
    th = math.radians(theta_deg)
    return thickness * math.sin(th) * (1 - math.cos(th) / math.sqrt(ior * ior - math.sin(th) ** 2))


def slab(theta_deg: float, thickness: float, ior: float, target_x: float, target_size: float = 0.02) -> str:
    """A glass slab between z = 0 and z = -thickness (two facing-out rectangles), a camera ray at
    ``theta_deg`` in the x-z plane hitting the slab's front at the origin, and a small ambient-lit target on
    the wall z = -(thickness + 1) centred at ``target_x``. Only a correctly offset ray hits the target."""
    th = math.radians(theta_deg)
    d = (math.sin(th), 0.0, -math.cos(th))
    eye = (-d[0] * 2.0, 0.0, -d[2] * 2.0)
    return textwrap.dedent(f"""
        format = 1
        [camera]
        eye = {_fmt(eye)}
        look_at = [0.0, 0.0, 0.0]
        fov_y = 0.01
        width = 1
        height = 1
        [render]
        max_depth = 4
        ambient = [1.0, 1.0, 1.0]
        [materials.glass]
        type = "glass"
        ior_inside = {ior}
        ior_outside = 1.0
        [materials.target]
        type = "diffuse"
        albedo = [1.0, 1.0, 1.0]
        [[shapes]]
        type = "rectangle"
        material = "glass"
        center = [0.0, 0.0, 0.0]
        normal = [0.0, 0.0, 1.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [100.0, 100.0]
        [[shapes]]
        type = "rectangle"
        material = "glass"
        center = [0.0, 0.0, {-thickness}]
        normal = [0.0, 0.0, -1.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [100.0, 100.0]
        [[shapes]]
        type = "rectangle"
        material = "target"
        center = [{target_x}, 0.0, {-(thickness + 1.0)}]
        normal = [0.0, 0.0, 1.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [{target_size}, {target_size}]
    """)


def mirror_view(with_mirror: bool, reflectance=0.8) -> str:
    """Camera at z = 0 looking -z into a mirror at z = -1; a checkerboard behind the camera at z = +1
    (ambient-lit). Its reflected image equals the direct view from z = -2 looking +z, flipped left-right,
    times the reflectance (``with_mirror=False`` renders that direct view)."""
    cam = ('eye = [0.0, 0.0, 0.0]\nlook_at = [0.0, 0.0, -1.0]' if with_mirror
           else 'eye = [0.0, 0.0, -2.0]\nlook_at = [0.0, 0.0, 1.0]')
    mirror = f"""
        [[shapes]]
        type = "rectangle"
        material = "mirror"
        center = [0.0, 0.0, -1.0]
        normal = [0.0, 0.0, 1.0]
        u_axis = [1.0, 0.0, 0.0]
        size = [20.0, 20.0]
        [materials.mirror]
        type = "mirror"
        reflectance = [{reflectance}, {reflectance}, {reflectance}]
    """ if with_mirror else ""
    return textwrap.dedent(f"""
        format = 1
        [camera]
        {cam}
        fov_y = 40.0
        width = 32
        height = 24
        [render]
        max_depth = 1
        ambient = [1.0, 1.0, 1.0]
        [materials.checks]
        type = "checker"
        albedo0 = [0.9, 0.2, 0.1]
        albedo1 = [0.1, 0.3, 0.8]
        square = 0.13
        [[shapes]]
        type = "rectangle"
        material = "checks"
        center = [0.05, 0.02, 1.0]
        normal = [0.0, 0.0, -1.0]
        u_axis = [1.0, 0.3, 0.0]
        size = [6.0, 6.0]
    """) + textwrap.dedent(mirror)


def sun_plane(direction=(0.3, -1.0, 0.2), irradiance=2.0, albedo=0.6) -> str:
    """A diffuse floor under a directional light: L = albedo / pi * E cos(theta), the same everywhere."""
    return _floor(f"""
        [[lights]]
        type = "directional"
        direction = {_fmt(direction)}
        irradiance = [{irradiance}, {irradiance}, {irradiance}]
    """, 16, 12, albedo)


def sun_plane_radiance(direction=(0.3, -1.0, 0.2), irradiance=2.0, albedo=0.6) -> float:
    d = [c / math.sqrt(sum(x * x for x in direction)) for c in direction]
    return albedo / math.pi * irradiance * -d[1]
