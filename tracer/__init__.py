"""A recursive Whitted ray tracer: Python API over a compiled C++ core (``tracer._core``).

    >>> import scenes, tracer
    >>> r = tracer.render(scenes.load("scenes/canonical/mirror_sphere.toml"))
    >>> r.image.shape, r.stats["rays_per_second"]
"""
from .render import COMPONENTS, FAULTS, OUTPUTS, Render, RenderError, prepare, ray_tree, render, sample_points

__all__ = ["render", "prepare", "Render", "RenderError", "FAULTS", "COMPONENTS", "OUTPUTS", "sample_points", "ray_tree"]
