"""Monocular depth estimation (FCRN-class network, Laina et al. 2016) as a documented behavioural model.

No network weights can be downloaded here, so the default estimator is a *behavioural model*: it takes
what the network would see (the colour render) and what it would ideally output (the exact depth) and
reproduces the published behaviour of FCRN-class estimators. Each behaviour is one link of a chain
that mirrors what the network does, and each parameter is calibrated against a published figure:

1. **Input / emitter and surface.** Only the scene lights; the colour camera renders the visible band
   (path tracer). The image is the only input a real network gets; here it drives the texture-copy
   term (5) and is returned as ``frame.images["rgb"]``.
2. **Output resolution, blur of fine structure.** FCRN predicts at 160 x 128 for a 304 x 228 input and
   is upsampled to the camera grid, so depth detail smaller than about 4 px of a 640-px image is lost:
   the exact depth is area-averaged onto the ``output_size`` grid and upsampled bilinearly. A plane
   stays a plane (averaging and linear interpolation keep affine depth affine away from its edges).
3. **Trailing artefacts** (Pepper paper, fig. 6): near an occluding edge the prediction of the
   background is pulled towards the foreground depth and recovers over ``trail_length_px`` pixels,
   so the foreground "trails" into the background.
4. **Low-frequency bias**: a smooth random relative error field (``lowfreq_sigma``, correlation
   ``lowfreq_corr_px``) that bends planar regions slightly. Calibrated so that the planarity of the
   whiteboard (Bauer et al. 2019, IEEE Access 7, table 1, FCRN column: 12-69 mm, about 1-3 % of the
   distance) is met on average.
5. **Texture copy**: high-pass image luminance leaks into depth with relative gain ``texture_gain``
   (a known CNN artefact; estimate; it is what makes planarity depend on "visual features").
6. **Per-image scale and offset** (the scale ambiguity of a single image, resolved by the training
   prior): ``d' = s d + t`` with ``log s = (gamma - 1) log(D / D_prior) + mu + sigma N(0, 1)`` where
   ``D`` is the image's median true depth, and ``t ~ N(0, offset_sigma_m)``. The first term is the
   regression of the predicted scale towards a typical indoor depth ``D_prior``: near scenes are
   predicted too far, far ones too near. Calibration (documented in :data:`CALIBRATION`):

   * whiteboard distance errors (Bauer et al. 2019 table 2, FCRN: +43 % at 1 m ... -22 % at 3.5 m of
     RMSE to the true plane) give ``gamma = 0.52`` and ``D_prior = 2.1 m`` from the two extremes and a
     residual log-scale spread of about 0.08 over the other four distances;
   * NYU v2 (Laina et al. 2016: AbsRel 0.127, RMSE 0.573 m, delta < 1.25 = 0.811) needs a total
     log-scale spread of about 0.17; with NYU's per-image median depth spread (lognormal, 0.3 in log,
     estimate) the compression contributes 0.144; with the smaller terms of links 2-5 the remaining
     per-image spread is ``sigma = 0.07`` (:func:`nyu_like_metrics`: AbsRel 0.129, delta < 1.25 0.811,
     RMSE 0.52 m), consistent with the whiteboard residual. The tests check the combination.

The output is dense (no invalid pixel), clipped to the network's training range (NYU: 0.3-10 m).
Randomness: one generator per (seed, scene name, pose), so a capture is deterministic and different
images get different scale errors.

Real models of the same interface (``model_path``): RGB ``(H, W, 3)`` in [0, 1] in, depth in metres
out, resized to the camera grid.

* ``.npz`` "tiny CNN" format, run with numpy only (:func:`load_tiny_model`, :func:`save_tiny_model`):
  a stack of 2-D convolutions with ReLU or identity activations, an input size and an output scale.
* ``.onnx``: needs ``onnxruntime`` (``pip install onnxruntime``); input NCHW float32.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from ..depth_scores import depth_metrics
from ..frame import Frame, Provenance, Truth
from ..render.request import Imager, RenderRequest
from ..scene.camera import Intrinsics
from .base import (Sensor, check_image_size, check_rules, finite, image_side, in_range, non_negative, pixels, positive,
                   samples, seed_sequence, unit_interval, vector)

__all__ = ["Monocular", "MonocularParams", "CALIBRATION", "nyu_like_metrics", "load_tiny_model",
           "save_tiny_model", "TinyModel", "OnnxModel", "load_model"]

#: Where the default parameters come from (see the module docstring).
CALIBRATION = {
    "scale_compression": "0.52 from the FCRN whiteboard distance errors at 1.0 m (+43 %) and 3.5 m (-22 %), "
                         "Bauer et al. 2019, IEEE Access 7, table 2 (sign assumed: near over-, far "
                         "under-estimated)",
    "scale_prior_depth_m": "2.1 m from the same two points",
    "log_scale_sigma": "0.07: with the compression on NYU's per-image median depth spread (0.3 in log: "
                       "estimate) and links 2-5, nyu_like_metrics gives AbsRel 0.129, delta<1.25 0.811, RMSE "
                       "0.52 m (NYU v2, Laina et al. 2016: 0.127, 0.811, 0.573 m); whiteboard residual ~0.08",
    "lowfreq_sigma": "0.022 so that the whiteboard planarity averages ~1.7 % of the distance (Bauer et al. "
                     "2019, IEEE Access 7, table 1, FCRN: 22, 12, 20, 69, 63, 48 mm at 1-3.5 m)",
    "output_size": "FCRN output 160 x 128 for a 304 x 228 input (Laina et al. 2016); 160 x 120 for 4:3",
    "trail": "estimate from the Pepper paper fig. 6 (qualitative)",
    "texture_gain": "estimate",
}


@dataclass(frozen=True)
class MonocularParams:
    width: int = image_side(640)         # Pepper's colour grid the paper evaluates on (Bauer et al. 2019, sec. V)
    height: int = image_side(480)
    fx: float = positive(525.0)          # Pepper paper sec. V (same intrinsics as the depth registration)
    fy: float = positive(525.0)
    cx: float = finite(319.5)
    cy: float = finite(239.5)
    rgb_spp: int = samples(8)            # colour render samples per pixel (path tracer; only texture copy uses it)
    output_size: tuple = vector(2, (160, 120), lo=2, hi=16384)  # network output grid (W, H); see CALIBRATION
    trail_length_px: float = pixels(14.0)        # decay length of the trailing artefact at 640 px (estimate)
    trail_strength: float = unit_interval(0.5)  # share of the foreground depth at the edge (estimate)
    edge_rel: float = non_negative(0.08)  # relative depth step that counts as an occluding edge (estimate)
    lowfreq_sigma: float = non_negative(0.022)  # relative std of the smooth error field (CALIBRATION)
    # its correlation length at 640 px (estimate: a few network output cells)
    lowfreq_corr_px: float = pixels(48.0, lo_open=True)
    texture_gain: float = non_negative(0.01)  # relative depth change per unit high-pass contrast (estimate)
    # gamma, mu and sigma are bounded so that the scale exp(log s) stays a float (mu = 7e8 overflowed)
    scale_compression: float = in_range(-10, 10, 0.52)  # gamma (CALIBRATION)
    scale_prior_depth_m: float = positive(2.1)  # D_prior (CALIBRATION)
    log_scale_mean: float = in_range(-50, 50, 0.0)  # mu: systematic log-scale error (0: none beyond the compression)
    log_scale_sigma: float = in_range(0, 5, 0.07)  # sigma (CALIBRATION)
    offset_sigma_m: float = non_negative(0.03)  # per-image additive offset (estimate)
    # clip to the training range (NYU v2 / Laina et al. 2016: up to 10 m)
    min_depth_m: float = positive(0.3, below="max_depth_m")
    max_depth_m: float = positive(10.0)
    model_path: str | None = None        # optional real model (.npz tiny CNN, .onnx with onnxruntime)

    def __post_init__(self):
        check_rules(self)
        if self.model_path is not None and Path(self.model_path).suffix.lower() not in (".npz", ".onnx"):
            raise ValueError(f"model_path must end in .npz or .onnx, got {self.model_path!r}")


class Monocular(Sensor):
    """FCRN-class monocular depth estimator: behavioural model (default) or a real model file."""

    name = "monocular"
    Params = MonocularParams
    presets = {
        # the behaviour of the network alone, without the per-image scale error (for tests and ablations)
        "ideal_scale": {"log_scale_sigma": 0.0, "scale_compression": 1.0, "offset_sigma_m": 0.0},
    }

    @property
    def intrinsics(self) -> Intrinsics:
        p = self.params
        return Intrinsics(p.width, p.height, p.fx, p.fy, p.cx, p.cy)

    def check_params(self) -> None:
        """The network's output grid (``output_size``), which processing allocates, within the image limits."""
        check_image_size("its network output grid (output_size)", *(int(x) for x in self.params.output_size))

    def plan(self, scene, T_world_cam, seed):
        K = self.intrinsics
        imagers = (
            Imager("rgb", K, T_world_cam, band="visible", channels=("radiance",), spp=self.params.rgb_spp,
                   integrator="path"),
            Imager("depth", K, T_world_cam, channels=("depth", "range", "normals", "instance", "material")),
        )
        return RenderRequest(scene, imagers, use_scene_lights=True, seed=seed)

    def process(self, views, scene, T_world_cam, seed):
        p = self.params
        tv = views["depth"]
        truth = Truth(tv.depth_m, tv.range_m, tv.normals_cam, tv.instance_id, tv.material_id)
        rgb = np.asarray(views["rgb"].radiance, np.float32)
        meta = {}
        if p.model_path:
            model = load_model(p.model_path)
            depth = model.predict(_display(rgb))
            meta["model"] = str(p.model_path)
        else:
            key = (scene.name, np.asarray(T_world_cam, float).round(6).tobytes().hex()[:32])
            rng = seed_sequence(seed, self.name, *key)
            depth, info = self.error_model(tv.depth_m, rgb, rng)
            meta.update(info)
        depth = np.clip(np.nan_to_num(depth, nan=p.max_depth_m), p.min_depth_m, p.max_depth_m).astype(np.float32)
        reason = np.zeros(depth.shape, np.uint16)
        # every pixel is the network's prediction from the colour image, not a measurement
        prov = np.full(depth.shape, np.uint8(Provenance.ESTIMATED))
        return Frame(depth, reason, self.intrinsics, T_world_cam, truth, images={"rgb": rgb}, meta=meta,
                     provenance=prov)

    # -- the behavioural model ---------------------------------------------------------------------
    def error_model(self, depth_m: np.ndarray, rgb: np.ndarray | None, rng: np.random.Generator):
        """Apply links 2-6 of the module docstring to an exact depth map.

        Parameters
        ----------
        depth_m : (H, W) float, exact z-depth, NaN where nothing was hit (filled with the far limit)
        rgb : (H, W, 3) float or None (no texture copy)
        rng : numpy.random.Generator

        Returns
        -------
        depth : (H, W) float32, metres, dense
        info : dict with the drawn ``scale`` and ``offset_m`` and the image median depth
        """
        p = self.params
        d = np.asarray(depth_m, np.float64)
        H, W = d.shape
        d = np.where(np.isfinite(d) & (d > 0), d, p.max_depth_m)
        d = np.clip(d, p.min_depth_m, p.max_depth_m)
        px = W / 640.0
        # 3. trailing: background near an occluding edge pulled towards the foreground depth
        d = _trail(d, p.edge_rel, p.trail_length_px * px, p.trail_strength)
        # 2. output resolution: area average onto the network grid, bilinear back
        ow, oh = int(p.output_size[0]), int(p.output_size[1])
        small = cv2.resize(d.astype(np.float32), (ow, oh), interpolation=cv2.INTER_AREA)
        d = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR).astype(np.float64)
        rel = np.zeros((H, W))
        # 4. low-frequency relative error field
        if p.lowfreq_sigma > 0:
            rel += p.lowfreq_sigma * _smooth_field(H, W, p.lowfreq_corr_px * px, rng)
        # 5. texture copy from the image luminance
        if rgb is not None and p.texture_gain > 0:
            lum = np.asarray(rgb, np.float32).mean(axis=-1) if rgb.ndim == 3 else np.asarray(rgb, np.float32)
            # smoothed over ~1 px first: the network does not resolve the renderer's sample grain
            lum = cv2.GaussianBlur(np.nan_to_num(lum), (0, 0), 1.0 * px)
            m = float(lum.mean()) or 1.0
            hp = (lum - cv2.GaussianBlur(lum, (0, 0), 4.0 * px)) / m
            rel += p.texture_gain * np.clip(hp, -3.0, 3.0)
        d = d * (1.0 + rel)
        # 6. per-image scale and offset
        D = float(np.median(np.asarray(depth_m)[np.isfinite(depth_m)])) if np.isfinite(depth_m).any() else p.max_depth_m
        log_s = ((p.scale_compression - 1.0) * math.log(max(D, 1e-6) / p.scale_prior_depth_m)
                 + p.log_scale_mean + p.log_scale_sigma * rng.standard_normal())
        s = math.exp(log_s)
        t = p.offset_sigma_m * rng.standard_normal()
        d = s * d + t
        d = np.clip(d, p.min_depth_m, p.max_depth_m)
        return d.astype(np.float32), {"scale": s, "offset_m": t, "median_true_depth_m": D}


