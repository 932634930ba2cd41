"""Any tracer, as a separate program: run its command on a scene, check what it wrote, make a Candidate.

A tracer is declared by a command template and its sample pattern:
- ``centers``: deterministic k x k sub-pixel centres (spp = k^2): gated in exact mode, against a reference
  traced at those very points (``reference.cache``) with its own conditioning mask;
- ``jittered``: unbiased random sampling: gated statistically against the converged reference.
A deterministic pattern is not an unbiased estimator of a pixel's mean, so it is never given the t-test.

Placeholders in the template: ``{scene}`` (the TOML file), ``{scene_json}`` (the JSON export, every default
filled in, meshes inline), ``{out}`` (the linear RGB EXR to write), ``{spp}``, ``{seed}``, ``{pattern}``,
``{width}``, ``{height}``; ``{{`` and ``}}`` are literal braces. Values are shell-quoted (do not quote them
again); the command runs through /bin/sh, under reference/supervise.py: nothing it starts outlives it.

The EXR may also hold the image's components (SPEC.md, "Image components") as layers ``direct.R/G/B``,
``reflection.R/G/B`` and ``refraction.R/G/B``; the gate then compares each one with the reference's.

Every way a tracer can fail becomes one ``TracerError`` line: the command is missing or exits non-zero (with
the tail of its stderr), times out, writes nothing, writes a PNG or another non-EXR file, a wrong resolution,
wrong channels, NaN/Inf or negative pixels (in the image or a component), or a component layer without all
of R, G and B.
"""
from __future__ import annotations

import re
import shlex
import string
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PATTERNS = ("centers", "jittered")
PLACEHOLDERS = ("scene", "scene_json", "out", "spp", "seed", "pattern", "width", "height")
# A second command may write one camera sample's ray tree (SPEC.md, "Your own ray tree") as JSON to {tree}.
TREE_PLACEHOLDERS = ("scene", "scene_json", "tree", "x", "y", "sample", "spp", "seed", "pattern", "width", "height")
EXR_MAGIC = b"\x76\x2f\x31\x01"
PNG_MAGIC = b"\x89PNG"
DEFAULT_TIMEOUT = 600.0
COMPONENTS = ("direct", "reflection", "refraction")  # the optional layers (reference.gate.COMPONENTS)


LABEL = re.compile(r"[A-Za-z0-9_-]{1,64}")


def parse_seeds(text: str, flag: str = "--seeds") -> tuple[int, ...]:
    """'0,1,2' or '0-7' (or a mix) as seeds; one line naming ``flag`` when it is not that form."""
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",")):
            if "-" in part.lstrip("-"):
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo or hi - lo > 9999:
                    raise ValueError
                seeds += range(lo, hi + 1)
            else:
                seeds.append(int(part))
    except ValueError:
        raise UsageError(f"{flag}: seeds as 0,1,2 or 0-7 (got {text!r})") from None
    return tuple(seeds)  # their range and distinctness: Tracer checks them


class TracerError(RuntimeError):
    """What went wrong with one run of an external tracer, in one line."""


class UsageError(ValueError):
    """A tracer declaration that cannot work (unknown placeholder, pattern, spp)."""


