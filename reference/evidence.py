"""What a failed comparison looks like, measured once per failing verdict for the diagnosis
(reference/diagnosis.py).

A check says *that* a region or a component is wrong; the diagnosis needs *how*: which share of each
region's pixels fail, whether the tracer is too bright or too dark there, whether a component still has
the reference's structure (a wrong weight) or not (a wrong direction), whether failing pixels went black
(a branch cut off) or lit up where the reference is black, which kind of surface the failing pixels see
first, whether the whole image is the reference under one monotone curve (an encoding), and whether it is
the reference moved by a fraction of a pixel (the camera or the sample points). All of it is plain data
in ``Verdict.summary["evidence"]`` (None for a passing verdict: nothing reads it there).
"""
from __future__ import annotations

import numpy as np

LUMA = np.array([0.2126, 0.7152, 0.0722])
DARK = 1e-6  # radiance below which a pixel counts as black


def _luma(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, np.float64) @ LUMA


def _bias(lt, lr, mask) -> float:
    """Relative difference of the mean luminances over ``mask``: +0.1 is 10 % too bright."""
    if not mask.any():
        return 0.0
    r, t = lr[mask].mean(), lt[mask].mean()
    return float((t - r) / max(abs(r), 1e-4))


def _corr(lt, lr, mask) -> float:
    """Pearson correlation of the luminances over ``mask`` (1: the same picture, maybe scaled)."""
    if mask.sum() < 3:
        return 1.0
    a, b = lt[mask], lr[mask]
    sa, sb = a.std(), b.std()
    if sa == 0 or sb == 0:
        return 1.0 if sa == sb else 0.0
    return float(np.clip(((a - a.mean()) * (b - b.mean())).mean() / (sa * sb), -1, 1))


def _roughness(lt, lr, fail) -> float | None:
    """How much the ratio test / ref jumps between neighbouring failing pixels, against its own size: near 0
    when the tracer's light is the reference's times a smooth factor (a wrong weight), near 1 or more when
    it shows other things (a wrong direction)."""
    eps = 1e-3 * max(float(lr[fail].mean()) if fail.any() else 0.0, 1e-6)
    r = np.log((lt + eps) / (lr + eps))
    pairs = [(r[:, 1:], r[:, :-1], fail[:, 1:] & fail[:, :-1]), (r[1:], r[:-1], fail[1:] & fail[:-1])]
    jumps = np.concatenate([np.abs(a - b)[m] for a, b, m in pairs])
    if jumps.size < 10:
        return None
    size = float(np.median(np.abs(r[fail])))
    return float(np.median(jumps) / size) if size > 0 else None


def plane(test, ref, fail, support, lumas=None) -> dict:
    """The evidence of one region or component: where it has light (``support``), which share fails, the
    sign of the error, the structure, and the pixels that went black or lit up. ``lumas``: the two images'
    luminances, when the caller has them already."""
    n = int(support.sum())
    f = fail & support
    nf = int(f.sum())
    lt, lr = lumas if lumas is not None else (_luma(test), _luma(ref))
    return {"pixels": n, "failing": nf / n if n else 0.0, "bias": _bias(lt, lr, support),
            "failing_bias": _bias(lt, lr, f) if nf else 0.0, "corr": _corr(lt, lr, support),
            "to_black": float(((lt < DARK) & (lr >= DARK))[f].mean()) if nf else 0.0,
            "from_black": float(((lr < DARK) & (lt >= DARK))[f].mean()) if nf else 0.0,
            "roughness": _roughness(lt, lr, f)}


def _first_shape(aovs: dict) -> tuple[np.ndarray, np.ndarray]:
    """The index of the shape every sample of a pixel sees first (-1: the background), and where that is
    one shape for all of them."""
    idx = np.asarray(aovs["shape"], np.float64)
    pure = np.abs(idx - np.round(idx)) < 1e-6
    if "shape2" in aovs:  # mean of the square equals the square of the mean: every sample saw one shape
        pure &= np.abs(np.asarray(aovs["shape2"]) - idx * idx) < 1e-3
    return np.round(idx).astype(int) - 1, pure


def first_hits(scene, aovs: dict, fail: np.ndarray) -> dict:
    """Failing share of the pixels whose samples all see the same first surface, by its shape kind and by
    its material kind (and the background)."""
    k, pure = _first_shape(aovs)
    out: dict = {}

    def add(name, m):
        n = int(m.sum())
        if n:
            e = out.setdefault(name, {"pixels": 0, "failing_pixels": 0})
            e["pixels"] += n
            e["failing_pixels"] += int((fail & m).sum())

    add("background", pure & (k < 0))
    for i, shape in enumerate(scene.shapes):
        m = pure & (k == i)
        add(shape.kind, m)
        add(scene.material_of(shape).kind, m)
    for e in out.values():
        e["failing"] = e["failing_pixels"] / e["pixels"]
    return out


