"""The Mitsuba 3 backend: the only module (with its siblings in ``render/``) that imports mitsuba.

* Truth channels (z-depth, range, normals, instance and material ids) come from one 1-sample-per-pixel
  ``aov`` render whose sample sits exactly at each pixel centre (a stratified sampler without jitter,
  :func:`_truth_aov`). Mitsuba measures that depth from the near-clip plane along the ray (measured with
  Mitsuba 3.9: with the default 0.01 m near clip a plane at 1 m reads 0.990 m on the axis), so the offset
  ``near / cos`` is added back before the one range-to-depth conversion of :mod:`simsensors.geometry`.
  Imagers with non-square pixels cast explicit rays through the pixel centres instead
  (``scene.ray_intersect``); the tests hold both to 1e-5 m against analytic ray-plane and ray-sphere
  intersections (``tests/test_render_truth.py``).
* Image channels come from ``mi.render`` with a perspective sensor whose intrinsics reproduce the
  imager's K (square pixels) and whose pose is the imager's ``T_world_cam`` in Mitsuba's axes.
* Integrators are looked up in :mod:`simsensors.render.integrators`; custom ones (e.g. the ToF phasor
  integrator) register with :func:`register_integrator` there.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
import weakref

import numpy as np

from ..geometry import pixel_rays_cam, range_to_depth
from ..scene.materials import get_material, list_materials, material_index
from . import variant as _variant
from .integrators import _BUILDERS, get_integrator, register_integrator
from .request import RenderedView, RenderRequest
from .subsurface import apply_subsurface, dipole_mean_path_mm
from .textures import prefiltered_texture_image, texture_image

__all__ = ["render", "register_integrator", "mitsuba_scene", "CV_TO_MI"]

# OpenCV camera axes (x right, y down, z forward) -> Mitsuba camera axes (x left, y up, z forward)
CV_TO_MI = np.diag([-1.0, -1.0, 1.0, 1.0])

#: the registered builders (:mod:`simsensors.render.integrators`; :func:`get_integrator` loads a plugin's module)
_INTEGRATORS = _BUILDERS


def _mi():
    return _variant.activate()


# ---------------------------------------------------------------------------------------------------
# scene conversion
def _texture_dict(mi, app, uv_size_m, mat_name, footprint_m=None):
    base = np.asarray(app.reflectance, dtype=np.float32)
    if not app.texture or app.texture_contrast == 0:
        return {"type": "rgb", "value": base.tolist()}
    t = texture_image(app.texture, 512, seed=0)
    if footprint_m is not None and footprint_m > 0:
        # pre-integrate over the pixel footprint: a Gaussian with the standard deviation of a box one
        # footprint wide (w / sqrt(12)), in texels of this texture's tile. The renderer's own pixel-area
        # sampling comes on top (about sqrt 2 the pixel blur in all), and one footprint (the object's median)
        # serves the whole object: over-blurred where it is nearer, under-blurred where it is farther.
        texel_m = app.texture_scale_m / t.shape[0]
        t = prefiltered_texture_image(app.texture, 512, seed=0, sigma_texels=footprint_m / np.sqrt(12.0) / texel_m)
    img = base[None, None, :] * np.clip(1.0 + app.texture_contrast * t[..., None], 0.0, None)
    img = np.clip(img, 0.0, 1.0).astype(np.float32)
    su, sv = (uv_size_m[0] / app.texture_scale_m, uv_size_m[1] / app.texture_scale_m)
    return {"type": "bitmap", "bitmap": mi.Bitmap(img), "raw": True, "filter_type": "bilinear",
            "wrap_mode": "repeat", "to_uv": mi.ScalarTransform4f().scale([su, sv, 1.0])}


def _bsdf_dict(mi, mat_name: str, band: str, uv_size_m, footprint_m=None):
    app = get_material(mat_name).appearance(band)
    refl = _texture_dict(mi, app, uv_size_m, mat_name, footprint_m)
    if app.bsdf == "diffuse":
        return {"type": "diffuse", "reflectance": refl}
    if app.bsdf in ("roughplastic", "plastic"):
        d = {"type": app.bsdf, "diffuse_reflectance": refl, "int_ior": app.int_ior, "nonlinear": False}
        if app.bsdf == "roughplastic":
            d["alpha"] = app.alpha
            d["distribution"] = "ggx"
        return d
    d = {"type": app.bsdf, "eta": {"type": "rgb", "value": list(app.eta)},
         "k": {"type": "rgb", "value": list(app.k)},
         "specular_reflectance": {"type": "rgb", "value": list(app.reflectance)}}
    if app.bsdf == "roughconductor":
        d["alpha"] = app.alpha
        d["distribution"] = "ggx"
    return d


def _shape_dict(mi, prim, band, key, footprint_m=None):
    bsdf = _bsdf_dict(mi, prim.material, band, prim.uv_size_m, footprint_m)
    if prim.shape == "sphere":
        return {"type": "sphere", "center": list(prim.centre_m), "radius": float(prim.radius_m), "bsdf": bsdf}
    if prim.shape == "box":
        return {"type": "cube", "to_world": mi.ScalarTransform4f(prim.to_world.tolist()), "bsdf": bsdf}
    if prim.shape == "mesh":
        return _mesh(mi, prim, bsdf, key)
    raise ValueError(f"unknown primitive shape {prim.shape!r}")


def _light_dicts(mi, scene, band):
    out = {}
    for i, l in enumerate(scene.lights):
        s = 1.0 if band == "visible" else l.nir_fraction
        if s <= 0:
            continue
        if l.kind == "constant":
            out[f"light{i}"] = {"type": "constant", "radiance": {"type": "rgb", "value": [l.radiance * s] * 3}}
        elif l.kind == "point":
            out[f"light{i}"] = {"type": "point", "position": list(l.position_m),
                                "intensity": {"type": "rgb", "value": [l.intensity_w_sr * s] * 3}}
        elif l.kind == "spot":
            T = mi.ScalarTransform4f().look_at(origin=list(l.position_m), target=list(l.look_at_m),
                                               up=_any_up(l.position_m, l.look_at_m))
            out[f"light{i}"] = {"type": "spot", "to_world": T, "cutoff_angle": l.cutoff_deg,
                                "intensity": {"type": "rgb", "value": [l.intensity_w_sr * s] * 3}}
        elif l.kind == "area":
            # rectangle faces +z locally; look_at points its +z at the target
            T = (mi.ScalarTransform4f().look_at(origin=list(l.position_m), target=list(l.look_at_m),
                                                up=_any_up(l.position_m, l.look_at_m))
                 @ mi.ScalarTransform4f().scale([l.size_m / 2, l.size_m / 2, 1.0]))
            out[f"light{i}"] = {"type": "rectangle", "to_world": T,
                                "emitter": {"type": "area", "radiance": {"type": "rgb",
                                                                         "value": [l.radiance * s] * 3}},
                                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0] * 3}}}
    return out


def _any_up(p, t):
    d = np.asarray(t, float) - np.asarray(p, float)
    d /= np.linalg.norm(d)
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    return up.tolist()


#: Mitsuba textures of read-only projector patterns: {id(pattern): (weakref to it, variant, texture)}
_PROJECTOR_TEXTURES: dict = {}
_PROJECTOR_TEXTURES_MAX = 4


def _projector_texture(mi, pattern):
    """The projector's irradiance texture: a one-channel bitmap (raw values, nearest texel), which Mitsuba
    evaluates as the same value in every colour channel; the same image as an RGB bitmap of the pattern, bit
    for bit (``tests/test_render_truth.py::test_projector_texture_is_cached_per_read_only_pattern_and_renders_as_rgb``),
    at a third of the memory.

    A read-only float32 pattern (a device's fixed pattern, e.g. the D415's cached bitmap of 2680 x 1560
    texels) gets its texture built once per process and variant: building it took about 0.1 s per capture
    (copy, Bitmap, texture upload). Any other array is converted on every call, since it may change."""
    pat = np.asarray(pattern, dtype=np.float32)
    if pat.ndim != 2:
        raise ValueError(f"projector pattern must be (H, W), got {pat.shape}")
    # read-only, and no writable array underneath it (a read-only view of a writable base can still change)
    cacheable = pat is pattern
    b = pat
    while cacheable and isinstance(b, np.ndarray):
        cacheable = not b.flags.writeable
        b = b.base
    key = id(pat)
    if cacheable:
        hit = _PROJECTOR_TEXTURES.get(key)
        if hit is not None and hit[0]() is pat and hit[1] == mi.variant():
            return hit[2]
    bmp = mi.Bitmap(np.array(pat[..., None], dtype=np.float32, order="C"), mi.Bitmap.PixelFormat.Y)
    tex = mi.load_dict({"type": "bitmap", "bitmap": bmp, "raw": True, "filter_type": "nearest"})
    if cacheable:
        if len(_PROJECTOR_TEXTURES) >= _PROJECTOR_TEXTURES_MAX:
            _PROJECTOR_TEXTURES.pop(next(iter(_PROJECTOR_TEXTURES)))
        _PROJECTOR_TEXTURES[key] = (weakref.ref(pat), mi.variant(), tex)
    return tex


def _emitter_dicts(mi, emitters, band):
    out = {}
    for i, e in enumerate(emitters):
        if e.band != band:
            continue
        kind = type(e).__name__
        if kind == "ProjectorEmitter":
            out[f"emitter{i}"] = {"type": "projector",
                                  "to_world": mi.ScalarTransform4f((e.T_world_emitter @ CV_TO_MI).tolist()),
                                  "fov": float(e.fov_x_deg),
                                  "irradiance": _projector_texture(mi, e.pattern),
                                  "scale": float(e.intensity), "sampling_weight": float(e.sampling_weight)}
        elif kind == "PointEmitter":
            out[f"emitter{i}"] = {"type": "point", "position": list(e.position_m),
                                  "intensity": {"type": "rgb", "value": [e.intensity_w_sr] * 3}}
        elif kind == "SpotEmitter":
            out[f"emitter{i}"] = {"type": "spot",
                                  "to_world": mi.ScalarTransform4f((e.T_world_emitter @ CV_TO_MI).tolist()),
                                  "cutoff_angle": float(e.cutoff_deg), "beam_width": float(e.beam_width_deg),
                                  "intensity": {"type": "rgb", "value": [e.intensity_w_sr] * 3}}
        else:
            raise TypeError(f"unknown emitter type {kind}")
    return out


_SCENE_CACHE: dict = {}
_SCENE_CACHE_MAX = 4


def _cached_truth_scene(scene):
    """Geometry-only Mitsuba scene for truth rays, cached per Scene object (scenes are immutable)."""
    key = id(scene)
    hit = _SCENE_CACHE.get(key)
    if hit is not None and hit[0]() is scene:
        return hit[1]
    built = mitsuba_scene(scene, "visible", (), use_scene_lights=False)
    if len(_SCENE_CACHE) >= _SCENE_CACHE_MAX:
        _SCENE_CACHE.pop(next(iter(_SCENE_CACHE)))
    _SCENE_CACHE[key] = (weakref.ref(scene), built)
    return built


def mitsuba_scene(scene, band: str = "visible", emitters=(), use_scene_lights: bool = True, footprints=None):
    """Build the Mitsuba scene of a :class:`~simsensors.scene.Scene` for one band.

    ``footprints`` (optional) maps instance ids to the pixel footprint in metres that their textures are
    prefiltered to (:func:`pixel_footprints`). Returns ``(mi_scene, lookup)`` where ``lookup`` maps Mitsuba
    shape registry ids to ``(instance_id, material_id)`` as an ``(M, 2)`` int32 array.
    """
    mi = _mi()
    d = {"type": "scene"}
    meta = {}
    footprints = footprints or {}
    for k, prim in enumerate(scene.primitives()):
        key = f"p{k:05d}"
        d[key] = _shape_dict(mi, prim, band, key, footprints.get(int(prim.instance_id)))
        meta[key] = (prim.instance_id, material_index(prim.material))
    if use_scene_lights:
        d.update(_light_dicts(mi, scene, band))
    d.update(_emitter_dicts(mi, emitters, band))
    # optimize=False: Mitsuba 3.9 otherwise merges meshes that share a BSDF (e.g. several boxes of one
    # material) into one unnamed shape, which loses their instance ids. parallel=False: shapes are then
    # created in key order, so their registry ids (the ``shape_index`` AOV) keep the same order in every
    # build; with parallel loading the order varied and so did the denoiser's grouping of pixels
    # (non-deterministic passive images; tests/test_oak.py::test_deterministic_on_a_scene_of_many_shapes)
    mis = mi.load_dict(d, optimize=False, parallel=False)
    lookup = _shape_lookup(mi, mis, meta)
    return mis, lookup


def _mesh(mi, prim, bsdf, key):
    """A Mitsuba mesh built from the primitive's arrays (world frame), with its BSDF attached."""
    v = np.asarray(prim.vertices_m, dtype=np.float64)
    vw = (v @ prim.to_world[:3, :3].T + prim.to_world[:3, 3]).astype(np.float32)
    f = np.asarray(prim.faces, dtype=np.uint32)
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh(key, vertex_count=len(vw), face_count=len(f), props=props, has_vertex_normals=False,
                has_vertex_texcoords=False)
    params = mi.traverse(m)
    params["vertex_positions"] = mi.Float(vw.ravel())
    params["faces"] = mi.UInt32(f.ravel())
    params.update()
    return m


