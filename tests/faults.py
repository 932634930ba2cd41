"""Planted faults and the step of the lecture each one breaks: the diagnosis's proof (tests/test_diagnosis.py).

Each fault is a bug a student might write, planted either in the built-in tracer's core (``tracer.FAULTS``,
run through ``python -m tracer render --fault``) or in the worked example (``examples/numpy_whitted.py
--fault``), and gated through the documented external route. The faults came in sets (``SETS``), each
written with the step it breaks before it was first gated, and each gated once before the rules of
reference/diagnosis.py were refined on it: the rules were designed on the first (42), the second (20) named
13 right when first gated, the third (14) 6; ``HELD_BACK`` is the fourth (11), gated after the last change
to the rules.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
# The example without its variance layer: the table was designed and measured against the z-test on the
# reference's own variance. With the layer, the Welch test takes the tracer's own (never below the
# reference's), and two of the example's five statistical faults read differently: jitter_x_only passes
# every scene (its striped samples claim more variance) and jitter_one_stratum is named the shadow step.
EXAMPLE = (f"{PY} {ROOT}/examples/numpy_whitted.py {{scene_json}} {{out}} --spp {{spp}} --pattern {{pattern}} "
           "--seed {seed} --no-variance")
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
    # camera packets walk frustum lists only when a pixel's samples fill whole 16-lane packets: at 16 spp
    ("core-frustum_drop_leaf", "core", "frustum_drop_leaf", "statistical", "intersection"),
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
    # The second set: written, with the step each breaks, after the rules were last changed, and gated once.
    ("core-falloff_linear", "core", "falloff_linear", "exact", "lambert"),
    ("core-mirror_squared", "core", "mirror_squared", "exact", "mirror"),
    ("core-ambient_no_albedo", "core", "ambient_no_albedo", "exact", "ambient"),
    ("core-fresnel_cos_i", "core", "fresnel_cos_i", "exact", "fresnel"),
    ("ex-flip_x", "example", "flip_x", "exact", "camera"),
    ("ex-aspect_ignored", "example", "aspect_ignored", "exact", "camera"),
    ("ex-sphere_near_only", "example", "sphere_near_only", "exact", "intersection"),
    ("ex-triangle_culled", "example", "triangle_culled", "exact", "intersection"),
    ("ex-albedo_grey", "example", "albedo_grey", "exact", "lambert"),
    ("ex-shadow_first_light", "example", "shadow_first_light", "exact", "shadows"),
    ("ex-shadow_unit_tmax", "example", "shadow_unit_tmax", "exact", "shadows"),
    ("ex-reflect_sign", "example", "reflect_sign", "exact", "mirror"),
    ("ex-mirror_plus_diffuse", "example", "mirror_plus_diffuse", "exact", "mirror"),
    ("ex-refract_normal_unflipped", "example", "refract_normal_unflipped", "exact", "refraction"),
    ("ex-fresnel_swapped", "example", "fresnel_swapped", "exact", "fresnel"),
    ("ex-tir_refracts", "example", "tir_refracts", "exact", "tir"),
    ("ex-depth_background", "example", "depth_background", "exact", "depth"),
    ("ex-jitter_shared", "example", "jitter_shared", "statistical", "sampling"),
    ("ex-gamma_22", "example", "gamma_22", "exact", "encoding"),
    ("ex-clamp_output", "example", "clamp_output", "exact", "encoding"),
    # The third set: written, with the step each breaks, after the rules' second round, and gated once.
    ("ex-pixel_y_offset", "example", "pixel_y_offset", "exact", "camera"),
    ("ex-rect_v_ignored", "example", "rect_v_ignored", "exact", "intersection"),
    ("ex-sphere_radius_squared", "example", "sphere_radius_squared", "exact", "intersection"),
    ("ex-checker_scale_double", "example", "checker_scale_double", "exact", "lambert"),
    ("ex-ambient_squared", "example", "ambient_squared", "exact", "ambient"),
    ("ex-shadow_ignores_spheres", "example", "shadow_ignores_spheres", "exact", "shadows"),
    ("ex-reflect_about_up", "example", "reflect_about_up", "exact", "mirror"),
    ("ex-refract_cos_signed", "example", "refract_cos_signed", "exact", "refraction"),
    ("ex-fresnel_rp_only", "example", "fresnel_rp_only", "exact", "fresnel"),
    ("ex-tir_early", "example", "tir_early", "exact", "tir"),
    ("ex-depth_mirror_only", "example", "depth_mirror_only", "exact", "depth"),
    ("ex-centers_jittered", "example", "centers_jittered", "exact", "sampling"),
    ("ex-jitter_one_stratum", "example", "jitter_one_stratum", "statistical", "sampling"),
    ("ex-luma_only", "example", "luma_only", "exact", "encoding"),
    # The fourth set: written, with the step each breaks, after the rules' third round, and gated once.
    ("ex-eye_shifted", "example", "eye_shifted", "exact", "camera"),
    ("ex-rect_u_half", "example", "rect_u_half", "exact", "intersection"),
    ("ex-albedo_squared", "example", "albedo_squared", "exact", "lambert"),
    ("ex-shadow_light_offset", "example", "shadow_light_offset", "exact", "shadows"),
    ("ex-mirror_reflectance_half", "example", "mirror_reflectance_half", "exact", "mirror"),
    ("ex-refract_eta_squared", "example", "refract_eta_squared", "exact", "refraction"),
    ("ex-fresnel_no_square", "example", "fresnel_no_square", "exact", "fresnel"),
    ("ex-depth_off_by_two", "example", "depth_off_by_two", "exact", "depth"),
    ("ex-jitter_x_only", "example", "jitter_x_only", "statistical", "sampling"),
    ("ex-gamma_18", "example", "gamma_18", "exact", "encoding"),
    ("ex-ambient_times_two", "example", "ambient_times_two", "exact", "ambient"),
]
SETS = (0, 42, 62, 76)  # where each set begins: the first, the second, the third, the fourth
HELD_BACK = {f[0] for f in FAULTS[SETS[-1]:]}
# The table's route in `make test` (tests/test_diagnosis.py): the core in both modes and the example in exact
# mode, one fault held back. (The example's statistical route: a minute of NumPy at 16 spp over ten scenes,
# run by test_external.py's worked example and single-scene faults; its faults in the table are test-all's.)
SAMPLE = {"core-fresnel_cos_i", "core-half_stratum", "ex-mirror_reflectance_half"}


def command(where: str, fault: str) -> str:
    return (CORE if where == "core" else EXAMPLE) + f" --fault {fault}"


def pattern(mode: str) -> str:
    return "centers" if mode == "exact" else "jittered"

# Faults the gate cannot see through the documented route: they move no pixel mean beyond the noise the
# statistical test allows (tests/test_sampler.py catches them in the sample points themselves).
UNSEEN = {
    "core-correlated_jitter": "correlated axes keep every pixel's mean unbiased; tests/test_sampler.py fails it",
    "ex-no_eta2": "with the camera and the lights outside closed glass, entering's 1 / eta^2 and leaving's eta^2 "
                  "cancel on every path of the canonical scenes",
    "ex-jitter_shared": "the same offsets in every pixel leave each pixel a stratified, unbiased estimate: only the "
                        "pixels' correlation shows it, which no per-pixel test sees (tests/test_sampler.py holds the "
                        "built-in tracer's sequences apart, FAULT_SHARED_SEQUENCE)",
}
# Faults the diagnosis names wrongly today, each with the step it gives: kept visible (the test is strict
# about them too, so a fix is noticed).
MISNAMED: dict[str, str | None] = {
    # Triangles hit from the front only: every ray inside the glass prism leaves it unbent, as light past the
    # critical angle does when TIR is skipped. glass_prism is the one canonical scene with that glass, and
    # there the two faults give the same picture.
    "ex-triangle_culled": "tir",
    # Every sample in the first quarter of the pixel: in a mean over jittered samples that is the picture moved
    # by 3/8 pixel, as a camera shifted by as much would move it.
    "ex-jitter_one_stratum": "camera",
}


def run_one(fault, out_root: Path, env=None):
    """Gates one planted fault through ``python -m reports`` (every canonical scene): its results.json."""
    import json
    import os
    import subprocess
    name, where, flag, mode, step = fault
    out = out_root / name
    subprocess.run([PY, "-m", "reports", "--out", str(out), "--path-spp", "0", "--no-sweeps", "--pattern", pattern(mode),
                    "--label", "fault", "--tracer-cmd", command(where, flag)], cwd=ROOT, capture_output=True,
                   text=True, timeout=1800, env={**os.environ, **(env or {})})
    return json.loads((out / "results.json").read_text())


def table(out_root: Path, workers: int = 2, only=None, env=None) -> list[dict]:
    """Every fault gated and diagnosed: one row each (name, step wanted, step named, failing scenes, headline)."""
    from concurrent.futures import ThreadPoolExecutor
    todo = [f for f in FAULTS if only is None or f[0] in only]
    with ThreadPoolExecutor(workers) as ex:
        results = list(ex.map(lambda f: run_one(f, out_root, env), todo))
    rows = []
    for f, r in zip(todo, results):
        d = r.get("diagnosis") or {}
        rows.append({"name": f[0], "where": f[1], "mode": f[3], "want": f[4], "got": d.get("step"),
                     "held_back": f[0] in HELD_BACK, "headline": d.get("headline"),
                     "failing": [s["name"] for s in r["scenes"] if not s["passed"]]})
    return rows


if __name__ == "__main__":  # python tests/faults.py OUT_DIR: the table, as markdown
    import argparse
    ap = argparse.ArgumentParser(description="Gate every planted fault and print the diagnosis table.")
    ap.add_argument("out", type=Path)
    ap.add_argument("--only", nargs="*")
    a = ap.parse_args()
    rows = table(a.out, only=set(a.only) if a.only else None)
    print("| fault | mode | held back | scenes failed | step wanted | headline | right |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['name']} | {r['mode']} | {'yes' if r['held_back'] else ''} | {', '.join(r['failing']) or 'none'} | "
              f"{r['want']} | {r['headline'] or '-'} | {'yes' if r['got'] == r['want'] else 'NO'} |")
    for held in (False, True):
        part = [r for r in rows if r["held_back"] == held]
        print(f"\n{'held back' if held else 'design'}: {sum(r['got'] == r['want'] for r in part)} of {len(part)} right")
