"""Which step of the lecture is most likely wrong: a diagnosis over all failing checks, per scene and for a run.

A student acts on one line, so the line names a step of the Whitted lecture (STEPS), not the largest
number. The rules reason over the evidence each verdict carries (reference/evidence.py) and over which
scenes fail together:
- an encoding fault moves every pixel by one curve (or swaps channels), background included;
- a camera fault moves silhouettes: the differences are the reference moved (flipped, shifted by a fraction
  of a pixel, zoomed, stretched along one axis), or nothing matches at all, background included; a
  sample-pattern fault moves them by a part of a stratum; an image clipped at 1 is the reference wherever
  the reference is 1 or less;
- a fault in diffuse shading shows in the direct component (the camera ray's own hit): Lambert's terms
  move nearly every lit pixel, ambient moves the shadows of the scenes that have ambient light and no
  other, shadow rays darken some lit pixels or light up shadowed ones; an intersection fault is confined to
  one kind of shape, or to the outlines of one kind (a shape too large or too small), or shows the
  background where a diffuse surface is; a mirror that shades itself is wrong in the direct light of the
  pixels that see it;
- a fault in a specular step leaves the direct component alone: mirror reflection moves the reflection
  component of every mirror scene; the depth limit only where trees are deep, black where one ends too
  soon; total internal reflection the light inside glass only, where it can happen (never in a sphere);
  refraction changes the refracted picture itself; Fresnel only its weights, the reflected and refracted
  light moving in opposite senses, no refracted ray lost. A glass fault seen in glass spheres alone, with
  glass of another shape right, is the sphere's intersection from inside.
Each diagnosis says its step, a sentence of what points there, and the evidence lines under it.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field

STEPS = {
    "camera": "camera and ray generation",
    "intersection": "intersection",
    "lambert": "Lambert shading (cosine, falloff, albedo, checker)",
    "ambient": "ambient light",
    "shadows": "shadow rays",
    "mirror": "mirror reflection",
    "refraction": "refraction (Snell's law, the eta^2 radiance scaling)",
    "fresnel": "the Fresnel term",
    "tir": "total internal reflection",
    "depth": "the depth limit",
    "sampling": "the sample pattern",
    "encoding": "output encoding and channels",
}


@dataclass
class Diagnosis:
    step: str | None  # a key of STEPS; None when nothing fails
    why: str  # one sentence: what points to that step
    evidence: list[str] = field(default_factory=list)  # the facts under it, most telling first
    scenes: list[str] = field(default_factory=list)  # where it was seen (a run's diagnosis)

    @property
    def headline(self) -> str:
        if self.step is None:
            return self.why
        return f"most likely wrong: {STEPS[self.step]}: {self.why}"

    def to_dict(self) -> dict:
        return {**asdict(self), "headline": self.headline, "step_title": STEPS.get(self.step)}


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %" if x >= 0.01 else f"{100 * x:.2g} %"


def _sign(b: float) -> str:
    return "too bright" if b > 0 else "too dark"


def _failing(v: dict) -> set[str]:
    return {c["region"] for c in v["checks"] if not c["passed"]}


def _comp(ev: dict, name: str, failed: set[str]) -> dict | None:
    """A component's evidence when one of its checks failed."""
    c = ev.get("components", {}).get(name)
    return c if c is not None and f"{name} component" in failed else None


def _region(ev: dict, *names) -> dict | None:
    """The first of ``names`` that the image has (shadow regions: the union's evidence is not kept, the
    largest light's is taken)."""
    regions = ev.get("regions", {})
    for n in names:
        if n == "shadow":
            sh = [r for k, r in regions.items() if k.startswith("shadow")]
            if sh:
                return max(sh, key=lambda r: r["pixels"] * max(r["failing"], 1e-9))
        elif n in regions:
            return regions[n]
    return None


def _half_stratum(move: str | None, spp: int, mode: str) -> bool:
    """Is a registration's best move (evidence.registration) the sample points off by half a stratum?"""
    k = max(1, round(spp ** 0.5))
    half = f"{0.5 / k:g}"
    return mode == "exact" and k > 1 and move in (f"shift (+{half}, +{half}) pixel", f"shift (-{half}, -{half}) pixel")