def outlines(scene, aovs: dict, fail: np.ndarray) -> dict | None:
    """Do the failing pixels lie on the outlines of one kind of shape (a shape too large or too small) and
    nowhere else? Each failing pixel that sees no single shape first (the background, or a pixel two
    shapes share) or lies within two pixels of another surface is an outline pixel of the nearest shape's
    kind. ``share``: the outline pixels' share of the failing ones; ``kinds``: per kind, its outline
    pixels and the share of them that fail."""
    if not fail.any() or not scene.shapes:
        return None
    k, pure = _first_shape(aovs)
    shape = np.where(pure, k, -2)  # -2: mixed
    solid = shape >= 0
    if not solid.any():
        return None
    from scipy import ndimage  # here: a run whose images all pass never imports it
    # The nearest pure shape pixel of every pixel, and where the shape seen changes within two pixels.
    _, (iy, ix) = ndimage.distance_transform_edt(~solid, return_indices=True)
    nearest = shape[iy, ix]
    same = ndimage.maximum_filter(shape, 5, mode="nearest") == ndimage.minimum_filter(shape, 5, mode="nearest")
    outline = ~solid | ~same
    kinds = {}
    for name in sorted({sh.kind for sh in scene.shapes}):
        m = outline & np.isin(nearest, [i for i, s in enumerate(scene.shapes) if s.kind == name])
        kinds[name] = {"pixels": int(m.sum()), "failing": float(fail[m].mean()) if m.any() else 0.0,
                       "failing_pixels": int((fail & m).sum())}
    return {"share": float((fail & outline).sum() / fail.sum()), "kinds": kinds}


def background_through(scene, aovs: dict, img: np.ndarray, fail: np.ndarray) -> float | None:
    """Share of the failing pixels that see a diffuse surface first in the reference and the background's
    own colour in the image: the camera rays miss surfaces that are there. None when the background is
    black (a black pixel is then also what a shadow gives)."""
    bg = np.asarray(scene.render.background, np.float64)
    if bg.max() <= 0:
        return None
    k, pure = _first_shape(aovs)
    # Only diffuse surfaces: a mirror or glass shows the background wherever it reflects or refracts it.
    diffuse = np.array([scene.material_of(s).kind in ("diffuse", "checker") for s in scene.shapes] + [False])
    m = fail & pure & (k >= 0) & diffuse[k]
    if m.sum() < 20:
        return None
    a = np.asarray(img, np.float64)[m]
    return float((np.abs(a - bg).max(-1) <= 1e-3 * bg.max()).mean())


def encoding(img: np.ndarray, ref: np.ndarray) -> dict:
    """Is the image the reference under one curve applied to every pixel, or with its channels swapped?"""
    from scenes.images import srgb_decode
    a, b = img.astype(np.float64), ref.astype(np.float64)
    diff = np.abs(a - b)
    raw = float(diff.mean())
    # sRGB decodes back to the reference itself (8-bit rounding aside) wherever neither side is clipped;
    # brighter light of any other cause only comes closer (measured: light without 1/r^2 decodes to 17 % of
    # its raw error, yet 2.7 times the reference's mean away; sRGB to 1e-5 of it).
    unclipped = (b <= 1).all(-1) & (a < 1).all(-1)
    decoded = raw
    if unclipped.any():
        au, bu = a[unclipped], b[unclipped]
        decoded = float(np.abs(srgb_decode(np.clip(au, 0, 1)) - bu).mean())
        raw_u = float(diff[unclipped].mean())
        mean_u = float(bu.mean())
        if decoded > 0.01 * max(mean_u, 1e-6) or decoded > 0.2 * raw_u:
            decoded = raw  # not sRGB
    perms = [(2, 1, 0), (1, 0, 2), (0, 2, 1), (1, 2, 0), (2, 0, 1)]
    best = min(perms, key=lambda p: np.abs(a[..., list(p)] - b).mean())
    swapped = float(np.abs(a[..., list(best)] - b).mean())
    # One curve for all: the log-ratio is a smooth function of the reference's value alone.
    m = (b > 1e-3) & (a > 1e-6)
    curve = None
    if m.sum() > 100:
        x, y = np.log(b[m]), np.log(a[m])
        A = np.stack([x, np.ones_like(x)], -1)
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        resid = float(np.sqrt(np.mean((A @ coef - y) ** 2)))
        curve = {"gamma": float(coef[0]), "gain": float(np.exp(coef[1])), "residual": resid}
    # Clipped at 1: where the reference is brighter than 1 the image holds 1, elsewhere it is the reference.
    over = (b > 1).any(-1)
    clipped = None
    if over.sum() >= 20 and raw > 0:
        at_one = (np.abs(a - np.minimum(b, 1.0)) <= 1e-4 + 1e-3 * np.minimum(b, 1.0)).all(-1)
        rest = float(diff[~over].mean()) if (~over).any() else 0.0
        clipped = {"over": int(over.sum()), "at_one": float(at_one[over].mean()),
                   "rest": rest / max(float(diff[over].mean()), 1e-12)}
    # Grey: the three channels equal everywhere, where the reference has colour.
    grey = bool(raw > 0 and np.abs(a[..., 0] - a[..., 1]).max() == 0 and np.abs(a[..., 1] - a[..., 2]).max() == 0
                and np.abs(b[..., 0] - b[..., 2]).mean() > 1e-3)
    return {"grey": grey, "clipped": clipped, "srgb": bool(raw > 0 and decoded < 0.2 * raw), "channels": list(best) if raw > 0 and swapped < 0.2 * raw
            else None, "curve": curve}