@dataclass
class Tracer:
    command: str
    pattern: str | None = None  # as declared; None: undeclared (assumed centers, and the report says so)
    label: str = "external"
    spp: int | None = None  # None: the scene's own spp (centers) or gate.toml's (jittered)
    timeout: float = DEFAULT_TIMEOUT
    tree_command: str | None = None  # writes one sample's ray tree to {tree}: explain compares it node by node
    seeds: tuple = (0,)  # {seed}: each is gated (jittered only); a scene passes when every seed does

    def __post_init__(self):
        self.last_variance = None
        if not isinstance(self.label, str) or not LABEL.fullmatch(self.label):
            # the label names folders (out/gate/<scene>/<label>): never a path of its own
            raise UsageError(f"--label: letters, digits, '-' and '_' only, at most 64 (got {self.label!r})")
        if self.pattern is not None and self.pattern not in PATTERNS:
            raise UsageError(f"--pattern: must be one of {', '.join(PATTERNS)} (got {self.pattern!r})")
        fields = template_fields(self.command, "--tracer-cmd")
        unknown = sorted(fields - set(PLACEHOLDERS))
        if unknown:
            raise UsageError(f"--tracer-cmd: unknown placeholder {{{unknown[0]}}} (known: "
                             + ", ".join("{" + p + "}" for p in PLACEHOLDERS) + ")")
        if "out" not in fields:
            raise UsageError("--tracer-cmd: the command must contain {out}, the EXR it writes")
        if "scene" not in fields and "scene_json" not in fields:
            raise UsageError("--tracer-cmd: the command must contain {scene} or {scene_json}")
        if self.spp is not None and not 1 <= self.spp <= 65536:
            raise UsageError(f"--spp: must be from 1 to 65536 (got {self.spp})")
        if self.spp is not None and self.effective_pattern == "centers" and round(self.spp ** 0.5) ** 2 != self.spp:
            raise UsageError(f"--spp: the centers pattern needs a perfect square (got {self.spp})")
        from .supervise import MAX_TIMEOUT
        if not 0 < self.timeout <= MAX_TIMEOUT:
            raise UsageError(f"--tracer-timeout: seconds, more than 0 and at most {MAX_TIMEOUT:g} (got {self.timeout:g})")
        if self.tree_command is not None:
            check_tree_command(self.tree_command)
        self.seeds = tuple(self.seeds)
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or not all(
                isinstance(s, int) and 0 <= s < 2 ** 63 for s in self.seeds):
            raise UsageError(f"--seeds: distinct integers from 0 to 2^63 - 1 (got {self.seeds})")
        if len(self.seeds) > 1 and self.mode != "statistical":
            raise UsageError("--seeds: only a jittered tracer has seeds to vary (--pattern jittered)")

    @property
    def effective_pattern(self) -> str:
        return self.pattern or "centers"

    @property
    def mode(self) -> str:
        return "exact" if self.effective_pattern == "centers" else "statistical"

    def note(self) -> str | None:
        if self.pattern is None:
            return ("sample pattern not declared: assumed 'centers' (deterministic k x k sub-pixel centres, "
                    "gated in exact mode); declare --pattern jittered if the tracer samples at random")
        return None

    def spp_for(self, scene) -> int:
        if self.spp is not None:
            return self.spp
        if self.mode == "exact":
            return scene.render.spp
        from .thresholds import thresholds
        return int(thresholds(scene.name, "statistical")["spp"])

    def render(self, scene, folder: Path, *, spp: int, seed: int = 0) -> tuple[np.ndarray, float]:
        """Runs the command for ``scene`` in ``folder``; returns the validated image and the seconds taken."""
        img, _, seconds = self.run(scene, folder, spp=spp, seed=seed)
        return img, seconds

    def run(self, scene, folder: Path, *, spp: int, seed: int = 0) -> tuple[np.ndarray, dict | None, float]:
        """Runs the command; returns the validated image, its components (None when it wrote none) and the
        seconds taken."""
        from scenes.export import write_json
        folder.mkdir(parents=True, exist_ok=True)
        out = folder / f"{self.label}.exr"
        if out.exists():
            out.unlink()  # a file left by an earlier run must not pass for this one's
        scene_json = folder / "scene.json"
        write_json(scene, scene_json)
        q = lambda p: shlex.quote(str(p))  # noqa: E731
        cmd = self.command.format(scene=q(Path(scene.path).resolve()), scene_json=q(scene_json), out=q(out), spp=spp,
                                  seed=seed, pattern=self.effective_pattern, width=scene.camera.width,
                                  height=scene.camera.height)
        seconds = self._call(cmd)
        img, components = read_image(out, scene), read_components(out, scene)
        self.last_variance = read_variance(out, scene)  # the variance layer of this very run, or None
        return img, components, seconds

    def _call(self, cmd: str) -> float:
        """Runs one command under the timeout (reference/supervise.py: judged when it exits, everything it
        started killed then); the seconds taken."""
        from . import supervise
        r = supervise.run(cmd, self.timeout)
        if r.returncode is None:
            raise TracerError(f"timed out after {self.timeout:g} s (--tracer-timeout): {supervise.clean(cmd)}")
        if r.returncode != 0:
            tail = " | ".join(line for line in r.stderr.strip().splitlines()[-3:]) or "no stderr"
            what = ("not found" if r.returncode == 127 else f"killed by signal {-r.returncode}" if r.returncode < 0
                    else f"exited {r.returncode}")
            raise TracerError(f"command {what}: {tail[-400:]}")
        return r.seconds

    def tree(self, scene, folder: Path, *, x: int, y: int, sample: int, spp: int, seed: int = 0) -> dict:
        """Runs the tree command for one camera sample; returns its checked tree (reference.usertree). Its
        raster point, when the tree gives none, is the pattern's (the centres; a jittered tracer must say)."""
        from scenes.export import write_json

        from . import usertree
        if self.tree_command is None:
            raise UsageError("no --tree-cmd was given")
        folder.mkdir(parents=True, exist_ok=True)
        out = folder / f"tree-x{x}-y{y}-s{sample}.json"
        if out.exists():
            out.unlink()
        scene_json = folder / "scene.json"
        if not scene_json.exists():
            write_json(scene, scene_json)
        q = lambda p: shlex.quote(str(p))  # noqa: E731
        cmd = self.tree_command.format(scene=q(Path(scene.path).resolve()), scene_json=q(scene_json), tree=q(out),
                                       x=x, y=y, sample=sample, spp=spp, seed=seed, pattern=self.effective_pattern,
                                       width=scene.camera.width, height=scene.camera.height)
        self._call(cmd)
        try:
            return usertree.with_point(usertree.read(out, scene), scene, x, y, sample, spp, self.effective_pattern,
                                       out.name)
        except usertree.TreeError as exc:
            raise TracerError(str(exc).replace(str(out), out.name)) from None