def _shift_says(ev: dict, spp: int) -> tuple[str, str] | None:
    """camera or sampling, when the failing pixels are the reference moved by a fraction of a pixel."""
    s = ev.get("shift")
    if not s or s["explained"] < 0.5:
        return None
    d = (s["dx"] ** 2 + s["dy"] ** 2) ** 0.5
    k = max(1, round(spp ** 0.5))
    if abs(s["scale"]) * 100 > 0.1:  # a zoom: 0.1 pixel at 100 pixels from the centre
        return "camera", f"the picture is scaled about its centre by {1 + s['scale']:.4f} (the field of view)"
    if k > 1 and abs(d - 0.5 / k) < 0.3 / k and d < 0.45:
        return "sampling", (f"the picture is moved by {d:.3f} pixel, half a stratum at {k} x {k} samples: the "
                            f"sample points sit off the strata's centres")
    return "camera", f"the picture is moved by ({s['dx']:+.2f}, {s['dy']:+.2f}) pixel: the camera rays start from the wrong raster points"


def diagnose_verdict(v: dict) -> Diagnosis:
    """The step most likely wrong for one scene in one mode (a Verdict.to_dict())."""
    if v.get("passed"):
        return Diagnosis(None, "passes")
    if v.get("error"):
        return Diagnosis(None, f"the tracer failed: {v['error']}")
    ev = v["summary"].get("evidence", {})
    failed = _failing(v)
    spp = v.get("candidate", {}).get("spp", 1)
    mode = v.get("mode", "exact")
    lines: list[str] = []
    regions = ev.get("regions", {})
    for name, r in sorted(regions.items(), key=lambda kv: -kv[1]["failing"]):
        if r["failing"] > 0 and name != "image":
            lines.append(f"{name}: {_pct(r['failing'])} of its {r['pixels']} pixels fail, "
                         f"{_sign(r['failing_bias'])} there ({r['failing_bias']:+.1%})")
    for name, c in ev.get("components", {}).items():
        if f"{name} component" in failed:
            lines.append(f"{name} component: {_pct(c['failing'])} of its pixels fail, {_sign(c['bias'])} "
                         f"({c['bias']:+.1%}), correlation with the reference {c['corr']:.3f}")

    def out(step, why):
        return Diagnosis(step, why, lines[:6])

    enc = ev.get("encoding", {})
    if enc.get("srgb"):
        return out("encoding", "the image looks sRGB-encoded (gamma applied); write linear radiance")
    if enc.get("channels"):
        return out("encoding", f"the channels are in the wrong order (it matches with channels {enc['channels']})")
    if enc.get("grey"):
        return out("encoding", "every pixel is grey (R = G = B) where the reference has colour: one channel written "
                               "into all three")
    clip = enc.get("clipped")
    if clip and clip["at_one"] > 0.9 and clip["rest"] < 0.05:
        return out("encoding", f"every pixel brighter than 1 in the reference is 1 ({clip['over']} pixels), the rest "
                               f"right: the image is clipped; an EXR holds radiance of any size")
    curve = enc.get("curve")
    bg = regions.get("background")
    image = regions.get("image", {"failing": 0})
    if curve and curve["residual"] < 0.02 and image["failing"] > 0.5 and (abs(curve["gamma"] - 1) > 0.03
                                                                          or abs(curve["gain"] - 1) > 0.02):
        return out("encoding", f"every pixel is the reference under one curve (gain {curve['gain']:.3f}, "
                               f"exponent {curve['gamma']:.3f}), the background too")
    reg = ev.get("registration")
    if reg and reg["ratio"] < 0.5 and reg["move"]:
        k = max(1, round(spp ** 0.5))
        if _half_stratum(reg["move"], spp, mode):
            return out("sampling", f"the image is the reference moved by half a stratum ({reg['move']} at {k} x {k} "
                                   f"samples, {reg['ratio']:.0%} of the error left): the sample points sit off the "
                                   f"strata's centres")
        return out("camera", f"the image is the reference under one move of the whole picture ({reg['move']}: "
                             f"{reg['ratio']:.0%} of the error left): the camera's rays")
    if bg and bg["failing"] > 0.2 and image["failing"] > 0.3 and not ev.get("components", {}).get("direct", {}).get("corr", 0) > 0.9:
        return out("camera", "nothing is where it should be, the background included: the camera's rays go elsewhere")
    through = ev.get("background_through")
    if through is not None and through > 0.5:
        return out("intersection", f"where the reference sees a surface, {_pct(through)} of the failing pixels show "
                                   f"the background's own colour: the camera rays miss surfaces that are there")
    ol = ev.get("outlines")
    if ol and ol["share"] > 0.8:
        wide = {k: o for k, o in ol["kinds"].items() if o["pixels"] >= 50}
        worst = max(wide, key=lambda k: wide[k]["failing_pixels"], default=None)
        # A count, not a share: a rectangle too wide may show at a few pixels of its long outline.
        if worst and wide[worst]["failing_pixels"] >= 10 and wide[worst]["failing_pixels"] > 0.9 * sum(
                o["failing_pixels"] for o in wide.values()) and len(wide) > 1 and not (reg and reg["ratio"] < 0.8):
            return out("intersection", f"the failing pixels lie on the outlines of the {worst}s "
                                       f"({_pct(wide[worst]['failing'])} of them fail), other shapes' outlines are "
                                       f"right: the {worst}s are hit where they are not, or missed where they are")
    d, rf, rr = (_comp(ev, c, failed) for c in ("direct", "reflection", "refraction"))
    has_comps = bool(ev.get("components"))
    lit, sh, edges = _region(ev, "lit_diffuse"), _region(ev, "shadow"), _region(ev, "edges")
    scene = v["summary"].get("scene", {})
    materials = set(scene.get("materials", []))

    # Silhouettes moved: failing pixels on edges far more than inside.
    interior = max((r["failing"] for n, r in regions.items() if n not in ("edges", "image", "background")), default=0)
    if edges and edges["failing"] > 0.05 and edges["failing"] > 3 * interior:
        said = _shift_says(ev, spp)
        if said:
            return out(*said)
    if mode == "statistical" and edges and image["failing"] > 0:
        on_edges = edges["failing"] * edges["pixels"] / max(image["failing"] * image["pixels"], 1)
        if on_edges > 0.5 and (not lit or lit["failing"] < 0.01):
            return out("sampling", f"{_pct(min(on_edges, 1))} of the failing pixels sit on edges, where the "
                                   f"sample points decide: they are not spread uniformly over the pixel")
    if mode == "statistical" and all(c.endswith("bias_p") for c in (f"{c['region']} {c['metric']}"
                                                                      for c in v["checks"] if not c["passed"])) \
            and max((r["failing"] for r in regions.values()), default=0) < 0.001:
        worst = min((c for c in v["checks"] if not c["passed"]), key=lambda c: c["value"])
        return out("sampling", f"only the means are off ({worst['region']}: a bias no pixel shows on its own): the "
                               f"samples are not spread uniformly over each pixel")
    if has_comps and d is None and (rf or rr):
        return _specular(rf, rr, materials, out)
    if not has_comps:  # regions only
        refl, refr = _region(ev, "reflection"), _region(ev, "refraction")
        diffuse_bad = (lit and lit["failing"] > 0.01) or (sh and sh["failing"] > 0.01)
        if not diffuse_bad and (refl and refl["failing"] > 0 or refr and refr["failing"] > 0):
            return _specular(refl if "reflection" in failed else None, refr if "refraction" in failed else None,
                             materials, out)
    if sh and sh["failing"] > 0.2 and sh["failing_bias"] > 0 and (not lit or lit["failing"] < 0.05):
        if scene.get("ambient") and sh["failing_bias"] < 0:
            return out("ambient", "only shadowed pixels fail, too dark: where ambient light is all there is")
        return out("shadows", "shadowed pixels are lit: the shadow rays miss their occluders")
    # The camera ray's own hit is wrong: intersection or diffuse shading.
    hits = ev.get("first_hit", {})
    mir = hits.get("mirror")
    if d is not None and mir and mir["pixels"] >= 50 and mir["failing"] > 0.3 and all(
            hits.get(m, {"failing": 0})["failing"] < 0.01 for m in ("diffuse", "checker")):
        return out("mirror", f"pixels that see a mirror first are wrong in the camera ray's own light "
                             f"({_pct(mir['failing'])} of them), diffuse surfaces right: a mirror adds no light of "
                             f"its own, only what it reflects")
    kinds = {k: h for k, h in hits.items() if k in ("sphere", "rectangle", "mesh") and h["pixels"] >= 50}
    bad_kinds = [k for k, h in kinds.items() if h["failing"] > 0.05]
    if len(kinds) > 1 and len(bad_kinds) == 1 and all(h["failing"] < 0.01 for k, h in kinds.items() if k != bad_kinds[0]):
        k = bad_kinds[0]
        if not (k == "rectangle" and "checker" in hits and hits["checker"]["failing"] > 0.05
                and hits.get("diffuse", {"failing": 0})["failing"] < 0.01):
            return out("intersection", f"only pixels that see a {k} first fail ({_pct(kinds[k]['failing'])} of "
                                       f"them); other shapes are right")
    plain = hits.get("diffuse", {"failing": 0, "pixels": 0})
    if mode == "exact" and lit and lit["failing"] > 0.1 and abs(lit["failing_bias"]) < 0.01 \
            and (d is None or d["corr"] > 0.98) and not (reg and reg["ratio"] < 1):
        # Off both ways by about their own detail, no move of the picture explaining it: other sample points
        # than the pattern's (measured: jittered points for the centres leave lit pixels' mean within 0.7 %).
        return out("sampling", f"lit pixels are off both ways ({_pct(lit['failing'])} of them, their mean "
                               f"{lit['failing_bias']:+.1%}) and no move of the picture explains it: the sample points "
                               f"are not the pattern's")
    if "checker" in hits and hits["checker"]["failing"] > 0.5 and plain["pixels"] >= 100 and plain["failing"] < 0.01:
        return out("lambert", "only the checkerboard's pixels fail: its squares or its two albedos")
    if sh and sh["failing"] > 0.2 and (not lit or lit["failing"] < 0.05) and scene.get("ambient"):
        return out("ambient", f"only shadowed pixels fail ({_sign(sh['failing_bias'])}), where ambient light "
                              f"is all there is")
    if lit and lit["failing"] > 0.5 and abs(lit["failing_bias"]) < 0.01 and reg and reg["ratio"] < 1:
        # Nearly every lit pixel off by a fraction of a percent, both ways: a smooth picture sampled at other
        # points (measured: the strata's corners for their centres move lit pixels by -0.5 % to +0.5 %, a
        # Lambert fault by 17 % or more), and the best move of the whole picture says how far.
        if _half_stratum(reg["move"], spp, mode):
            return out("sampling", f"lit pixels are off by a fraction of a percent, as if sampled elsewhere, and the "
                                   f"picture fits best moved by half a stratum ({reg['move']}): the sample points")
        return out("camera", f"lit pixels are off by a fraction of a percent, as if sampled elsewhere (the picture "
                             f"fits best after {reg['move']}): the camera's rays")
    if lit and lit["failing"] > 0.5 and abs(lit["failing_bias"]) > 0:
        if lit["failing_bias"] < 0 and (lit.get("roughness") or 0) > 0.5:
            return out("shadows", f"lit pixels go dark in a speckle ({_pct(lit['failing'])} of them, "
                                  f"{lit['failing_bias']:+.0%}): shadow rays that hit the surface they start from")
        if lit["failing_bias"] < 0 and lit["failing"] < 0.9 and lit.get("corr", 1) < 0.98:
            return out("shadows", f"lit pixels go dark ({_pct(lit['failing'])} of them), not all: shadow rays "
                                  f"find occluders where there are none")
        return out("lambert", f"nearly every lit diffuse pixel is wrong ({_pct(lit['failing'])}, "
                              f"{_sign(lit['failing_bias'])}): the lighting equation itself")
    if lit and lit["failing"] > 0 and lit["failing_bias"] < 0:
        return out("shadows", f"some lit pixels go dark ({_pct(lit['failing'])}): shadow rays blocked by the "
                              f"surface they start from or by something beyond the light")
    if sh and sh["failing"] > 0:
        return out("shadows", f"shadowed pixels are wrong ({_pct(sh['failing'])}, {_sign(sh['failing_bias'])})")
    if lit and lit["failing"] > 0:
        return out("lambert", f"lit diffuse pixels are wrong ({_pct(lit['failing'])}, {_sign(lit['failing_bias'])})")
    if rf or rr:
        return _specular(rf, rr, materials, out)
    return out(None, "fails, with no single effect to blame: " + "; ".join(sorted(failed)))