def _trail(d: np.ndarray, edge_rel: float, length_px: float, strength: float) -> np.ndarray:
    """Pull background pixels near an occluding edge towards the foreground depth (exponential decay)."""
    if strength <= 0 or length_px <= 0:
        return d
    # foreground edge pixels: nearer than a 4-neighbour by more than edge_rel
    fg = np.zeros(d.shape, bool)
    for axis in (0, 1):
        for sh in (1, -1):
            nb = np.roll(d, sh, axis=axis)
            fg |= nb > d * (1.0 + edge_rel)
    fg[0, :] = fg[-1, :] = fg[:, 0] = fg[:, -1] = False
    if not fg.any():
        return d
    dist, (iy, ix) = ndimage.distance_transform_edt(~fg, return_indices=True)
    dfg = d[iy, ix]
    behind = d > dfg * (1.0 + edge_rel)
    w = np.where(behind & (dist > 0), strength * np.exp(-dist / length_px), 0.0)
    return (1.0 - w) * d + w * dfg


def _smooth_field(H: int, W: int, corr_px: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-variance Gaussian random field with Gaussian correlation of length ``corr_px``."""
    # draw on a coarse grid and interpolate: cheap and smooth
    step = max(1.0, corr_px / 4.0)
    h, w = int(math.ceil(H / step)) + 8, int(math.ceil(W / step)) + 8
    g = rng.standard_normal((h, w)).astype(np.float32)
    g = cv2.GaussianBlur(g, (0, 0), corr_px / step / math.sqrt(2.0), borderType=cv2.BORDER_REFLECT)
    g = cv2.resize(g, (int(round(w * step)), int(round(h * step))), interpolation=cv2.INTER_CUBIC)
    o = int(4 * step)
    g = g[o:o + H, o:o + W].astype(np.float64)
    sd = g.std()
    return (g - g.mean()) / sd if sd > 0 else g


def _display(rgb: np.ndarray) -> np.ndarray:
    """Linear radiance -> display-referred [0, 1] (simple exposure to the 99th percentile and gamma 2.2),
    what a camera would hand to a network."""
    x = np.nan_to_num(np.asarray(rgb, np.float32))
    if x.ndim == 2:
        x = np.repeat(x[..., None], 3, axis=2)
    hi = float(np.percentile(x, 99)) or 1.0
    return np.clip(x / hi, 0.0, 1.0) ** (1 / 2.2)


# ---------------------------------------------------------------------------------------------------
# real models
TINY_FORMAT = "simsensors-tinycnn-v1"


class TinyModel:
    """A small CNN in the ``.npz`` format of :func:`save_tiny_model`, run with numpy.

    Layers: 2-D convolutions (weights ``(C_out, C_in, k, k)``, odd ``k``, zero padding 'same') each
    followed by ``relu`` or ``none``; the input is the RGB image resized to ``input_size`` (W, H),
    normalised by ``mean`` / ``std`` per channel, the output channel 0 times ``output_scale_m`` is the
    depth, resized to the caller's grid."""

    def __init__(self, layers, input_size, mean, std, output_scale_m):
        self.layers = layers
        self.input_size = tuple(int(x) for x in input_size)
        self.mean = np.asarray(mean, np.float32)
        self.std = np.asarray(std, np.float32)
        self.output_scale_m = float(output_scale_m)

    def forward(self, x: np.ndarray) -> np.ndarray:
        """``x`` (C, H, W) float32 -> (C_out, H, W)."""
        for w, b, act in self.layers:
            x = _conv2d_same(x, w, b)
            if act == "relu":
                x = np.maximum(x, 0.0)
        return x

    def predict(self, rgb01: np.ndarray) -> np.ndarray:
        H, W = rgb01.shape[:2]
        x = cv2.resize(np.asarray(rgb01, np.float32), self.input_size, interpolation=cv2.INTER_AREA)
        x = ((x - self.mean) / self.std).transpose(2, 0, 1)
        y = self.forward(x)[0] * self.output_scale_m
        return cv2.resize(y.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)


def _conv2d_same(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    cout, cin, k, _ = w.shape
    if x.shape[0] != cin:
        raise ValueError(f"layer expects {cin} input channels, got {x.shape[0]}")
    r = k // 2
    xp = np.pad(x, ((0, 0), (r, r), (r, r)))
    H, W = x.shape[1:]
    # im2col: (cin * k * k, H * W)
    cols = np.empty((cin, k, k, H, W), np.float32)
    for i in range(k):
        for j in range(k):
            cols[:, i, j] = xp[:, i:i + H, j:j + W]
    y = w.reshape(cout, -1).astype(np.float32) @ cols.reshape(cin * k * k, H * W)
    return (y + b.reshape(cout, 1)).reshape(cout, H, W)


def save_tiny_model(path, layers, input_size, mean=(0.0, 0.0, 0.0), std=(1.0, 1.0, 1.0),
                    output_scale_m=1.0) -> Path:
    """Write a tiny CNN: ``layers`` = [(weights (C_out, C_in, k, k), bias (C_out,), "relu"|"none"), ...]."""
    path = Path(path)
    arrays = {"format": np.array(TINY_FORMAT), "n_layers": np.array(len(layers)),
              "input_size": np.asarray(input_size, np.int64), "mean": np.asarray(mean, np.float32),
              "std": np.asarray(std, np.float32), "output_scale_m": np.array(float(output_scale_m))}
    for i, (w, b, act) in enumerate(layers):
        w = np.asarray(w, np.float32)
        if w.ndim != 4 or w.shape[2] != w.shape[3] or w.shape[2] % 2 == 0:
            raise ValueError(f"layer {i}: weights must be (C_out, C_in, k, k) with odd k, got {w.shape}")
        if act not in ("relu", "none"):
            raise ValueError(f"layer {i}: activation must be 'relu' or 'none', got {act!r}")
        arrays[f"w{i}"] = w
        arrays[f"b{i}"] = np.asarray(b, np.float32).reshape(w.shape[0])
        arrays[f"act{i}"] = np.array(act)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def load_tiny_model(path) -> TinyModel:
    with np.load(Path(path), allow_pickle=False) as z:
        fmt = str(z["format"]) if "format" in z else ""
        if fmt != TINY_FORMAT:
            raise ValueError(f"{path}: not a {TINY_FORMAT} file (format {fmt!r})")
        n = int(z["n_layers"])
        layers = [(z[f"w{i}"], z[f"b{i}"], str(z[f"act{i}"])) for i in range(n)]
        return TinyModel(layers, z["input_size"], z["mean"], z["std"], float(z["output_scale_m"]))


class OnnxModel:
    """An ONNX depth model: input NCHW float32 RGB in [0, 1] at the model's spatial size, output depth (m)."""

    def __init__(self, path):
        try:
            import onnxruntime as ort  # deferred: optional (pip install onnxruntime), only for .onnx models
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("ONNX monocular models need onnxruntime: pip install onnxruntime") from e
        self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        shape = inp.shape
        self.input_hw = (int(shape[2]) if isinstance(shape[2], int) else None,
                         int(shape[3]) if isinstance(shape[3], int) else None)

    def predict(self, rgb01: np.ndarray) -> np.ndarray:
        H, W = rgb01.shape[:2]
        h, w = self.input_hw
        x = np.asarray(rgb01, np.float32)
        if h and w:
            x = cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA)
        y = self.session.run(None, {self.input_name: x.transpose(2, 0, 1)[None]})[0]
        y = np.asarray(y, np.float32).reshape(y.shape[-2], y.shape[-1])
        return cv2.resize(y, (W, H), interpolation=cv2.INTER_LINEAR)


def load_model(path):
    """A real model by file type: ``.npz`` (numpy tiny CNN) or ``.onnx`` (onnxruntime)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return load_tiny_model(path)
    if suffix == ".onnx":
        return OnnxModel(path)
    raise ValueError(f"unknown model type {suffix!r}; use .npz or .onnx")


# ---------------------------------------------------------------------------------------------------
def nyu_like_metrics(params: MonocularParams | None = None, n_images: int = 200, seed: int = 0,
                     size=(160, 120)) -> dict:
    """Depth metrics of the behavioural model on synthetic NYU-like rooms (no rendering).

    Each image is a box room seen from inside (floor, walls, ceiling: planar depth), whose scale is
    drawn so that the per-image median depth is lognormal around 2.5 m with 0.3 spread in log (NYU v2
    indoor scenes, estimate). Returns :func:`simsensors.depth_scores.depth_metrics` over all pixels as a dict.
    """
    p = params or MonocularParams()
    model = Monocular(**{k: getattr(p, k) for k in p.__dataclass_fields__})
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x4E5955]))
    W, H = size
    f = 525.0 * W / 640.0
    u, v = np.meshgrid(np.arange(W) - (W - 1) / 2.0, np.arange(H) - (H - 1) / 2.0)
    rx, ry = u / f, v / f
    preds, gts = [], []
    for _ in range(n_images):
        # room: back wall at zb, side walls at +-xw, floor at +yf, ceiling at -yc (camera frame, y down)
        zb = rng.uniform(2.5, 6.0)
        xw, yf, yc = rng.uniform(1.2, 2.8), rng.uniform(0.9, 1.4), rng.uniform(1.0, 1.6)
        with np.errstate(divide="ignore"):
            cand = [np.full_like(rx, zb), np.where(rx > 0, xw / rx, np.inf), np.where(rx < 0, -xw / rx, np.inf),
                    np.where(ry > 0, yf / ry, np.inf), np.where(ry < 0, -yc / ry, np.inf)]
        d = np.min(np.stack(cand), axis=0)
        target = math.exp(math.log(2.5) + 0.3 * rng.standard_normal())
        d = d * (target / float(np.median(d)))
        pred, _ = model.error_model(d, None, rng)
        preds.append(pred.ravel())
        gts.append(d.ravel())
    return depth_metrics(np.concatenate(preds), np.concatenate(gts)).as_dict()