def template_fields(command: str, option: str) -> set[str]:
    """The placeholders of a command template, or one UsageError line for a malformed one."""
    try:
        parsed = list(string.Formatter().parse(command))
    except ValueError as exc:
        raise UsageError(f"{option}: {exc} (write {{{{ and }}}} for a literal brace)") from None
    fields = set()
    for _, name, spec, conv in parsed:
        if name is None:
            continue
        if spec or conv:
            raise UsageError(f"{option}: placeholder {{{name}{'!' + conv if conv else ''}{':' + spec if spec else ''}}} "
                             f"takes no format or conversion: write {{{name}}}")
        fields.add(name)
    return fields


def check_tree_command(command: str) -> None:
    """A --tree-cmd that can work: known placeholders, and {tree}, {x}, {y}, {sample} and the scene."""
    fields = template_fields(command, "--tree-cmd")
    unknown = sorted(fields - set(TREE_PLACEHOLDERS))
    if unknown:
        raise UsageError(f"--tree-cmd: unknown placeholder {{{unknown[0]}}} (known: "
                         + ", ".join("{" + p + "}" for p in TREE_PLACEHOLDERS) + ")")
    missing = [p for p in ("tree", "x", "y", "sample") if p not in fields]
    if missing:
        raise UsageError(f"--tree-cmd: the command must contain {{{missing[0]}}} ({{tree}} is the JSON file it "
                         "writes, {x} {y} the pixel, {sample} the sample's index)")
    if "scene" not in fields and "scene_json" not in fields:
        raise UsageError("--tree-cmd: the command must contain {scene} or {scene_json}")


def read_image(path: Path, scene) -> np.ndarray:
    """The tracer's output, checked: an EXR of the scene's resolution with finite RGB radiance."""
    from scenes.images import ImageError, read_exr
    if not path.is_file():
        raise TracerError(f"wrote nothing to {path}")
    with open(path, "rb") as f:
        head = f.read(8)
    if head.startswith(PNG_MAGIC):
        raise TracerError(f"wrote a PNG to {path.name}, not an EXR: a PNG holds 8-bit sRGB-encoded values; "
                          "write linear radiance to an OpenEXR file")
    if not head.startswith(EXR_MAGIC):
        raise TracerError(f"{path.name} is not an EXR file (it starts with {head[:4]!r})")
    check_header(path, scene)
    try:
        img = read_exr(path)
    except ImageError as exc:
        msg = str(exc).replace(str(path), path.name)
        if "no channel" in msg:
            raise TracerError(f"{msg}: write R, G and B channels") from None
        raise TracerError(msg) from None
    h, w = scene.camera.height, scene.camera.width
    if img.shape[:2] != (h, w):
        raise TracerError(f"{path.name} is {img.shape[1]} x {img.shape[0]} pixels; the scene is {w} x {h}")
    _finite_and_not_negative(img, path.name, "pixels of negative radiance")
    return img