def _specular(rf, rr, materials, out) -> Diagnosis:
    if rr is not None:
        # The refracted picture: kept (the weights are wrong) or not (the directions are). Measured: Snell's
        # ratio inverted leaves a correlation of -0.15 to 0.18 with the reference; a constant Fresnel term
        # 0.89 to 0.99.
        if rr["to_black"] >= 0.95 and rr["bias"] < -0.9:
            return out("tir", f"light that enters the glass vanishes ({_pct(rr['to_black'])} of the failing pixels go "
                              f"black): the totally reflected ray inside it is dropped")
        if rr["corr"] < 0.8 and rf is not None and rr["to_black"] < 0.02 and rf["bias"] * rr["bias"] < 0 \
                and min(abs(rf["bias"]), abs(rr["bias"])) > 0.05:
            # The refracted picture changed, yet no refracted pixel went black and the reflected light moved the
            # other way: light moved between the two branches by an angle-dependent weight, no direction changed
            # (measured: F and 1 - F exchanged, 0 of the failing refracted pixels black; a wrong Snell's law or
            # eta 14 % to 77 %, where rays now reflect totally or leave the picture).
            return out("fresnel", f"reflected light {_sign(rf['bias'])} ({rf['bias']:+.0%}) and refracted light "
                                  f"{_sign(rr['bias'])} ({rr['bias']:+.0%}), no refracted ray lost: the weights of the "
                                  f"two branches, not their directions")
        if rr["corr"] < 0.8:
            return out("refraction", f"the refracted picture is not the reference's (correlation {rr['corr']:.2f}): "
                                     f"the refracted rays go elsewhere")
        # Fresnel moves light between the branches: the reflected light changes on a good share of its pixels
        # (Schlick's F: 19 % to 76 %; a refraction fault spills into 1 % of them), the two not both one way.
        if rf is not None and rf["failing"] >= 0.05 and not (rf["bias"] * rr["bias"] > 0 and
                                                             min(abs(rf["bias"]), abs(rr["bias"])) > 0.005):
            return out("fresnel", f"reflected light {_sign(rf['bias'])} ({rf['bias']:+.1%}) and refracted light "
                                  f"{_sign(rr['bias'])} ({rr['bias']:+.1%}), the refracted picture itself right: "
                                  f"the split between them")
        if rr["failing"] < 0.2 and rr["to_black"] > 0.3:
            return out("tir", f"a few refracted pixels go black ({_pct(rr['to_black'])} of the failing ones), the rest "
                              f"right: light reflected totally where it should leave the glass")
        if rr["corr"] > 0.995 and abs(rr["bias"]) < 0.02 and (rf is None or rf["failing"] < 0.05):
            return out("depth", f"the refracted light is off by a fraction of a percent ({rr['bias']:+.2%}), its "
                                f"picture right: light from deep in the glass, where the depth limit ends the tree")
        if rr["corr"] > 0.995:
            return out("refraction", f"the refracted light is {_sign(rr['bias'])} by a constant factor "
                                     f"({rr['bias']:+.0%}), its picture right: the eta^2 radiance scaling")
        if abs(rr["bias"]) < 0.1 and rr["corr"] < 0.95:
            return out("refraction", f"the refracted picture is near the reference's but not it (correlation "
                                     f"{rr['corr']:.2f}, its mean {rr['bias']:+.1%}): the refracted directions are off")
        return out("fresnel", f"the refracted light is {_sign(rr['bias'])} where its picture is right: its weight")
    if "mirror" not in materials:
        return out("tir", f"inside glass, the reflected light is {_sign(rf['bias'])}, the refracted light right: "
                          f"rays that should reflect totally")
    # The depth limit cuts the deep reflections only (measured: at most 13 % of facing_mirrors' reflected
    # pixels fail for a limit one or two off); a mirror that sends every ray to the black sky fails 93 % to 99 %.
    if (rf["to_black"] > 0.5 or rf["from_black"] > 0.5) and rf["failing"] < 0.5:
        return out("depth", "reflections go black where the reference still sees something, or show something "
                            "where it is black: the ray tree ends at the wrong depth")
    return out("mirror", f"the mirror-reflected light is wrong ({_pct(rf['failing'])}, {_sign(rf['bias'])})")