def shift(img: np.ndarray, ref: np.ndarray, fail: np.ndarray, lumas=None) -> dict | None:
    """The sub-pixel displacement that best explains the differences at failing pixels (first order: test -
    ref ~ -grad(ref) . delta), as a translation and a scale about the image centre; None when the failing
    pixels are not where the reference has gradients. ``lumas``: (image, reference) luminances, if made."""
    T, L = lumas if lumas is not None else (_luma(img), _luma(ref))
    gy, gx = np.gradient(L)
    h, w = L.shape
    m = fail & ((np.abs(gx) + np.abs(gy)) > 1e-3)
    if m.sum() < 20:
        return None
    ys, xs = np.nonzero(m)
    cx, cy = xs - (w - 1) / 2, ys - (h - 1) / 2
    A = np.stack([gx[m], gy[m], gx[m] * cx + gy[m] * cy], -1)
    d = L[m] - T[m]
    coef, *_ = np.linalg.lstsq(A, d, rcond=None)
    explained = 1 - float(np.sum((A @ coef - d) ** 2) / max(np.sum(d * d), 1e-30))
    return {"dx": float(coef[0]), "dy": float(coef[1]), "scale": float(coef[2]), "explained": explained}


def registration(img: np.ndarray, ref: np.ndarray, lumas=None) -> dict:
    """Does the image match the reference moved as a whole (flipped, shifted by a fraction of a pixel, zoomed
    about its centre) far better than as it is? The camera's signature. ``ratio``: the best move's error over
    the error as it is (small: that move explains it)."""
    from scipy import ndimage
    T, L = lumas if lumas is not None else (_luma(img), _luma(ref))
    h, w = L.shape
    inner = (slice(8, h - 8), slice(8, w - 8))
    raw = float(np.abs(T - L)[inner].mean())
    if raw == 0:
        return {"ratio": 1.0, "move": None}
    cands = [("flip rows", L[::-1]), ("flip columns", L[:, ::-1])]
    for dx, dy in ((0.5, 0), (-0.5, 0), (0, 0.5), (0, -0.5), (0.5, 0.5), (-0.5, -0.5), (1, 0), (-1, 0), (0, 1), (0, -1),
                   (0.25, 0.25), (-0.25, -0.25), (0.125, 0.125), (-0.125, -0.125)):
        cands.append((f"shift ({dx:+g}, {dy:+g}) pixel", ndimage.shift(L, (dy, dx), order=1, mode="nearest")))
    c = np.array([(h - 1) / 2, (w - 1) / 2])
    for z in (0.9, 0.95, 0.98, 0.99, 1.01, 1.02, 1.05, 1.1):
        cands.append((f"zoom x{z:g}", ndimage.affine_transform(L, np.eye(2) / z, offset=c - c / z, order=1,
                                                               mode="nearest")))
    # One axis alone: the aspect ratio (a 4:3 image taken for square is stretched by 4/3 across).
    for axis, name in ((1, "across"), (0, "down")):
        for z in (0.75, 0.8, 0.9, 1.1, 1.25, 4 / 3):
            m = np.ones(2)
            m[axis] = 1 / z
            cands.append((f"stretch x{z:.3g} {name}", ndimage.affine_transform(L, m, offset=c - c * m, order=1,
                                                                               mode="nearest")))
    errs = [(float(np.abs(T - a)[inner].mean()), name) for name, a in cands]
    best, move = min(errs)
    return {"ratio": best / raw, "move": move}


def gather(scene, img, ref_img, masks, fail, aovs, comps=None, ref_comps=None, comp_fail=None) -> dict:
    """Everything above for one verdict: ``fail`` is the image's failing-pixel map (exact mode: outside the
    range a correct tracer may give, ill-conditioned pixels included), ``comp_fail`` each component's."""
    direct_fail = (comp_fail or {}).get("direct", (None,))[0]
    lumas = (_luma(img), _luma(ref_img))
    out = {"regions": {n: plane(img, ref_img, fail, m, lumas) for n, m in masks.items() if m.any()},
           "first_hit": first_hits(scene, aovs, fail), "encoding": encoding(img, ref_img),
           "outlines": outlines(scene, aovs, direct_fail if direct_fail is not None else fail),
           "background_through": background_through(scene, aovs, img, fail),
           "shift": shift(img, ref_img, fail, lumas), "components": {},
           "registration": registration(img, ref_img, lumas) if fail.mean() > 0.01 else None}
    for c, (cf, _) in (comp_fail or {}).items():
        cand, ref = np.asarray(comps[c]), ref_comps[c]
        support = (ref > 0).any(-1) | (cand > 0).any(-1)
        out["components"][c] = plane(cand, ref, cf, support)
    return out