def _shape_lookup(mi, mis, meta):
    import drjit as dr  # deferred: Dr.Jit loads after variant.activate() has found libLLVM
    shapes = mis.shapes()
    rows = []
    for s in shapes:
        rid = int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]) if not mi.variant().startswith("scalar") else 0
        key = s.id()
        if key in meta:
            rows.append((rid, *meta[key]))
    max_id = max([r[0] for r in rows], default=0)
    lut = np.zeros((max_id + 1, 2), dtype=np.int32)
    for rid, inst, mat in rows:
        lut[rid] = (inst, mat)
    return lut


# ---------------------------------------------------------------------------------------------------
# truth by exact pixel-centre rays
def _pixel_rays_dr(mi, imager):
    """World-space unit rays through every pixel centre (row-major), built on the Dr.Jit side.

    Same convention as :func:`simsensors.geometry.pixel_rays_cam` (pixel (u, v) centred at (u, v))."""
    import drjit as dr  # deferred: Dr.Jit loads after variant.activate() has found libLLVM
    K = imager.intrinsics
    idx = dr.arange(mi.UInt32, K.width * K.height)
    u = mi.Float(idx % K.width)
    v = mi.Float(idx // K.width)
    d_cam = dr.normalize(mi.Vector3f((u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0))
    R = imager.T_world_cam[:3, :3]
    d = mi.Vector3f(R[0, 0] * d_cam.x + R[0, 1] * d_cam.y + R[0, 2] * d_cam.z,
                    R[1, 0] * d_cam.x + R[1, 1] * d_cam.y + R[1, 2] * d_cam.z,
                    R[2, 0] * d_cam.x + R[2, 1] * d_cam.y + R[2, 2] * d_cam.z)
    o = mi.Point3f(*[float(x) for x in imager.T_world_cam[:3, 3]])
    return mi.Ray3f(o, d), d


def _truth(mi, mis, lut, imager):
    """Exact truth by one fused Dr.Jit kernel: pixel-centre rays, intersection, camera-frame normals facing
    the camera, instance/material ids by table lookup. Only the range -> depth conversion is numpy
    (:func:`simsensors.geometry.range_to_depth`, the one place for it)."""
    import drjit as dr  # deferred: Dr.Jit loads after variant.activate() has found libLLVM
    K = imager.intrinsics
    want_n = "normals" in imager.channels
    want_id = "instance" in imager.channels or "material" in imager.channels
    ray, d = _pixel_rays_dr(mi, imager)
    si = mis.ray_intersect(ray) if want_n else mis.ray_intersect_preliminary(ray)
    valid = si.is_valid()
    outs = [dr.select(valid, si.t, dr.nan)]
    if want_n:
        n = dr.select(dr.dot(si.n, d) > 0, -si.n, si.n)
        R = imager.T_world_cam[:3, :3]  # n_cam = R^T n_world
        n_cam = [dr.select(valid, R[0, j] * n.x + R[1, j] * n.y + R[2, j] * n.z, dr.nan) for j in range(3)]
        outs += n_cam
    if want_id:
        sid = dr.reinterpret_array(mi.UInt32, si.shape)
        ok = valid & (sid < len(lut))
        outs.append(dr.gather(mi.Int32, mi.Int32(lut[:, 0]), sid, ok))
        outs.append(dr.gather(mi.Int32, mi.Int32(lut[:, 1]), sid, ok))
    dr.eval(*outs)
    shape = (K.height, K.width)
    rng_m = outs[0].numpy().reshape(shape)
    out = {"range": rng_m, "depth": range_to_depth(rng_m, K)}
    k = 1
    if want_n:
        out["normals"] = np.stack([outs[1].numpy(), outs[2].numpy(), outs[3].numpy()], axis=-1).reshape(shape + (3,))
        k = 4
    if want_id:
        out["instance"] = outs[k].numpy().reshape(shape)
        out["material"] = outs[k + 1].numpy().reshape(shape)
    return out


_TRUTH_NEAR_CLIP_M = 1e-4


def _truth_aov(mi, mis, lut, imager):
    """Exact truth from one 1-spp ``aov`` render whose single sample sits at each pixel centre
    (stratified sampler without jitter). Mitsuba measures that depth from the near-clip plane
    (d = range - near / cos(theta); measured: a plane at 1 m reads 0.990 m on the axis with a 0.01 m near
    clip), so the offset is added back; normals are flipped to
    face the camera and rotated into the camera frame here. Agrees with the ray path to < 1e-6 m."""
    K = imager.intrinsics
    sensor = _sensor(mi, imager, spp=1, near_clip=_TRUTH_NEAR_CLIP_M,
                     sampler={"type": "stratified", "jitter": False, "sample_count": 1})
    integ = mi.load_dict({"type": "aov", "aovs": "dd:depth,nn:geo_normal,si:shape_index"})
    img = np.asarray(mi.render(mis, sensor=sensor, integrator=integ, spp=1))
    d_cam = pixel_rays_cam_cached(K)
    raw = img[..., 0]
    hit = raw > 0
    rng_m = raw + np.float32(_TRUTH_NEAR_CLIP_M) * _inv_cos_cached(K)
    rng_m[~hit] = np.nan
    out = {"range": rng_m, "depth": range_to_depth(rng_m, K)}
    if "normals" in imager.channels:
        # computed on first access (most captures never look at them)
        out["normals"] = functools.partial(_camera_normals, img[..., 1:4], imager.T_world_cam[:3, :3], d_cam, hit)
    if "instance" in imager.channels or "material" in imager.channels:
        if mi.variant().startswith("scalar"):
            sid = np.zeros(hit.shape, np.int32)
        else:
            sid = img[..., 4].astype(np.int32)
            sid[sid >= len(lut)] = 0
        out["instance"] = np.take(np.ascontiguousarray(lut[:, 0]), sid)
        out["material"] = np.take(np.ascontiguousarray(lut[:, 1]), sid)
    return out


def _camera_normals(n_world, R, d_cam, hit):
    """World normals (H, W, 3) -> camera frame (n_cam = R^T n_world), flipped to face the camera,
    NaN where nothing was hit."""
    R = np.asarray(R, np.float32)
    n = np.empty(n_world.shape, np.float32)
    for j in range(3):
        n[..., j] = n_world[..., 0] * R[0, j] + n_world[..., 1] * R[1, j] + n_world[..., 2] * R[2, j]
    facing = n[..., 0] * d_cam[..., 0] + n[..., 1] * d_cam[..., 1] + n[..., 2] * d_cam[..., 2]
    sign = np.where(facing > 0, np.float32(-1), np.float32(1))
    sign[~hit] = np.nan
    n *= sign[..., None]
    return n


@functools.lru_cache(maxsize=8)
def _inv_cos_cached(K):
    d = (1.0 / pixel_rays_cam_cached(K)[..., 2]).astype(np.float32)
    d.flags.writeable = False
    return d


@functools.lru_cache(maxsize=8)
def pixel_rays_cam_cached(K):
    d = pixel_rays_cam(K).astype(np.float32)
    d.flags.writeable = False
    return d


def _truth_any(mi, mis, lut, imager):
    K = imager.intrinsics
    square = abs(K.fx - K.fy) <= 1e-6 * K.fx
    if square:
        return _truth_aov(mi, mis, lut, imager)
    if mi.variant().startswith("scalar"):
        raise ValueError(f"imager {imager.name!r}: non-square pixels (fx != fy) need a JIT variant "
                         f"(llvm_ad_rgb or cuda_ad_rgb) for truth")
    return _truth(mi, mis, lut, imager)


# ---------------------------------------------------------------------------------------------------
# image channels
def _sensor(mi, imager, spp, near_clip=1e-3, sampler=None):
    K = imager.intrinsics
    if abs(K.fx - K.fy) > 1e-6 * K.fx:
        raise ValueError(f"imager {imager.name!r}: the Mitsuba perspective sensor needs square pixels "
                         f"(fx == fy), got fx={K.fx}, fy={K.fy}")
    fov_x = math.degrees(2 * math.atan(K.width / (2 * K.fx)))
    # Mitsuba's film coordinate x_mi = u + 0.5; its principal point offset is a fraction of the
    # image size, positive towards the image left/top (checked against pixel-centre rays in tests).
    ppx = 0.5 - (K.cx + 0.5) / K.width
    ppy = 0.5 - (K.cy + 0.5) / K.height
    return mi.load_dict({
        "type": "perspective", "fov": fov_x, "fov_axis": "x",
        "principal_point_offset_x": ppx, "principal_point_offset_y": ppy,
        "near_clip": near_clip, "far_clip": 1e4,
        "to_world": mi.ScalarTransform4f((imager.T_world_cam @ CV_TO_MI).tolist()),
        "sampler": sampler or {"type": "independent", "sample_count": spp},
        "film": {"type": "hdrfilm", "width": K.width, "height": K.height, "rfilter": {"type": "box"},
                 "pixel_format": "rgb", "component_format": "float32"},
    })


@register_integrator("direct")
def _direct(mi, imager, request):
    p = dict(imager.integrator_params)
    integ = mi.load_dict({"type": "direct", **p})
    return integ, lambda img: {"radiance": img}


@register_integrator("path")
def _path(mi, imager, request):
    p = {"max_depth": 3, **imager.integrator_params}
    integ = mi.load_dict({"type": "path", **p})
    return integ, lambda img: {"radiance": img}


#: the feature channels the Monte Carlo denoiser reads (:func:`_denoised`)
_DENOISE_AOVS = "alb:albedo,dd:depth,nn:sh_normal,si:shape_index"


def _images(mi, mis, imager, request, lut=None, centre_shape_index=None):
    integ, post = get_integrator(imager.integrator)(mi, imager, request)
    if hasattr(integ, "set_shape_delays") and lut is not None:
        integ.set_shape_delays(_subsurface_delays_m(request.scene, imager.band, lut))
    denoise = bool(getattr(imager, "denoise", False))
    if denoise:
        if imager.integrator not in ("direct", "path"):
            raise ValueError(f"imager {imager.name!r}: denoise works with the 'direct' and 'path' integrators, "
                             f"not {imager.integrator!r}")
        aov = mi.load_dict({"type": "aov", "aovs": _DENOISE_AOVS})
    sampler = getattr(imager, "sampler", "independent")
    sensor = _sensor(mi, imager, imager.spp, sampler={"type": sampler, "sample_count": imager.spp})
    seed = (int(request.seed) * 1000003 + sum(map(ord, imager.name))) % (2 ** 31)
    img = np.array(mi.render(mis, sensor=sensor, integrator=integ, spp=imager.spp, seed=seed), dtype=np.float32)
    if denoise:
        # the AOVs in a render of their own, same sensor, sampler and seed: the channels of the aov integrator
        # wrapped around ``integ`` (it draws no samples of its own), the radiance and shape index bit for bit,
        # albedo / depth / normal to float32 rounding (tests/test_denoise.py),
        # and 0.20 s instead of 0.32 s for a 640 x 480 image at 4 spp (the wrapped render is slower than
        # its two parts, measured with Mitsuba 3.9.1, LLVM, 2 cores)
        feats = np.array(mi.render(mis, sensor=sensor, integrator=aov, spp=imager.spp, seed=seed), dtype=np.float32)
        img = np.concatenate([img[..., :3], feats], axis=-1)
        img = _denoised(imager, img, lut, imager.band, centre_shape_index)
    chans = post(img)
    if "radiance" in chans and imager.band == "nir" and chans["radiance"].ndim == 3:
        chans["radiance"] = chans["radiance"][..., :3].mean(axis=-1)
    return chans


def _aov_points_cam(K, aov_depth, near_clip_m: float = 1e-3):
    """Camera-frame points (H, W, 3) from an ``aov`` ``depth`` channel rendered with :func:`_sensor`'s near
    clip: Mitsuba's value is the ray distance less ``near / cos(theta)`` (see :func:`_truth_aov`)."""
    rng_m = np.asarray(aov_depth, np.float32) + np.float32(near_clip_m) * _inv_cos_cached(K)
    return pixel_rays_cam_cached(K) * rng_m[..., None]


def _conductor_materials(band: str) -> np.ndarray:
    """Boolean table over material ids (0 = background): True where the band's BSDF is a (rough) conductor.
    Built anew on every call (a few dozen lookups): the registry can change between renders (a material
    registered or replaced shifts the ids or changes a BSDF), and a cached table went stale then."""
    names = list_materials()
    out = np.zeros(len(names) + 1, bool)
    for i, n in enumerate(names):
        out[i + 1] = get_material(n).appearance(band).bsdf in ("conductor", "roughconductor")
    return out


def _denoised(imager, img, lut=None, band: str = "visible", centre_shape_index=None):
    """Radiance of an ``aov``-wrapped render (RGB, albedo, depth, normal, shape index channels) with its
    Monte Carlo noise filtered out (:func:`simsensors.render.denoise.denoise_demodulated`). The AOVs are
    averages over the pixel's samples: at depth edges they mix surfaces, and such pixels (normal shorter
    than 0.99, or a fractional shape index) are left unfiltered. Conductors are left unfiltered too: Mitsuba's
    albedo of a rough conductor is its lobe evaluated towards the normal, which depends on the view and is
    no demodulation factor (measured: 0.03-80 across an aluminium sphere).

    A pixel whose samples hit two shapes can average to the index of a third shape. ``centre_shape_index`` (the
    shape index at the pixel centre in the same scene build, :func:`_centre_shape_index`) catches that: the
    averaged index must equal the centre's. Without it the grouping of such pixels depended on how Mitsuba
    numbered the shapes, which varies with the process's history (study results differed between runs;
    ``tests/test_oak.py::test_denoised_pair_does_not_depend_on_the_process_history``)."""
    from .denoise import denoise_aov_image  # deferred: numba kernels load only when an image is denoised
    excluded = None
    if lut is not None and len(lut):
        table = _conductor_materials(band)
        mat = np.asarray(lut)[:, 1]
        excluded = table[np.clip(mat, 0, len(table) - 1)]        # per Mitsuba shape index
    K = imager.intrinsics
    return denoise_aov_image(img, pixel_rays_cam_cached(K), _inv_cos_cached(K), 1e-3,
                             np.asarray(imager.T_world_cam, np.float32)[:3, :3], excluded, centre_shape_index)


def _centre_shape_index(mi, mis, imager):
    """Mitsuba's shape index at every pixel centre of ``mis`` itself (one 1-spp ``aov`` render, no jitter):
    the same numbering as the image's averaged ``shape_index`` channel. 0 where nothing is hit."""
    if mi.variant().startswith("scalar"):
        return None
    sensor = _sensor(mi, imager, spp=1, near_clip=_TRUTH_NEAR_CLIP_M,
                     sampler={"type": "stratified", "jitter": False, "sample_count": 1})
    integ = mi.load_dict({"type": "aov", "aovs": "si:shape_index"})
    return np.asarray(mi.render(mis, sensor=sensor, integrator=integ, spp=1))[..., 0].copy()


def _subsurface_coeffs(scene, band: str) -> dict:
    """{material id: (mu_s', mu_a, eta)} of the scene's materials with subsurface transport in ``band``."""
    out = {}
    for prim in scene.primitives():
        app = get_material(prim.material).appearance(band)
        if app.has_subsurface:
            out[material_index(prim.material)] = (float(app.subsurface_mu_s_prime_per_mm),
                                                  float(app.subsurface_mu_a_per_mm), float(app.int_ior))
    return out


def _subsurface_delays_m(scene, band: str, lut) -> np.ndarray:
    """Per Mitsuba shape registry id (the rows of ``lut``): the extra optical path in metres that light
    reflected by a translucent material travels inside it, ``eta * mean path`` of the dipole
    (:func:`simsensors.render.subsurface.dipole_mean_path_mm`); 0 for opaque shapes. Time-of-flight
    integrators add it per vertex (:meth:`simsensors.render.tof` ``set_shape_delays``)."""
    lut = np.asarray(lut)
    out = np.zeros(len(lut), np.float32)
    for mid, (mus, mua, eta) in _subsurface_coeffs(scene, band).items():
        out[lut[:, 1] == mid] = eta * dipole_mean_path_mm(mus, mua, eta) * 1e-3
    return out


def _with_subsurface(mi, scene, imager, radiance, coeffs, truth=None):
    """The imager's radiance with subsurface transport applied (:mod:`simsensors.render.subsurface`), from
    a pixel-centre truth render of depth, normals, instance and material (``truth`` when it has them all)."""
    need = ("depth", "normals", "instance", "material")
    tr = truth
    if tr is None or not all(tr.get(k) is not None for k in need):
        mis, lut = _cached_truth_scene(scene)
        tr = _truth_any(mi, mis, lut, dataclasses.replace(imager, channels=need))
    n = tr["normals"]() if callable(tr["normals"]) else tr["normals"]
    return apply_subsurface(radiance, imager.intrinsics, tr["depth"], n, tr["instance"], tr["material"], coeffs)


def _has_textures(scene, band: str) -> bool:
    """Whether any primitive's material has a texture in ``band`` (otherwise there is nothing to prefilter)."""
    for prim in scene.primitives():
        app = get_material(prim.material).appearance(band)
        if app.texture and app.texture_contrast != 0:
            return True
    return False


def pixel_footprints(mi, scene, imager, stride: int = 4, truth=None) -> dict:
    """Median pixel footprint (metres on the surface) of every object instance the imager sees.

    A pixel at angle ``phi`` off the optical axis subtends ``cos^3(phi) / f^2`` sr; at range ``r`` on a
    surface seen at incidence ``theta`` that is an area ``r^2 cos^3(phi) / (f^2 cos(theta))``, whose square
    root is the isotropic footprint (``z / f`` everywhere on a plane facing the camera). Measured on every
    ``stride``-th pixel of a pixel-centre truth render.
    """
    tr = truth
    if tr is None or not all(k in tr for k in ("range", "normals", "instance")):
        mis, lut = _cached_truth_scene(scene)
        probe = dataclasses.replace(imager, channels=("range", "normals", "instance"))
        tr = _truth_any(mi, mis, lut, probe)
    K = imager.intrinsics
    s = (slice(None, None, stride), slice(None, None, stride))
    rng_m = tr["range"][s]
    n = tr["normals"]() if callable(tr["normals"]) else tr["normals"]
    d_cam = pixel_rays_cam_cached(K)
    cos = np.abs(np.sum(n[s] * d_cam[s], axis=-1))
    inst = tr["instance"][s]
    ok = np.isfinite(rng_m) & np.isfinite(cos) & (cos > 1e-3)
    cos_phi = d_cam[s][..., 2][ok]
    fp = rng_m[ok] * np.sqrt(cos_phi ** 3 / cos[ok]) / np.sqrt(K.fx * K.fy)
    ids = inst[ok]
    out = {}
    for i in np.unique(ids):
        out[int(i)] = float(np.median(fp[ids == i]))
    return out


def render(request: RenderRequest) -> dict:
    """Render every imager of ``request``; returns ``{imager.name: RenderedView}``."""
    mi = _variant.activate(request.variant)
    views = {}
    cache = {}
    for imager in request.imagers:
        t0 = time.perf_counter()
        truth_wanted = [c for c in imager.channels if c in ("depth", "range", "normals", "instance", "material")]
        image_wanted = [c for c in imager.channels if c not in truth_wanted]
        key_img = (imager.band,)
        timings = {}
        v = RenderedView(imager.name, imager.intrinsics, imager.T_world_cam)
        tr = None
        if truth_wanted:
            mis, lut = _cached_truth_scene(request.scene)
            tr = _truth_any(mi, mis, lut, imager)
            v.depth_m, v.range_m = tr["depth"], tr["range"]
            v.normals_cam = tr.get("normals") if "normals" in imager.channels else None
            v.instance_id = tr.get("instance") if "instance" in imager.channels else None
            v.material_id = tr.get("material") if "material" in imager.channels else None
            timings["truth"] = time.perf_counter() - t0
        if image_wanted:
            t1 = time.perf_counter()
            if key_img not in cache:
                # textures prefiltered to the footprints of the first imager of the band: the imagers of a
                # stereo pair then see the same scene (a per-view prefilter would differ between them)
                fps = (pixel_footprints(mi, request.scene, imager, truth=tr)
                       if request.texture_prefilter and _has_textures(request.scene, imager.band) else None)
                cache[key_img] = mitsuba_scene(request.scene, imager.band, request.emitters,
                                               request.use_scene_lights, footprints=fps)
            mis, lut_img = cache[key_img]
            centre = _centre_shape_index(mi, mis, imager) if getattr(imager, "denoise", False) else None
            chans = _images(mi, mis, imager, request, lut_img, centre)
            coeffs = _subsurface_coeffs(request.scene, imager.band)
            if coeffs and chans.get("radiance") is not None and imager.integrator != "tof":
                chans["radiance"] = _with_subsurface(mi, request.scene, imager, chans["radiance"], coeffs, tr)
            v.radiance = chans.pop("radiance", None)
            v.extra.update(chans)
            timings["images"] = time.perf_counter() - t1
        v.timings_s = timings
        views[imager.name] = v
    return views