def diagnose_run(entries: list[dict]) -> Diagnosis:
    """One diagnosis for a whole run: each failing scene's, then what the pattern of failing and passing
    scenes says (``entries``: results.json's scenes, each with ``name`` and ``verdicts``)."""
    per: list[tuple[str, dict, Diagnosis]] = []
    passing: list[dict] = []
    for e in entries:
        for mode, v in e.get("verdicts", {}).items():
            if v.get("passed"):
                passing.append(v)
            elif not v.get("error"):
                per.append((e["name"], v, diagnose_verdict(v)))
    if not per:
        return Diagnosis(None, "every scene passes" if entries else "nothing was gated")
    votes = Counter(d.step for _, _, d in per if d.step)
    if not votes:
        return Diagnosis(None, per[0][2].why, per[0][2].evidence, sorted({n for n, _, _ in per}))
    step, _ = votes.most_common(1)[0]
    failing_scenes = sorted({n for n, _, _ in per})
    feats = {n: v["summary"].get("scene", {}) for n, v, _ in per}
    pass_feats = [v["summary"].get("scene", {}) for v in passing]
    why = next(d.why for _, _, d in per if d.step == step)
    extra = []
    # Ambient: only scenes with ambient light fail, and some without pass.
    if step in ("shadows", "lambert") and all(f.get("ambient") for f in feats.values()) and \
            any(not f.get("ambient") for f in pass_feats):
        step, why = "ambient", "only the scenes with ambient light fail, and there the shadows most"
    # The depth limit: a scene says so (reflections cut to black, or lit where the reference is black), and a
    # mirror scene whose trees are shallow passes: the others' small differences are the same cut, deep in glass.
    if any(d.step == "depth" for _, _, d in per) and any("mirror" in f.get("materials", []) for f in pass_feats):
        step, why = "depth", next(d.why for _, _, d in per if d.step == "depth")
    # Depth or mirror: a mirror scene passes while another fails.
    if step == "mirror":
        shallow = [f for f in pass_feats if "mirror" in f.get("materials", [])]
        if shallow:
            step, why = "depth", ("mirror scenes with shallow ray trees pass, deep ones fail: the ray tree "
                                  "ends at the wrong depth")
    # TIR: reflection fails in glass scenes only, mirror scenes pass.
    if step == "mirror" and all("glass" in f.get("materials", []) for f in feats.values()) and \
            any("mirror" in f.get("materials", []) and "glass" not in f.get("materials", []) for f in pass_feats):
        step, why = "tir", "the reflected light is wrong in glass scenes only; mirrors are right"
    # TIR: glass steps fail only where light can be totally reflected inside glass. A ray that entered a
    # sphere meets its surface again at the angle it entered by, so glass spheres never reflect totally:
    # when the scenes with other glass fail and those with glass spheres alone pass, the step is TIR.
    if step in ("fresnel", "refraction") and all(set(f.get("glass_shapes", [])) - {"sphere"} for f in feats.values()) \
            and any(f.get("glass_shapes") == ["sphere"] for f in pass_feats):
        step, why = "tir", ("only scenes with glass other than spheres fail, where light inside can be totally "
                            "reflected; glass spheres, which never reflect totally, pass")
    # Intersection from inside a sphere: glass steps fail in the scenes with glass spheres alone while glass of
    # another shape passes (the lecture's refraction, Fresnel and TIR do not depend on the shape; the far root
    # of a sphere, which a ray inside it needs, does).
    if step in ("fresnel", "refraction", "tir") and all("sphere" in f.get("glass_shapes", []) for f in feats.values()) \
            and any(f.get("glass_shapes") and "sphere" not in f["glass_shapes"] for f in pass_feats):
        step, why = "intersection", ("only scenes with glass spheres fail, glass of other shapes passes: the ray "
                                     "inside a sphere (its far root)")
    # Glass steps cannot fail a scene without glass, nor mirror steps a scene with neither mirror nor glass.
    if step in ("fresnel", "refraction", "tir") and any("glass" not in f.get("materials", []) for f in feats.values()):
        if all({"mirror", "glass"} & set(f.get("materials", [])) for f in feats.values()):
            step, why = "mirror", "scenes with mirrors and no glass fail too: the reflection itself"
    # Intersection: every failing scene has a kind of shape that no passing scene has (whatever the scenes
    # said one by one: a mesh's holes show as wrong refraction inside a glass mesh).
    # The shape's own pixels must fail somewhere (its first hits or its outlines): a shadow fault confined to
    # what spheres cast is in the scenes with spheres alone too, and leaves the spheres themselves right.
    kinds = set.intersection(*(set(f.get("shapes", [])) for f in feats.values()))

    def own_pixels_fail(k):
        """In half the failing verdicts or more, the pixels that see a ``k`` first fail more than those of any
        other kind, or its outlines hold most of the failing outline pixels."""
        said = 0
        for _, v, _ in per:
            ev = v["summary"].get("evidence", {})
            hits = {n: h["failing"] for n, h in ev.get("first_hit", {}).items()
                    if n in ("sphere", "rectangle", "mesh") and h["pixels"] >= 50}
            ol = (ev.get("outlines") or {}).get("kinds", {})
            if hits.get(k, 0) > 0.02 and hits[k] >= max(hits.values()):
                said += 1
            elif ol.get(k, {"failing_pixels": 0})["failing_pixels"] > 0.5 * sum(o["failing_pixels"] for o in ol.values()):
                said += 1
        return said >= len(per) / 2

    for k in sorted(kinds):
        if pass_feats and all(k not in f.get("shapes", []) for f in pass_feats) and own_pixels_fail(k):
            step, why = "intersection", f"only the scenes with a {k} fail"
    # A checkerboard: every failing scene has one and no passing scene does, its pixels fail, and the scenes
    # blame diffuse shading (a glass fault in glass_prism alone is in a checker scene too).
    if step in ("shadows", "lambert", "ambient") and len(failing_scenes) > 1 and pass_feats \
            and all("checker" in f.get("materials", []) for f in feats.values()) \
            and all("checker" not in f.get("materials", []) for f in pass_feats) \
            and all(v["summary"].get("evidence", {}).get("first_hit", {}).get("checker", {"failing": 0})["failing"] > 0.05
                    for _, v, _ in per):
        step, why = "lambert", "only the scenes with a checkerboard fail, on its pixels: its squares or its two albedos"
    if len(failing_scenes) > 1:
        extra.append(f"fails in {', '.join(failing_scenes)}; passes in {len(entries) - len(failing_scenes)} other scenes")
    first = next(d for _, _, d in per if d.step == step) if any(d.step == step for _, _, d in per) else per[0][2]
    return Diagnosis(step, why, extra + first.evidence, failing_scenes)


