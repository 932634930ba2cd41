"""Planted faults and the step of the lecture each one breaks: the diagnosis's proof (tests/test_diagnosis.py).

Each fault is a bug a student might write, planted either in the built-in tracer's core (``tracer.FAULTS``,
run through ``python -m tracer render --fault``) or in the worked example (``examples/numpy_whitted.py
--fault``), and gated through the documented external route. A third of them (``HELD_BACK``, every third
name in sorted order, fixed before the rules were written) were kept out of the design of
reference/diagnosis.py's rules, to measure how the rules do on faults they were not made for.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
EXAMPLE = f"{PY} {ROOT}/examples/numpy_whitted.py {{scene_json}} {{out}} --spp {{spp}} --pattern {{pattern}} --seed {{seed}}"
CORE = f"{PY} -m tracer render {{scene}} -o {{out}} --spp {{spp}} --pattern {{pattern}} --seed {{seed}} --force"

# name, where it is planted, its --fault, the mode it is gated in, the step it breaks
FAULTS = [
    ("core-no_shadows", "core", "no_shadows", "exact", "shadows"),
    ("core-constant_fresnel", "core", "constant_fresnel", "exact", "fresnel"),
    ("core-correlated_jitter", "core", "correlated_jitter", "statistical", "sampling"),
    ("core-half_stratum", "core", "half_stratum", "statistical", "sampling"),
    ("core-snell_inverted", "core", "snell_inverted", "exact", "refraction"),
    ("core-reflection_tilt", "core", "reflection_tilt", "exact", "mirror"),
    ("core-shadow_no_offset", "core", "shadow_no_offset", "exact", "shadows"),
    ("core-frustum_drop_leaf", "core", "frustum_drop_leaf", "exact", "intersection"),
    ("core-snell_inverted-stat", "core", "snell_inverted", "statistical", "refraction"),
    ("ex-half_pixel", "example", "half_pixel", "exact", "camera"),
    ("ex-fov_wide", "example", "fov_wide", "exact", "camera"),
    ("ex-flip_y", "example", "flip_y", "exact", "camera"),
    ("ex-sphere_far_root", "example", "sphere_far_root", "exact", "intersection"),
    ("ex-mesh_holes", "example", "mesh_holes", "exact", "intersection"),
    ("ex-rect_wide", "example", "rect_wide", "exact", "intersection"),
    ("ex-no_cosine", "example", "no_cosine", "exact", "lambert"),
    ("ex-no_falloff", "example", "no_falloff", "exact", "lambert"),
    ("ex-albedo_no_pi", "example", "albedo_no_pi", "exact", "lambert"),
    ("ex-checker_swapped", "example", "checker_swapped", "exact", "lambert"),
    ("ex-ambient_missing", "example", "ambient_missing", "exact", "ambient"),
    ("ex-ambient_shadowed", "example", "ambient_shadowed", "exact", "ambient"),
    ("ex-no_shadows", "example", "no_shadows", "exact", "shadows"),
    ("ex-shadow_offset", "example", "shadow_offset", "exact", "shadows"),
    ("ex-shadow_unbounded", "example", "shadow_unbounded", "exact", "shadows"),
    ("ex-shadow_no_offset", "example", "shadow_no_offset", "exact", "shadows"),
    ("ex-no_shadows-stat", "example", "no_shadows", "statistical", "shadows"),
    ("ex-reflect_off_axis", "example", "reflect_off_axis", "exact", "mirror"),
    ("ex-mirror_no_reflectance", "example", "mirror_no_reflectance", "exact", "mirror"),
    ("ex-eta_inverted", "example", "eta_inverted", "exact", "refraction"),
    ("ex-no_eta2", "example", "no_eta2", "exact", "refraction"),
    ("ex-refract_no_bend", "example", "refract_no_bend", "exact", "refraction"),
    ("ex-fresnel_constant", "example", "fresnel_constant", "exact", "fresnel"),
    ("ex-fresnel_schlick", "example", "fresnel_schlick", "exact", "fresnel"),
    ("ex-fresnel_rs_only", "example", "fresnel_rs_only", "exact", "fresnel"),
    ("ex-tir_dropped", "example", "tir_dropped", "exact", "tir"),
    ("ex-tir_half", "example", "tir_half", "exact", "tir"),
    ("ex-depth_short", "example", "depth_short", "exact", "depth"),
    ("ex-depth_long", "example", "depth_long", "exact", "depth"),
    ("ex-centers_corner", "example", "centers_corner", "exact", "sampling"),
    ("ex-jitter_half", "example", "jitter_half", "statistical", "sampling"),
    ("ex-srgb_output", "example", "srgb_output", "exact", "encoding"),
    ("ex-bgr_channels", "example", "bgr_channels", "exact", "encoding"),
]
HELD_BACK = {name for i, name in enumerate(sorted(f[0] for f in FAULTS)) if i % 3 == 2}


def command(where: str, fault: str) -> str:
    return (CORE if where == "core" else EXAMPLE) + f" --fault {fault}"


def pattern(mode: str) -> str:
    return "centers" if mode == "exact" else "jittered"
