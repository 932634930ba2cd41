"""The one evaluation the tests and the report share: a candidate image against a stored reference.

``evaluate(...) -> Verdict``. Two modes:
- ``exact``: the candidate traced the scene's own deterministic sub-pixel centres (the built-in tracer,
  or any tracer using the same points), compared with the exact reference pixel by pixel at
  floating-point tolerance; edge-grazing pixels are counted, bounded and shown.
- ``statistical``: any candidate (jittered, any spp) against the converged reference: per-pixel Welch
  t-test (z-test when the candidate has no variance), Sidak-corrected, 99.75 % of pixels must pass, per
  image and per region, plus a per-region bias test on the mean.

Every check is computed per effect region (``reference.regions``, from the reference's AOVs), so a
failure reads "refraction: relative_mse 0.03 > 0.0002"; and, where the candidate brings them, per image
component (the radiance split by the first specular event of each path: direct, via reflection, via
refraction), so that it also reads "refraction component: relative_mse 0.03 > 1e-06": the effect whose
light is wrong, where a region (glass pixels are both reflection and refraction) cannot say.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import evidence as E
from . import metrics as M
from . import regions as R
from . import stats as S
from .store import Reference
from .thresholds import GATE_FILE, expected_difference, thresholds

__all__ = ["GATE_FILE", "expected_difference", "thresholds", "Candidate", "Verdict", "evaluate"]

REPORTED = ("mae", "rmse", "relative_mse", "psnr", "ssim", "flip", "max_error", "p99_error", "fraction_over")
DIFF_SCALE = 16  # difference maps show |test - reference| x 16, as Blender's render report does
COMPONENTS = ("direct", "reflection", "refraction")  # tracer.COMPONENTS, reference.integrator.COMPONENTS
COMPONENT_METRICS = ("mae", "rmse", "relative_mse", "max_error")


def component_region(name: str) -> str:
    """How a component's checks are named: 'refraction component'."""
    return f"{name} component"


@dataclass
class Candidate:
    """An image under test and what is known about it."""

    image: np.ndarray
    spp: int = 1
    pattern: str = "centers"
    variance: np.ndarray | None = None  # variance of each pixel's mean; None when the tracer gives none
    aovs: dict | None = None  # tracer's own masks (occluded, reflection, refraction) if it has them
    seconds: float | None = None
    rays_per_second: float | None = None
    label: str = "tracer"
    # The image's components (COMPONENTS -> H x W x 3, adding up to the image) and the variance of each
    # one's mean, when the tracer gives them; None otherwise (the component checks are then skipped).
    components: dict | None = None
    component_variance: dict | None = None


@dataclass
class Check:
    region: str
    metric: str
    value: float
    threshold: float
    op: str  # "<=" or ">="
    passed: bool

    @property
    def component(self) -> str | None:
        """The image component this check is about ('refraction'), or None for a region's check."""
        return self.region[:-len(" component")] if self.region.endswith(" component") else None

    def __str__(self) -> str:
        rel = ">" if self.op == "<=" else "<"
        verdict = "ok" if self.passed else "FAIL"
        return f"{self.region}: {self.metric} {self.value:.4g} {rel if not self.passed else self.op} {self.threshold:.4g} {verdict}"