def _tests(step: str, feats: dict) -> list[str]:
    """The regions and components of a scene (by its features) that test a step."""
    mats, shapes = set(feats.get("materials", [])), set(feats.get("shapes", []))
    return {
        "camera": ["edges", "background"],
        "intersection": [f"first hits on {k}s" for k in sorted(shapes)],
        "lambert": ["lit_diffuse"] + (["first hits on checkers"] if "checker" in mats else []),
        "ambient": ["shadow"] if feats.get("ambient") else [],
        "shadows": ["shadow"],
        "mirror": ["reflection component"] if "mirror" in mats else [],
        "refraction": ["refraction component"] if "glass" in mats else [],
        "fresnel": ["reflection component", "refraction component"] if "glass" in mats else [],
        "tir": ["reflection component"] if "glass" in mats else [],
        "depth": ["reflection component"] if mats & {"mirror", "glass"} and feats.get("max_depth", 0) >= 2 else [],
        "sampling": ["image"],
        "encoding": ["image"],
    }[step]


def _failing_tests(step: str, v: dict) -> list[str]:
    """Which of a verdict's tests of ``step`` fail."""
    failed = _failing(v)
    ev = v.get("summary", {}).get("evidence", {})
    out = []
    for t in _tests(step, v.get("summary", {}).get("scene", {})):
        if t.startswith("first hits on "):
            kind = t[len("first hits on "):-1]
            h = ev.get("first_hit", {}).get(kind)
            if h and h["failing"] > 0.01:
                out.append(t)
        elif t == "shadow":
            if any(r.startswith("shadow") for r in failed):
                out.append(t)
        elif t == "edges":
            r = ev.get("regions", {}).get("edges")
            if r and r["failing"] > 0.05:
                out.append(t)
        elif t in failed:
            out.append(t)
    return out