def _finite_and_not_negative(a: np.ndarray, who: str, negative: str) -> None:
    nan, inf = int(np.isnan(a).any(-1).sum()), int(np.isinf(a).any(-1).sum())
    if nan or inf:
        raise TracerError(f"{who} has {nan} NaN and {inf} infinite pixels")
    if (a < 0).any():
        raise TracerError(f"{who} has {int((a < 0).any(-1).sum())} {negative}")


def check_header(path: Path, scene) -> None:
    """What the EXR's header says, checked before a pixel is decoded: its size, one part, float channels at
    full resolution (a header that declares 100000 x 100000 pixels is refused here, in bytes read)."""
    from scenes.images import ImageError, exr_header
    try:
        h = exr_header(path)
    except ImageError as exc:
        raise TracerError(str(exc).replace(str(path), path.name)) from None
    w, ht = scene.camera.width, scene.camera.height
    if (h["width"], h["height"]) != (w, ht):
        raise TracerError(f"{path.name} is {h['width']} x {h['height']} pixels; the scene is {w} x {ht}")
    if h["deep"] or h["parts"] != 1:
        raise TracerError(f"{path.name} has {h['parts']} parts{' of deep data' if h['deep'] else ''}: write one "
                          "scanline or tiled part holding RGB and the component layers")
    if h.get("subsampled"):
        raise TracerError(f"{path.name}: channel {h['subsampled'][0]} is subsampled; write every channel at full "
                          "resolution")
    bad = sorted(c for c, t in h["channels"].items() if t not in ("half", "float") and
                 (c in "RGB" or c.split(".")[0] in COMPONENTS))
    if bad:
        raise TracerError(f"{path.name}: channel {bad[0]} holds {h['channels'][bad[0]]} values; radiance is half or "
                          "float")


VARIANCE_LAYER = "variance"  # variance.R, variance.G, variance.B: the variance of each pixel's mean


def read_variance(path: Path, scene) -> np.ndarray | None:
    """The optional ``variance`` layer (the file already checked by read_image): per pixel and channel, the
    variance of the pixel's mean estimate (the sample variance over its spp samples, divided by spp). The
    statistical gate's Welch test uses it; without it the test takes the reference's own per-sample
    variance (a z-test)."""
    from scenes.images import exr_channel_names
    return _layer(path, exr_channel_names(path), VARIANCE_LAYER, "the variance layer", "the variance layer",
                  "negative pixels")


def read_components(path: Path, scene) -> dict | None:
    """The optional component layers of a tracer's EXR (already checked by read_image), each checked."""
    from scenes.images import exr_channel_names
    names = exr_channel_names(path)
    out = {}
    for c in COMPONENTS:
        a = _layer(path, names, c, f"component layer {c!r}", f"component {c!r}", "pixels of negative radiance")
        if a is not None:
            out[c] = a
    unknown = sorted({n.split(".")[0] for n in names if "." in n} - set(COMPONENTS) - {VARIANCE_LAYER})
    if unknown and not out:
        return None  # other layers (a renderer's own AOVs) are not ours to judge
    return out or None


def _layer(path: Path, names: set, layer: str, as_layer: str, as_values: str, negative: str) -> np.ndarray | None:
    """One optional RGB layer (``layer.R`` ...) of a tracer's EXR, or None where it wrote none; refused in
    one line when a channel is missing or a value is NaN, infinite or negative."""
    from scenes.images import ImageError, read_exr
    have = [ch for ch in "RGB" if f"{layer}.{ch}" in names]
    if not have:
        return None
    if len(have) < 3:
        raise TracerError(f"{path.name}: {as_layer} has only {', '.join(layer + '.' + h for h in have)}; "
                          "write R, G and B")
    try:
        a = read_exr(path, layer)
    except ImageError as exc:
        raise TracerError(str(exc).replace(str(path), path.name)) from None
    _finite_and_not_negative(a, f"{path.name}: {as_values}", negative)
    return a