@dataclass
class Verdict:
    scene: str
    mode: str
    passed: bool
    checks: list[Check]
    regions: dict[str, dict]  # name -> {"pixels": n, "metrics": {...}}
    summary: dict
    artifacts: dict[str, str] = field(default_factory=dict)
    components: dict[str, dict] = field(default_factory=dict)  # name -> {"metrics": {...}} where compared
    worst_pixels: dict[str, list] = field(default_factory=dict)  # failing check's region -> [[x, y], ...]
    candidate: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)

    @property
    def failures(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    @property
    def worst(self) -> Check | None:
        """The failing check furthest from its threshold, else the closest passing one."""
        def margin(c: Check) -> float:
            if c.threshold == 0:
                return c.value
            return c.value / c.threshold if c.op == "<=" else (c.threshold / max(c.value, 1e-12))
        # A failing component names the effect whose light is wrong, which a region cannot (glass pixels are
        # in both the reflection and the refraction region): it leads when there is one.
        pool = [c for c in self.failures if c.component] or self.failures or self.checks
        return max(pool, key=margin) if pool else None

    def diagnosis(self):
        """The step of the lecture most likely wrong (reference/diagnosis.py)."""
        from .diagnosis import diagnose_verdict
        return diagnose_verdict(self.to_dict())

    def message(self) -> str:
        lines = [f"{self.scene} ({self.mode}): {'passed' if self.passed else 'FAILED'}"]
        if not self.passed:
            d = self.diagnosis()
            lines[0] += f": {d.headline}"
            lines += [f"  {e}" for e in d.evidence]
        wrong = sorted({c.component for c in self.failures if c.component})
        if wrong:
            lines.append(f"  light that is wrong: {', '.join(wrong)} component{'s' if len(wrong) > 1 else ''}")
        lines += [f"  {c}" for c in (self.failures or [])]
        if self.artifacts:
            lines.append("  artifacts: " + ", ".join(f"{k}={v}" for k, v in sorted(self.artifacts.items())
                                                     if k in ("candidate_exr", "reference_exr", "diff_png",
                                                              "fail_png", "diff_exr", "fail_exr")))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["failures"] = [str(c) for c in self.failures]
        w = self.worst
        d["worst"] = asdict(w) if w else None
        return jsonable(d)


def jsonable(x):
    """Plain JSON data: numpy scalars as Python numbers, NaN as null, infinities as "inf" and "-inf"."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if np.isfinite(x) else (None if np.isnan(x) else ("inf" if x > 0 else "-inf"))
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def evaluate(scene, candidate: Candidate, reference: Reference, *, mode: str = "exact",
             limits: dict | None = None, artifacts_dir: Path | None = None,
             artifacts_when: str = "always", perceptual: bool = True) -> Verdict:
    """Compares ``candidate`` with ``reference`` for ``scene`` and returns the Verdict (plain data). With
    ``artifacts_dir``, the images of the comparison are written there: always, or (``artifacts_when=
    "failing"``) only when the verdict fails. ``perceptual=False`` leaves SSIM and FLIP out of the regions'
    metrics: the report shows them, no check reads them, and they are a third of the time a verdict takes."""
    if mode not in ("exact", "statistical"):
        raise ValueError(f"mode must be 'exact' or 'statistical', not {mode!r}")
    if artifacts_when not in ("always", "failing"):
        raise ValueError(f"artifacts_when must be 'always' or 'failing', not {artifacts_when!r}")
    t = limits or thresholds(scene.name, mode)
    ref_img = reference.exact if mode == "exact" else reference.converged
    if ref_img is None:
        raise ValueError(f"{scene.name}: the reference has no {mode} image loaded")
    img = candidate.image
    compared = M.Comparison(ref_img, img, names=(f"{scene.name} reference", f"{scene.name} {candidate.label} image"))
    if candidate.variance is not None and not np.isfinite(candidate.variance).all():
        # an infinite variance would make every pixel pass the t-test
        raise M.MetricInputError(f"{scene.name} {candidate.label} variance has "
                                 f"{int((~np.isfinite(candidate.variance)).any(-1).sum())} non-finite pixels")
    masks = R.regions(reference.aovs, len(scene.lights))
    # both maps once per image, then averaged per region
    flip_map, ssim_map = (compared.flip_map(), compared.ssim_map()) if perceptual else (None, None)
    reported = REPORTED if perceptual else tuple(k for k in REPORTED if k not in ("ssim", "flip"))
    checks: list[Check] = []
    region_data: dict[str, dict] = {}
    edges = masks["edges"]
    summary: dict = {"mode": mode}

    if mode == "exact":
        if reference.conditioning is None:
            raise ValueError(f"{scene.name}: the exact reference has no conditioning mask loaded")
        cond = reference.conditioning
        ill = cond.ill
        tol = t["atol"] + t["rtol"] * np.abs(ref_img)
        differs = (compared.abs > tol).any(axis=-1)
        # A pixel mismatches when its value lies outside the range that the reference took under the
        # choices a correct tracer may make (reference/conditioning.py), beyond the tolerance: a value one
        # of them gives, computed in another precision, is fine.
        bad = cond.outside("image", img, ref_img, t["atol"], t["rtol"])
        well_bad = bad & ~ill
        ill_bad = bad & ill
        n_px = bad.size
        summary.update(mismatched_pixels=int(bad.sum()), mismatched_fraction=float(bad.mean()),
                       mismatched_well_conditioned=int(well_bad.sum()),
                       mismatched_ill_conditioned=int(ill_bad.sum()),
                       mismatched_ill_conditioned_share=float(ill_bad.sum() / max(1, int(ill.sum()))),
                       differing_pixels=int(differs.sum()), differing_ill_conditioned=int((differs & ill).sum()),
                       ill_conditioned_pixels=int(ill.sum()), ill_conditioned_fraction=float(ill.mean()),
                       ill_conditioned_by_cause={c: int(getattr(cond, c).sum()) for c in ("offset", "edge", "cutoff")},
                       smooth_pixels=int((cond.smooth & ~ill).sum()),
                       mismatched_on_edges=int((bad & edges).sum()))
        # Well-conditioned pixels must agree; the ill-conditioned ones (reference.conditioning) that do not
        # (a tracer's samples may follow different choices, a mix no single render shows) are counted and
        # bounded. The mask's own size is a property of the reference, not of the tracer: it is reported
        # here and held to its cap where references are made (tests/test_reference.py).
        frac = float(well_bad.sum() / n_px)
        checks.append(Check("image", "mismatch_fraction", frac, t["max_mismatch_fraction"], "<=",
                            frac <= t["max_mismatch_fraction"]))
        # A share of the mask, not of the image: the mask grows with the spp (more samples near an edge) and
        # with what a scene shows through mirrors and glass, and so do the pixels a mix of choices moves.
        ill_share = float(ill_bad.sum() / max(1, int(ill.sum())))
        checks.append(Check("image", "ill_conditioned_mismatch_share", ill_share,
                            t["max_ill_conditioned_mismatch_share"], "<=",
                            ill_share <= t["max_ill_conditioned_mismatch_share"]))
        fail_map = well_bad
    else:
        ref_var = reference.converged_variance
        # The reference knows each pixel's per-sample variance far better than a few candidate samples
        # do: 16 samples can all miss a small bright sliver and report ~0 variance. Its i.i.d. variance at
        # the candidate's spp is a floor for the candidate's own estimate (more conservative, never less).
        floor_var = reference.sample_variance / max(1, candidate.spp)
        pt, cand_var = _pixel_test("image", img, candidate.variance, floor_var, ref_img, ref_var, candidate,
                                   reference, t["alpha"])
        cond = reference.conditioning
        # The pixels the exact reference marks ill-conditioned depend on a choice a correct tracer may make
        # (reference/conditioning.py): their expected value does too (glass_prism with a t_min of 1e-4 along
        # the ray: the refracted light's mean moves by more than 1024 samples' noise). They are left out of
        # the pass fractions and bias tests, as exact mode leaves them out of its agreement. The smooth
        # pixels stay in, judged beyond their range (_pixel_test).
        # Only the choices count here (the ray-start rule, the cutoff): where on an edge a sample falls is
        # no choice for jittered samples, which land on an edge with probability 0.
        # So are the pixels where some of the converged reference's own samples have a ray that a t_min along
        # the ray skips (integrator.NEAR_T): at the edges of glass, a strip a t_min wide that the exact
        # centres mostly miss (glass_prism, a t_min of 1e-3: the centres' probe covers 26 of the 217 pixels
        # where 4 jittered samples fail).
        ill = (cond.offset | cond.cutoff) if cond is not None else np.zeros(img.shape[:2], bool)
        if reference.converged_near is not None:
            ill = ill | (reference.converged_near > 0)
        gated_px = ~ill
        # A region's mean may move by as much as those choices move its pixels at the exact centres, on
        # average (glass_prism with a fixed 1e-3 offset: the refracted light's mean by -1.0e-4, where the
        # choices move it by 4.8e-4 on average): the bias test asks only about the excess.
        moves = (ill | cond.smooth) if cond is not None else ill
        reach = {p: np.where(moves, np.maximum(-cond.below[p], cond.above[p]).mean(-1), 0.0)
                 for p in cond.below} if cond is not None else {}
        summary.update(test=pt.test, alpha_pixel=pt.alpha_pixel, pass_fraction=pt.pass_fraction(gated_px),
                       failed_pixels=int((~pt.passed & gated_px).sum()), ill_conditioned_pixels=int(ill.sum()))
        checks.append(Check("image", "pass_fraction", pt.pass_fraction(gated_px), t["min_pass_fraction"], ">=",
                            bool(pt.pass_fraction(gated_px) >= t["min_pass_fraction"])))
        fail_map = ~pt.passed & gated_px
        gated = [n for n in masks if n not in ("image", "edges") and masks[n].any()]
        bias_alpha = S.sidak(t["bias_alpha"], len(gated) + 1)
        biases = S.BiasMaps(img, cand_var, ref_img, ref_var)

    beyond = None
    for name in R.ORDER + tuple(k for k in masks if k not in R.ORDER):
        if name not in masks:
            continue
        m = masks[name]
        n = int(m.sum())
        entry = {"pixels": n, "metrics": compared.metrics(reported, m, flip_map=flip_map, ssim_map=ssim_map)
                 if n else {}}
        region_data[name] = entry
        if n == 0 or name == "edges":
            continue

        def lim(key, region=name):  # a scene may override one region's threshold (gate.toml explains each)
            return t.get("regions", {}).get(region, {}).get(key, t[key])

        if mode == "exact":
            inner = m & ~ill
            if not inner.any():
                continue
            frac = float(fail_map[inner].mean())
            # judged by what lies beyond each pixel's range: a smooth pixel (reference.conditioning) moves
            # legitimately inside it
            if beyond is None:  # what lies beyond each pixel's range, for every region at once
                beyond = M.Comparison(ref_img, cond.beyond("image", img, ref_img))
            rel = beyond.metrics(("relative_mse",), inner)["relative_mse"]
            entry["metrics"]["mismatch_fraction"] = frac
            entry["metrics"]["relative_mse_inner"] = rel
            if name != "image":
                checks.append(Check(name, "mismatch_fraction", frac, lim("region_mismatch_fraction"), "<=",
                                    frac <= lim("region_mismatch_fraction")))
            checks.append(Check(name, "relative_mse", rel, lim("region_relative_mse"), "<=",
                                rel <= lim("region_relative_mse")))
        else:
            pf = pt.pass_fraction(m & gated_px) if (m & gated_px).any() else 1.0
            entry["metrics"]["pass_fraction"] = pf
            b = biases.test(m, float(reach["image"][m].mean()) if "image" in reach else 0.0)
            entry["metrics"].update(bias=b.mean_difference, bias_z=b.z, bias_p=b.p)
            if name != "image" and int((m & gated_px).sum()) >= t["min_region_pixels"]:
                checks.append(Check(name, "pass_fraction", pf, lim("min_pass_fraction"), ">=",
                                    pf >= lim("min_pass_fraction")))
            checks.append(Check(name, "bias_p", b.p, bias_alpha, ">=", b.p >= bias_alpha))

    comp_fail: dict = {}
    components = _component_checks(scene, candidate, reference, mode, t, checks, summary, ill,
                                   n_gated=None if mode == "exact" else len(gated) + 1, fail_maps=comp_fail)
    passed = all(c.passed for c in checks)
    # How it fails (reference/evidence.py): what the diagnosis reasons over, which a passing verdict has no use for.
    summary["evidence"] = None if passed else E.gather(
        scene, img, ref_img, masks, bad if mode == "exact" else fail_map, reference.aovs, candidate.components,
        _reference_components(reference, mode), comp_fail)
    summary["scene"] = scene_features(scene)
    # For each failing check, the pixels that fail it worst (largest error first): what explain is run on.
    err = compared.pixel_error
    worst_pixels: dict[str, list] = {}
    for c in checks:
        if c.passed or c.region in worst_pixels:
            continue
        if c.component is not None and c.component in comp_fail:
            fm, e = comp_fail[c.component]
        elif c.metric == "ill_conditioned_mismatch_share":  # its pixels are the mask's, outside their range
            fm, e = bad & ill, err
        elif c.region in masks:
            fm, e = fail_map & masks[c.region], err
        else:
            continue
        worst_pixels[c.region] = top_pixels(fm, e, WORST_PIXELS)

    # Shadow agreement when the candidate brings its own masks.
    if candidate.aovs is not None and "occluded" in candidate.aovs:
        for name, key in (("shadow", "occluded"), ("reflection", "reflection"), ("refraction", "refraction")):
            if name in masks and key in candidate.aovs:
                region_data[name]["metrics"]["iou"] = R.iou(masks[name], np.asarray(candidate.aovs[key]) > 0)

    verdict = Verdict(scene=scene.name, mode=mode, passed=passed, checks=checks, regions=region_data,
                      summary=summary, components=components, worst_pixels=worst_pixels,
                      candidate={"label": candidate.label, "spp": candidate.spp, "pattern": candidate.pattern,
                                 "seconds": candidate.seconds, "rays_per_second": candidate.rays_per_second,
                                 "has_variance": candidate.variance is not None,
                                 "has_components": candidate.components is not None},
                      reference={"key": reference.key, **{k: reference.meta.get(k) for k in
                                 ("mitsuba", "drjit", "variant", "created", "scene_digest")},
                                 "spp": reference.meta["images"]["exact" if mode == "exact" else "converged"]["spp"]})
    if artifacts_dir is not None and (artifacts_when == "always" or not passed):
        if flip_map is None:
            flip_map = compared.flip_map()
        verdict.artifacts = write_artifacts(Path(artifacts_dir), img, ref_img, fail_map, flip_map, masks,
                                            reference.conditioning if mode == "exact" else None,
                                            bad if mode == "exact" else None)
        verdict.artifacts.update(write_component_artifacts(Path(artifacts_dir), candidate, reference, mode))
    return verdict


def scene_features(scene) -> dict:
    """What a scene contains, for reasoning over which scenes fail (reference/diagnosis.py)."""
    kinds = {scene.material_of(s).kind for s in scene.shapes}
    return {"shapes": sorted({s.kind for s in scene.shapes}), "materials": sorted(kinds),
            "ambient": bool(max(scene.render.ambient) > 0), "max_depth": scene.render.max_depth,
            "lights": sorted({l.kind for l in scene.lights}), "n_lights": len(scene.lights),
            "glass_shapes": sorted({s.kind for s in scene.shapes if scene.material_of(s).kind == "glass"})}


WORST_PIXELS = 4  # per failing check: the handful the report explains


def top_pixels(fail: np.ndarray, error: np.ndarray, n: int) -> list[list[int]]:
    """The n failing pixels of largest error, as [x, y], worst first (ties: row-major order)."""
    ys, xs = np.nonzero(fail)
    if ys.size == 0:
        return []
    order = np.lexsort((np.arange(ys.size), -error[ys, xs]))[:n]
    return [[int(xs[i]), int(ys[i])] for i in order]


def _reference_components(reference: Reference, mode: str) -> dict:
    return reference.components if mode == "exact" else reference.converged_components


def check_components(candidate: Candidate, scene_name: str) -> None:
    """A candidate's components must be the known names, of the image's shape, finite and non-negative."""
    if candidate.components is None:
        return
    for name, a in candidate.components.items():
        if name not in COMPONENTS:
            raise M.MetricInputError(f"{scene_name} {candidate.label}: unknown component {name!r} "
                                     f"(components are {', '.join(COMPONENTS)})")
        if np.shape(a) != candidate.image.shape:
            raise M.MetricInputError(f"{scene_name} {candidate.label} {name} component has shape {np.shape(a)}, "
                                     f"the image {candidate.image.shape}")
        if not np.isfinite(a).all():
            raise M.MetricInputError(f"{scene_name} {candidate.label} {name} component has "
                                     f"{int((~np.isfinite(a)).any(-1).sum())} non-finite pixels")


def _pixel_test(plane, value, own_var, floor_var, ref, ref_var, candidate: Candidate, reference: Reference,
                alpha: float):
    """Statistical mode's per-pixel test of the image or a component (``plane``), and the candidate variance it
    used: Welch's with the candidate's own variance, floored at the reference's per-sample variance at the
    candidate's spp; the z-test against that floor when the candidate gives none.

    Each pixel is tested on what lies beyond the range that the choices move it through, as exact mode judges
    it. A pixel that moves smoothly with the offset (cond.smooth) may move by far more than its noise:
    cornell_box (159, 124), seen through the glass sphere, where a fixed 1e-3 offset along the normal moves
    the refraction by -2.0e-3 (-0.53 %) inside a range of -2.6e-3 to +3.3e-4, and 16 jittered samples at the
    default 1e-4 agree with the reference to 2e-6. The range is measured at the exact centres; a smooth
    pixel's move is a gradient's, about the same anywhere in the pixel (16 jittered samples there move by
    -2.0e-3; the probes at its 4 centres reach -2.6e-3)."""
    cond = reference.conditioning
    tested = cond.beyond(plane, value, ref) if cond is not None else value
    if own_var is not None:
        var = np.maximum(own_var, floor_var)
        return S.pixel_test(tested, var, candidate.spp, ref, ref_var, reference.meta["images"]["converged"]["passes"],
                            alpha=alpha), var
    return S.pixel_test(tested, None, candidate.spp, ref, floor_var + ref_var, reference.converged_spp,
                        alpha=alpha), floor_var


def _component_checks(scene, candidate: Candidate, reference: Reference, mode: str, t: dict, checks: list,
                      summary: dict, ill, n_gated, fail_maps: dict) -> dict:
    """Each component the candidate gives against the reference's, with the image's rules: exact mode
    demands agreement on every well-conditioned pixel; statistical mode a per-pixel test and a bias test.
    The components must also add up to the image."""
    refc = _reference_components(reference, mode)
    if candidate.components is None or not refc:
        return {}
    check_components(candidate, scene.name)
    img = candidate.image.astype(np.float64)
    total = sum(np.asarray(candidate.components.get(c, 0.0), np.float64) for c in COMPONENTS)
    if set(candidate.components) == set(COMPONENTS):
        # float32 components of a float32 image: they add up to a few ulps, far inside the exact tolerance
        off = (np.abs(total - img) > 1e-4 + 1e-3 * np.abs(img)).any(-1)
        frac = float(off.mean())
        checks.append(Check("image", "component_sum_mismatch_fraction", frac, 0.0, "<=", frac <= 0.0))
    out: dict = {}
    names = [c for c in COMPONENTS if c in candidate.components and c in refc]
    alpha_bias = S.sidak(t["bias_alpha"], n_gated + len(names)) if mode == "statistical" else None
    for c in names:
        cand, ref = np.asarray(candidate.components[c], np.float32), refc[c]
        if not (ref.any() or cand.any()):  # nothing of it on either side (no glass in a scene: no refraction)
            continue
        # A component is measured where it has light (on either side): elsewhere it is black on both.
        support = (ref > 0).any(-1) | (cand > 0).any(-1)
        gated_support = support & ~ill if mode == "statistical" else support  # as for the image
        compared = M.Comparison(ref, cand)
        metrics = compared.metrics(COMPONENT_METRICS, support)
        metrics["pixels"] = int(support.sum())
        region = component_region(c)
        err = compared.pixel_error
        if mode == "exact":
            # In the units of its pixel: the image's own tolerance (atol + rtol x |pixel|). Against the
            # component's own value a pixel on the edge of the image's tolerance would fail here and not
            # there (glass_sphere (125, 48) at 16 centres: refraction off by 1.18e-4, 1.17e-4 allowed by its own
            # value, 1.26e-4 by its pixel's; the conditioning probes move it by 1.17e-4).
            bad = reference.conditioning.outside(c, cand, ref, t["atol"], t["rtol"], scale=reference.exact)
            well_bad = bad & ~ill
            inner = support & ~ill
            frac = float(well_bad[inner].mean()) if inner.any() else 0.0
            rel = M.relative_mse(ref, reference.conditioning.beyond(c, cand, ref), mask=inner) if inner.any() else 0.0
            metrics.update(mismatch_fraction=frac, mismatched_well_conditioned=int(well_bad.sum()),
                           relative_mse_inner=rel)
            fail_maps[c] = (well_bad, err)
            checks.append(Check(region, "mismatch_fraction", frac, t["max_mismatch_fraction"], "<=",
                                frac <= t["max_mismatch_fraction"]))
            checks.append(Check(region, "relative_mse", rel, t["region_relative_mse"], "<=",
                                rel <= t["region_relative_mse"]))
        else:
            floor_var = reference.component_sample_variance[c] / max(1, candidate.spp)
            ref_var = reference.converged_component_variance[c]
            cv = (candidate.component_variance or {}).get(c) if candidate.variance is not None else None
            pt, cand_var = _pixel_test(c, cand, cv, floor_var, ref, ref_var, candidate, reference, t["alpha"])
            fail_maps[c] = (~pt.passed & gated_support, err)
            cond = reference.conditioning
            allow = float(np.where(ill | cond.smooth, np.maximum(-cond.below[c], cond.above[c]).mean(-1),
                                   0.0)[support].mean()) if cond is not None and c in cond.below else 0.0
            b = S.region_bias(cand, cand_var, ref, ref_var, support, allow)
            pf = pt.pass_fraction(gated_support) if gated_support.any() else 1.0
            metrics.update(pass_fraction=pf, bias=b.mean_difference, bias_z=b.z, bias_p=b.p)
            if gated_support.sum() >= t["min_region_pixels"]:
                checks.append(Check(region, "pass_fraction", pf, t["min_pass_fraction"], ">=",
                                    bool(pf >= t["min_pass_fraction"])))
            checks.append(Check(region, "bias_p", b.p, alpha_bias, ">=", b.p >= alpha_bias))
        out[c] = {"metrics": metrics}
    summary["components"] = sorted(out)
    return out


def write_component_artifacts(folder: Path, candidate: Candidate, reference: Reference, mode: str) -> dict:
    """Each compared component of both renderers and their difference (x16), as PNG, for the report."""
    from scenes.images import srgb_encode, write_png
    refc = _reference_components(reference, mode)
    out = {}
    if candidate.components is None or not refc:
        return out
    for c in COMPONENTS:
        if c not in candidate.components or c not in refc:
            continue
        cand, ref = np.asarray(candidate.components[c], np.float32), refc[c]
        for key, a in (("candidate", cand), ("reference", ref),
                       ("diff", np.abs(cand.astype(np.float64) - ref).astype(np.float32) * DIFF_SCALE)):
            p = folder / f"component_{c}_{key}.png"
            write_png(p, srgb_encode(a))
            out[f"component_{c}_{key}_png"] = str(p)
    return out


def _heat(x: np.ndarray) -> np.ndarray:
    """A small perceptual-ish colour ramp (black, purple, orange, yellow) for maps in [0, 1]."""
    stops = np.array([[0, 0, 0], [80, 18, 123], [230, 81, 50], [252, 253, 191]], dtype=np.float64)
    x = np.clip(x, 0, 1) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[..., None]
    return (stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)


REGION_COLOURS = {"reflection": (60, 120, 255), "refraction": (0, 210, 210), "shadow": (220, 0, 220),
                  "lit_diffuse": (90, 200, 90), "edges": (255, 220, 0), "background": (40, 40, 40)}


ILL_COLOURS = {"offset": (255, 150, 0), "edge": (0, 170, 255), "both": (200, 120, 255), "smooth": (120, 200, 120)}


def write_artifacts(folder: Path, img, ref, fail_map, flip_map, masks, cond=None, mismatch=None) -> dict[str, str]:
    """Candidate, reference, difference (x16), FLIP, failing pixels and region masks, as EXR and PNG; in
    exact mode also the ill-conditioned layer (orange: offset-sensitive, blue: edge or tie, violet: both;
    green: moves smoothly with the offset, judged in its range, not masked; brighter where the candidate
    mismatches there)."""
    from scenes.images import srgb_encode, write_exr, write_png

    folder.mkdir(parents=True, exist_ok=True)
    out = {}

    def put(key, name, fn, *a):
        p = folder / name
        fn(p, *a)
        out[key] = str(p)

    diff = np.abs(img.astype(np.float64) - ref).astype(np.float32)
    put("candidate_exr", "candidate.exr", write_exr, img)
    put("reference_exr", "reference.exr", write_exr, ref)
    put("diff_exr", "diff.exr", write_exr, diff)
    put("fail_exr", "fail.exr", write_exr, np.repeat(fail_map[..., None].astype(np.float32), 3, -1))
    put("candidate_png", "candidate.png", write_png, srgb_encode(img))
    put("reference_png", "reference.png", write_png, srgb_encode(ref))
    put("diff_png", "diff.png", write_png, srgb_encode(diff * DIFF_SCALE))
    grey = (srgb_encode(ref).mean(-1, keepdims=True) * 0.35).astype(np.uint8).repeat(3, -1)
    grey[fail_map] = (255, 30, 30)
    put("fail_png", "fail.png", write_png, grey)
    put("flip_png", "flip.png", write_png, _heat(flip_map))
    comp = np.full(ref.shape[:2] + (3,), 0, np.uint8)
    for name, colour in REGION_COLOURS.items():
        if name in masks:
            comp[masks[name]] = colour
    put("regions_png", "regions.png", write_png, comp)
    for name, m in masks.items():
        put(f"mask_{name}_png", f"mask_{name}.png", write_png, (m * 255).astype(np.uint8))
    if cond is not None:
        layer = (srgb_encode(ref).mean(-1, keepdims=True) * 0.25).astype(np.uint8).repeat(3, -1)
        cause = cond.offset | cond.cutoff  # the cutoff's few pixels are drawn as offset-sensitive ones
        for key, m in (("offset", cause & ~cond.edge), ("edge", cond.edge & ~cause), ("both", cause & cond.edge),
                       ("smooth", cond.smooth & ~cond.ill)):
            c = np.array(ILL_COLOURS[key], np.float64)
            layer[m & ~mismatch] = (c * 0.45).astype(np.uint8)
            layer[m & mismatch] = c.astype(np.uint8)
        put("ill_png", "ill_conditioned.png", write_png, layer)
    return out


def save(verdict: Verdict, path: Path) -> None:
    Path(path).write_text(json.dumps(verdict.to_dict(), indent=2))