def _reaches(step: str, feats: dict) -> bool:
    """Can a fault in ``step`` change a scene with these features?"""
    mats = set(feats.get("materials", []))
    if step == "ambient":
        return bool(feats.get("ambient"))
    if step in ("refraction", "fresnel", "tir"):
        return "glass" in mats
    if step in ("mirror", "depth"):
        return bool(mats & {"mirror", "glass"})
    return True


def ladder(entries: list[dict], run: Diagnosis | None = None) -> list[dict]:
    """The lecture's steps as rows: the scenes, regions and components that test each one, and whether they
    pass. A row fails when the diagnosis names its step. The other rows are judged on the scenes that the
    named steps cannot reach (a refraction fault leaves the scenes without glass alone): 'pass' when their
    tests pass there, 'affected' when some fail there too, 'masked' when every scene that tests the step is
    reached by a named one (it cannot be told apart), 'untested' when no scene of the run tests it."""
    run = run or diagnose_run(entries)
    named = {run.step} if run.step else set()
    for e in entries:
        for v in e.get("verdicts", {}).values():
            d = v.get("diagnosis")
            if isinstance(d, dict) and d.get("step"):
                named.add(d["step"])
    rows = []
    for step, title in STEPS.items():
        tested, failing, clear, clear_failing = [], [], 0, 0
        for e in entries:
            for mode, v in e.get("verdicts", {}).items():
                if v.get("error"):
                    continue
                if step == "sampling" and mode != "statistical" and len(e.get("verdicts", {})) > 1:
                    continue  # the pattern's own test is the statistical one when both modes run
                feats = v.get("summary", {}).get("scene", {})
                ts = _tests(step, feats)
                if not ts:
                    continue
                tested.append(f"{e['name']} ({mode}): {', '.join(ts)}")
                bad = [] if v.get("passed") else _failing_tests(step, v)
                if bad:
                    failing.append(f"{e['name']} ({mode}): {', '.join(bad)}")
                if not any(_reaches(n, feats) for n in named if n != step):
                    clear += 1
                    clear_failing += bool(bad)
        if not tested:
            status = "untested"
        elif step in named:
            status = "fail"
        elif not failing:
            status = "pass"
        elif clear == 0:
            status = "masked"
        else:
            status = "affected" if clear_failing else "pass"
        rows.append({"step": step, "title": title, "status": status, "tested_by": tested, "failing": failing})
    return rows
