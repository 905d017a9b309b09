"""Time-of-flight light transport: a Mitsuba 3 integrator that follows the light of the camera's own LEDs.

What it computes
----------------
For every pixel the integrator traces paths from the camera through up to ``max_depth`` surface
vertices and connects every vertex to the ToF illuminator (next-event estimation; mirror-like lobes
reach the LEDs through BSDF sampling, so smooth metals return their LED glints). Camera rays start
at the optical centre and cover the pixel footprint in stratified jittered samples, so a pixel on a
depth edge integrates foreground and background in proportion to their areas; at the first vertex
the LED bank is stratified over the pixel's samples too (the banks' path lengths differ by up to
~2 cm at the image corners, so a random bank choice would leave mm-level noise in the mean path). Each
connected path carries a weight ``w`` (returned radiance, linear, arbitrary units) and its optical length
``L`` (camera -> x1 -> ... -> xk -> LED, metres). Per pixel it accumulates, separately for one-bounce paths
(``direct_``) and longer ones (``indirect_``),

* ``amplitude`` : sum w                                   (returned NIR light)
* ``pathlen_w`` : sum w * L                               (mean path = pathlen_w / amplitude)
* ``gate<j>``   : sum w * g_j(L / c)                      (pulsed ToF: charge in gate j)
* ``cw<k>_re``, ``cw<k>_im`` : sum w * (cos, sin)(2 pi f_k L / c)    (CW phasors, optional)

and returns the totals ``direct + indirect`` under the plain names. ``g_j(tau)`` is the overlap of a
rectangular light pulse of width ``pulse_ns`` delayed by ``tau`` with the rectangular gate
``[start_ns, start_ns + width_ns]``, as a share of the pulse energy (:func:`gate_response`). Every path
adds linearly, so multipath interference (longer, weaker paths), mixed pixels at depth edges and
specular glints or dropouts come out of the light transport and not from rules.

Translucent materials (``Appearance`` subsurface fields): light they reflect has travelled the mean path
of their diffusion profile inside them at c / n, so every path gets ``n x mean path`` added at each
vertex on such a shape (``set_shape_delays``, a table over the Mitsuba shape registry ids that the
backend fills from the materials; ``hit_range`` stays geometric).

Also returned: ``coverage`` (share of the pixel's samples that hit a surface), ``hit_range`` (mean
range of the first hit over those samples, m) and, with ``ambient``, the radiance that the scene's own
(room) lights in the NIR band send back from the first hit (``ambient``; shot noise only, the
camera's background gate removes its mean).

Variance reduction (rendering only, not sensor physics): the indirect channels are much noisier per
sample than the direct ones, and a static scene renders once per capture, so their Monte Carlo noise
would be frozen into every frame. ``denoise_radius_px`` > 0 filters the indirect channels with a
guided filter (He, Sun & Tang 2013, "Guided Image Filtering", IEEE TPAMI 35(6)) whose guide is
``hit_range``; it is linear in its input, so the relations between channels (gate0 + gate1 =
amplitude inside the gate window) hold after filtering, and it follows depth edges of the guide.
Its window is small (a room's indirect light on a board 3 m away still varies in blobs of 20-40 px from
the sample noise), and a wider window smooths the structure of a curved object (the mirrored holder on a
20 px metal sphere). ``denoise_filter="edge_aware"`` therefore passes the guided result through a second
guided filter (guide: the range again) whose box is an a-trous smoothing along surfaces
(:func:`simsensors.render.denoise.atrous_linear_filter`: weights from the first hits' normals and tangent
planes only, so it is linear too). On a flat board its wide support (dilations up to
``2 ** (denoise_iterations - 1)`` px) averages the blobs away while the regression on the range keeps the
multipath gradient of a tilted board; on a sphere the normals change within a few pixels and it leaves the
guided result nearly as it is. Pixels whose samples did not
all hit one shape with one normal (depth edges) keep the guided result. The geometry comes from extra
per-pixel sums (``GEOMETRY_CHANNELS``: camera-frame normal facing the camera, shape registry id + 1, and
the count of samples whose shape differs from the pixel's first sample's, which is exact where a mean id
is not: half of shape 3 and half of shape 7 average to a whole 5), which the post-processing drops again.
The pass needs the guided filter on (``denoise_radius_px`` > 0) and does nothing without it.
``indirect_fraction`` < 1 continues only that share of the paths past the first vertex (weight 1/q,
unbiased) to save rays; likewise, past ``rr_depth`` vertices (0 = never) a path continues with
probability ``rr_survival`` at every further vertex (Russian roulette, weight 1 / rr_survival, unbiased),
so that the high orders of inter-reflection in a closed room cost few rays.

The illuminator is built here from ``integrator_params`` (it is not an emitter of the Mitsuba scene):
rectangular LED banks in the camera frame emitting towards the camera's +z, radiant intensity per
bank ``I(theta) = intensity_w_sr * cos(theta) ** profile_exponent`` spread uniformly over the bank.
Ray casting, BSDF evaluation and sampling are Mitsuba's.

Parameters (``Imager.integrator_params``)
-----------------------------------------
max_depth : int
    Surface vertices per path; 1 = direct only (no multipath), 3 = up to two inter-reflections.
leds : list of dict
    ``{"centre_m": (x, y, z) camera frame, "size_m": (w, h), "intensity_w_sr": I0}``.
profile_exponent : float
    LED beam profile exponent m (``cos^m``).
pulse_ns : float; gates : list of (start_ns, width_ns)
    Pulsed scheme (see above); ``gates = ()`` disables it.
cw_freqs_mhz : list of float
    Continuous-wave frequencies for phasor channels (default none).
ambient : bool
indirect_fraction : float in (0, 1]
rr_depth : int; rr_survival : float in (0, 1]
denoise_radius_px : int (0 = off); denoise_eps_m : float (guided-filter regulariser, metres)
denoise_filter : "guided" | "edge_aware"; denoise_iterations : int (edge_aware dilations)
denoise_plane_tol : float (share of the range); denoise_normal_power : power of two (edge_aware weights)

Channels land in ``RenderedView.extra`` as ``(H, W)`` float32.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .denoise import atrous_linear_filter, atrous_linear_weights, normal_power_exponent
from .integrators import register_integrator
from .mitsuba_backend import pixel_rays_cam_cached

__all__ = ["C_M_PER_NS", "GEOMETRY_CHANNELS", "gate_response", "DEFAULT_LEDS", "DEFAULTS", "tof_config",
           "guided_filter", "linear_channels"]

C_M_PER_NS = 0.299792458  # speed of light in vacuum, m/ns (SI definition; air n ~ 1.0003 ignored)

# Two LED banks beside the lens (the Basler ToF640 has 8 NIR LEDs at the front; thesis section 2.7.2).
# Positions and sizes are estimates from product photographs (4 LEDs in a column on each side).
DEFAULT_LEDS = (
    {"centre_m": (-0.035, 0.0, 0.0), "size_m": (0.012, 0.040), "intensity_w_sr": 0.5},
    {"centre_m": (0.035, 0.0, 0.0), "size_m": (0.012, 0.040), "intensity_w_sr": 0.5},
)

DEFAULTS = {
    "max_depth": 3,
    "leds": DEFAULT_LEDS,
    "profile_exponent": 1.0,
    "pulse_ns": 40.0,
    "gates": ((0.0, 40.0), (40.0, 40.0)),
    "cw_freqs_mhz": (),
    "ambient": False,
    "indirect_fraction": 1.0,
    "rr_depth": 0,
    "rr_survival": 1.0,
    "denoise_radius_px": 0,
    "denoise_eps_m": 0.002,
    "denoise_filter": "guided",
    "denoise_iterations": 5,
    "denoise_plane_tol": 0.003,
    "denoise_normal_power": 64.0,
}

#: the first-hit geometry the edge-aware filter reads (camera-frame normal sums, shape id sum, count of the
#: samples on another shape than the pixel's first sample)
GEOMETRY_CHANNELS = ("hit_normal_x", "hit_normal_y", "hit_normal_z", "hit_shape", "hit_shape_mixed")


def gate_response(tau_ns, pulse_ns: float, start_ns: float, width_ns: float):
    """Share of a rectangular pulse ``[tau, tau + pulse]`` that falls into the gate
    ``[start, start + width]`` (numpy; the integrator evaluates the same formula in Dr.Jit)."""
    tau = np.asarray(tau_ns, dtype=np.float64)
    ov = np.minimum(tau + pulse_ns, start_ns + width_ns) - np.maximum(tau, start_ns)
    return np.maximum(ov, 0.0) / pulse_ns


def linear_channels(cfg: dict) -> list[str]:
    """Names of the channels that add linearly over paths, for a completed config."""
    names = ["amplitude", "pathlen_w"] + [f"gate{j}" for j in range(len(cfg["gates"]))]
    for k in range(len(cfg["cw_freqs_mhz"])):
        names += [f"cw{k}_re", f"cw{k}_im"]
    return names


def tof_config(params: dict) -> dict:
    """Complete and validate integrator parameters (see the module docstring)."""
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"tof integrator: unknown parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    cfg = {**DEFAULTS, **params}
    cfg["max_depth"] = int(cfg["max_depth"])
    if cfg["max_depth"] < 1:
        raise ValueError(f"tof integrator: max_depth must be >= 1, got {cfg['max_depth']}")
    if not cfg["leds"]:
        raise ValueError("tof integrator: needs at least one LED bank")
    cfg["gates"] = tuple((float(a), float(g)) for a, g in cfg["gates"])
    cfg["cw_freqs_mhz"] = tuple(float(f) for f in cfg["cw_freqs_mhz"])
    cfg["indirect_fraction"] = float(cfg["indirect_fraction"])
    if not 0.0 < cfg["indirect_fraction"] <= 1.0:
        raise ValueError("tof integrator: indirect_fraction must be in (0, 1]")
    if cfg["pulse_ns"] <= 0:
        raise ValueError("tof integrator: pulse_ns must be positive")
    cfg["denoise_radius_px"] = int(cfg["denoise_radius_px"])
    if cfg["denoise_filter"] not in ("guided", "edge_aware"):
        raise ValueError(f"tof integrator: denoise_filter must be 'guided' or 'edge_aware', "
                         f"got {cfg['denoise_filter']!r}")
    if int(cfg["denoise_iterations"]) != cfg["denoise_iterations"]:
        raise ValueError(f"tof integrator: denoise_iterations must be a whole number, got {cfg['denoise_iterations']}")
    cfg["denoise_iterations"] = int(cfg["denoise_iterations"])
    if cfg["denoise_iterations"] < 1:
        raise ValueError(f"tof integrator: denoise_iterations must be >= 1, got {cfg['denoise_iterations']}")
    cfg["denoise_plane_tol"] = float(cfg["denoise_plane_tol"])
    if not cfg["denoise_plane_tol"] > 0:
        raise ValueError(f"tof integrator: denoise_plane_tol must be positive, got {cfg['denoise_plane_tol']}")
    cfg["denoise_normal_power"] = float(cfg["denoise_normal_power"])
    try:
        normal_power_exponent(cfg["denoise_normal_power"])
    except ValueError as e:
        raise ValueError(f"tof integrator: denoise_{e}") from None
    cfg["rr_depth"] = int(cfg["rr_depth"])
    cfg["rr_survival"] = float(cfg["rr_survival"])
    if not 0.0 < cfg["rr_survival"] <= 1.0:
        raise ValueError("tof integrator: rr_survival must be in (0, 1]")
    return cfg


def guided_filter(guide: np.ndarray, inputs: list, radius: int, eps: float) -> list:
    """Guided filter (He et al. 2013) of several ``(H, W)`` inputs with one ``(H, W)`` guide.

    Box windows of ``(2 radius + 1)^2`` pixels (edges reflected); ``eps`` in guide units squared.
    The output is linear in each input.
    """
    k = (2 * radius + 1, 2 * radius + 1)

    def box(a):
        return cv2.boxFilter(a, -1, k, normalize=True, borderType=cv2.BORDER_REFLECT)

    Ig = guide.astype(np.float32)
    mI = box(Ig)
    vI = box(Ig * Ig) - mI * mI
    den = vI + np.float32(eps)
    out = []
    for p in inputs:
        p = p.astype(np.float32)
        mp = box(p)
        a = (box(Ig * p) - mI * mp) / den
        b = mp - a * mI
        out.append(box(a) * Ig + box(b))
    return out


_CLASSES: dict = {}
mi = None  # bound by _integrator_class (Dr.Jit's @syntax rewrite resolves names as module globals)
dr = None


def _integrator_class(mi_module):
    """The integrator class for the active variant (Mitsuba classes are variant specific)."""
    global mi, dr
    import drjit  # deferred: Dr.Jit is needed only once Mitsuba renders (render.variant loads it)
    mi, dr = mi_module, drjit
    key = mi.variant()
    if key in _CLASSES:
        return _CLASSES[key]

    class ToFIntegrator(mi.SamplingIntegrator):
        """See the module docstring."""

        def __init__(self, props=None):
            super().__init__(props if props is not None else mi.Properties())
            self.cfg = None
            self.delay_table = None

        def set_shape_delays(self, table_m):
            """Extra optical path (m) that light reflected by each shape has travelled inside it, indexed by
            the Mitsuba shape registry id (0 for opaque shapes): the mean subsurface path of translucent
            materials times their index (:func:`simsensors.render.subsurface.dipole_mean_path_mm`). Every
            path picks it up once per vertex on such a shape. ``None`` or all zeros: no delay."""
            t = None if table_m is None else np.asarray(table_m, np.float32).ravel()
            self.delay_table = t if t is not None and t.size and np.any(t != 0) else None
            return self

        def configure(self, cfg: dict, T_world_cam: np.ndarray, intrinsics):
            self.cfg = dict(cfg)
            # shading needs uv (textures), dp/du (tangent frame) and the shading frame; not dn/du
            self.ray_flags = mi.RayFlags.UV | mi.RayFlags.dPdUV | mi.RayFlags.ShadingFrame
            self.K = {"width": int(intrinsics.width), "height": int(intrinsics.height),
                      "fx": float(intrinsics.fx), "fy": float(intrinsics.fy),
                      "cx": float(intrinsics.cx), "cy": float(intrinsics.cy)}
            T = np.asarray(T_world_cam, dtype=np.float64)
            R, t = T[:3, :3], T[:3, 3]
            self.R_world_cam = R.tolist()
            self.cam_o = [float(v) for v in t]
            self.n_led = [float(v) for v in R[:, 2]]
            self.ex = [float(v) for v in R[:, 0]]
            self.ey = [float(v) for v in R[:, 1]]
            self.banks = []
            for led in cfg["leds"]:
                c = R @ np.asarray(led["centre_m"], float) + t
                w, h = (float(x) for x in led["size_m"])
                self.banks.append({"c": [float(v) for v in c], "hx": 0.5 * w, "hy": 0.5 * h, "area": w * h,
                                   "I0": float(led["intensity_w_sr"])})
            self.lin = linear_channels(cfg)
            self.geometry = cfg["denoise_filter"] == "edge_aware" and cfg["denoise_radius_px"] > 0
            self.names = ([f"direct_{n}" for n in self.lin] + [f"indirect_{n}" for n in self.lin]
                          + ["coverage", "hit_range"] + (list(GEOMETRY_CHANNELS) if self.geometry else [])
                          + (["ambient"] if cfg["ambient"] else []))
            return self

        def aov_names(self):
            return list(self.names)

        def to_string(self):
            return f"ToFIntegrator[max_depth={self.cfg['max_depth']}, channels={self.names}]"

        # ---- kernel pieces (plain Python over a few static banks and gates; traced) -------------
        def _accumulate(self, acc, w, L, first):
            """Add one path contribution (weight w, length L) to the direct or indirect set."""
            cfg = self.cfg
            vals = [w, w * L]
            tau = L * (1.0 / C_M_PER_NS)
            T = float(cfg["pulse_ns"])
            for (a, g) in cfg["gates"]:
                ov = dr.minimum(tau + T, a + g) - dr.maximum(tau, a)
                vals.append(w * (dr.maximum(ov, 0.0) * (1.0 / T)))
            for f in cfg["cw_freqs_mhz"]:
                s, c = dr.sincos(L * (2.0 * math.pi * f * 1e6 / (C_M_PER_NS * 1e9)))
                vals += [w * c, w * s]
            n = len(vals)
            for i, x in enumerate(vals):
                acc[i] = acc[i] + dr.select(first, x, 0.0)
                acc[n + i] = acc[n + i] + dr.select(first, 0.0, x)
            return acc

        def _bank_select(self, u):
            nb = len(self.banks)
            idx = dr.minimum(mi.UInt32(u * nb), nb - 1)
            b0 = self.banks[0]
            c = mi.Point3f(*b0["c"])
            hx, hy, area, I0 = mi.Float(b0["hx"]), mi.Float(b0["hy"]), mi.Float(b0["area"]), mi.Float(b0["I0"])
            for i in range(1, nb):
                b = self.banks[i]
                m = idx == i
                c = dr.select(m, mi.Point3f(*b["c"]), c)
                hx, hy = dr.select(m, b["hx"], hx), dr.select(m, b["hy"], hy)
                area, I0 = dr.select(m, b["area"], area), dr.select(m, b["I0"], I0)
            return c, hx, hy, area, I0

        # ---- entry points -----------------------------------------------------------------------
        def sample(self, scene, sampler, ray, medium=None, active=True):
            """SamplingIntegrator entry (film path): spectrum = direct amplitude, AOVs = all channels
            (``hit_shape_mixed`` stays 0 here: the film reduces the samples, only :meth:`render` counts them)."""
            out, hit = self._trace(scene, sampler, ray, active)
            return mi.Spectrum(out[0]), hit, out

        def render(self, scene, sensor=None, seed=0, spp=0, develop=True, evaluate=True):
            """Film-free wavefront render: all samples of all pixels in one kernel, then a per-pixel
            block sum (uniform box footprint). Returns an ``(H, W, C)`` tensor in ``aov_names`` order.
            Rays start at the optical centre through stratified jittered points of the pixel (same
            pixel convention as :func:`simsensors.geometry.pixel_rays_cam`)."""
            K = self.K
            spp = max(int(spp), 1)
            W, H = K["width"], K["height"]
            n = W * H * spp
            sampler = mi.load_dict({"type": "independent"})
            sampler.seed(int(seed), n)
            idx = dr.arange(mi.UInt32, n)
            pix = idx // spp
            k = idx % spp
            # stratified pixel footprint: an nx x ny grid of strata, one jittered sample in each
            nx = max(d for d in range(1, int(math.isqrt(spp)) + 1) if spp % d == 0)
            nx, ny = spp // nx, nx
            jit = sampler.next_2d()
            u = mi.Float(pix % W) - 0.5 + (mi.Float(k % nx) + jit.x) * (1.0 / nx)
            v = mi.Float(pix // W) - 0.5 + (mi.Float(k // nx) + jit.y) * (1.0 / ny)
            # LED bank of the first vertex: a stratified sequence rotated by a per-pixel random offset
            # (each sample's bank is uniform, and every bank gets its share of the pixel's samples)
            rot_pix = np.random.default_rng([int(seed), 0x70F]).random(W * H, dtype=np.float32)
            rot = dr.gather(mi.Float, mi.Float(rot_pix), pix)
            u_bank = mi.Float(k) * (1.0 / spp) + rot
            u_bank = dr.select(u_bank >= 1.0, u_bank - 1.0, u_bank)
            dc = dr.normalize(mi.Vector3f((u - K["cx"]) / K["fx"], (v - K["cy"]) / K["fy"], 1.0))
            R = self.R_world_cam
            d = mi.Vector3f(R[0][0] * dc.x + R[0][1] * dc.y + R[0][2] * dc.z,
                            R[1][0] * dc.x + R[1][1] * dc.y + R[1][2] * dc.z,
                            R[2][0] * dc.x + R[2][1] * dc.y + R[2][2] * dc.z)
            ray = mi.Ray3f(mi.Point3f(*self.cam_o), d)
            out, _ = self._trace(scene, sampler, ray, mi.Bool(True), u_bank)
            dr.eval(*out)  # one kernel for every channel, then cheap per-pixel reductions
            if self.geometry:
                # samples on another shape than the pixel's first one (exact, unlike a mean of ids)
                k_sid = self.names.index("hit_shape")
                first_sid = dr.gather(mi.Float, out[k_sid], pix * spp)
                out[k_sid + 1] = dr.select(out[k_sid] != first_sid, 1.0, 0.0)
            red = [dr.block_sum(o, spp) * (1.0 / spp) for o in out]
            dr.eval(*red)
            arr = np.stack([np.asarray(r, dtype=np.float32) for r in red], axis=-1)
            return mi.TensorXf(arr.reshape(H, W, len(red)))

        @dr.syntax
        def _trace(self, scene, sampler, ray, active=True, u_bank0=None):
            cfg = self.cfg
            n_acc = 2 * len(self.lin)
            nb = len(self.banks)
            m_exp = float(cfg["profile_exponent"])
            max_depth = int(cfg["max_depth"])
            q_ind = float(cfg["indirect_fraction"])
            rr_depth = int(cfg["rr_depth"])
            q_rr = float(cfg["rr_survival"])
            ctx = mi.BSDFContext()
            n_led = mi.Vector3f(*self.n_led)
            ex, ey = mi.Vector3f(*self.ex), mi.Vector3f(*self.ey)
            cam_o = mi.Point3f(*self.cam_o)

            ray = mi.Ray3f(ray)
            active = mi.Bool(active)
            si = scene.ray_intersect(ray, ray_flags=self.ray_flags, coherent=True, active=active)
            hit0 = active & si.is_valid()
            active = mi.Bool(hit0)
            beta = mi.Float(1.0)
            plen = dr.select(hit0, dr.norm(si.p - cam_o), 0.0)
            coverage = dr.select(hit0, 1.0, 0.0)
            hit_range = mi.Float(plen)                      # geometric: the guide and the truth of the hit
            geom = []
            if dr.hint(self.geometry, mode="scalar"):
                # first-hit geometric normal facing the camera, in the camera frame, and the shape's registry
                # id + 1: per-pixel sums over the samples tell the edge-aware filter which pixels lie on one
                # surface (a mixed pixel's normal sum is short, or some of its samples are on another shape)
                ng = dr.select(dr.dot(si.n, ray.d) > 0, -si.n, si.n)
                Rw = self.R_world_cam
                for j in range(3):
                    geom.append(dr.select(hit0, Rw[0][j] * ng.x + Rw[1][j] * ng.y + Rw[2][j] * ng.z, 0.0))
                sid = mi.Float(dr.reinterpret_array(mi.UInt32, si.shape)) + 1.0
                geom.append(dr.select(hit0, sid, 0.0))
                geom.append(mi.Float(0.0))                  # hit_shape_mixed: filled in by render()
            if dr.hint(self.delay_table is not None, mode="scalar"):
                delays = mi.Float(self.delay_table)
                n_del = int(self.delay_table.size)

                def delay(si_, act):
                    rid = dr.reinterpret_array(mi.UInt32, si_.shape)
                    return dr.gather(mi.Float, delays, dr.minimum(rid, n_del - 1), act & (rid < n_del))
            else:
                def delay(si_, act):
                    return mi.Float(0.0)
            plen = plen + delay(si, hit0)
            depth = mi.UInt32(0)
            acc = [mi.Float(0.0) for _ in range(n_acc)]

            ambient = mi.Float(0.0)
            if dr.hint(cfg["ambient"] and len(scene.emitters()) > 0, mode="scalar"):
                bsdf0 = si.bsdf(ray)
                ds, em_w = scene.sample_emitter_direction(si, sampler.next_2d(), True, active)
                f0 = bsdf0.eval(ctx, si, si.to_local(ds.d), active & (ds.pdf != 0))
                ambient = dr.select(active, dr.mean(mi.unpolarized_spectrum(f0 * em_w)), 0.0)

            while dr.hint(active, max_iterations=max_depth, label="ToF"):
                bsdf = si.bsdf()
                first = depth == 0

                # -- next-event estimation towards one LED bank (every non-delta lobe) ------------
                u_b = sampler.next_1d()
                if dr.hint(u_bank0 is not None, mode="scalar"):
                    u_b = dr.select(first, u_bank0, u_b)
                c, hx, hy, area, I0 = self._bank_select(u_b)
                uv = sampler.next_2d()
                y = c + ex * ((2.0 * uv.x - 1.0) * hx) + ey * ((2.0 * uv.y - 1.0) * hy)
                dv = y - si.p
                dist2 = dr.squared_norm(dv)
                dist = dr.sqrt(dist2)
                wo = dv / dist
                cos_l = -dr.dot(wo, n_led)
                ok = active & (cos_l > 1e-6)
                f = dr.mean(mi.unpolarized_spectrum(bsdf.eval(ctx, si, si.to_local(wo), ok)))
                ok &= f > 0
                ok &= ~scene.ray_test(si.spawn_ray_to(y), ok)
                intensity = I0 * dr.power(dr.maximum(cos_l, 0.0), m_exp)
                w_nee = dr.select(ok, beta * f * intensity / dist2 * nb, 0.0)
                acc = self._accumulate(acc, w_nee, plen + dist, first)

                # -- BSDF sampling: continue the path; a delta lobe may hit an LED bank -----------
                bs, bw = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), active)
                beta_next = beta * dr.mean(mi.unpolarized_spectrum(bw))
                ray = si.spawn_ray(si.to_world(bs.wo))
                go = active & (beta_next > 0)
                delta = go & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
                cos_e = -dr.dot(ray.d, n_led)
                t_hit = mi.Float(dr.inf)
                Le = mi.Float(0.0)
                for b in self.banks:
                    cb = mi.Point3f(*b["c"])
                    t_b = dr.dot(cb - ray.o, n_led) / dr.select(cos_e > 1e-9, -cos_e, -1e-9)
                    p_b = ray.o + ray.d * t_b
                    lx, ly = dr.dot(p_b - cb, ex), dr.dot(p_b - cb, ey)
                    hit_b = delta & (cos_e > 1e-6) & (t_b > 0) & (dr.abs(lx) < b["hx"]) & (dr.abs(ly) < b["hy"])
                    Le = dr.select(hit_b, b["I0"] * dr.power(dr.maximum(cos_e, 1e-6), m_exp - 1.0) / b["area"], Le)
                    t_hit = dr.select(hit_b, t_b, t_hit)

                depth += 1
                go &= depth < max_depth
                if dr.hint(q_ind < 1.0, mode="scalar"):
                    go &= ~first | (sampler.next_1d() < q_ind)
                if dr.hint(rr_depth > 0 and q_rr < 1.0, mode="scalar"):
                    deep = depth >= rr_depth
                    go &= ~deep | (sampler.next_1d() < q_rr)
                si_next = scene.ray_intersect(ray, ray_flags=self.ray_flags, coherent=False, active=go)
                # an LED hit counts when no surface lies in front of it
                hit_led = dr.isfinite(t_hit)
                occl = scene.ray_test(mi.Ray3f(ray.o, ray.d, t_hit * (1.0 - 1e-4)), hit_led & ~go)
                hit_led &= dr.select(go, ~si_next.is_valid() | (si_next.t > t_hit), ~occl)
                w_hit = dr.select(hit_led, beta_next * Le, 0.0)
                acc = self._accumulate(acc, w_hit, plen + dr.select(hit_led, t_hit, 0.0), first)

                # -- next vertex ----------------------------------------------------------------
                go &= si_next.is_valid()
                plen = dr.select(go, plen + dr.norm(si_next.p - si.p) + delay(si_next, go), plen)
                si = si_next
                beta = dr.select(first, beta_next * (1.0 / q_ind), beta_next)
                if dr.hint(rr_depth > 0 and q_rr < 1.0, mode="scalar"):
                    beta = dr.select(deep, beta * (1.0 / q_rr), beta)
                active = go

            aovs = list(acc) + [coverage, hit_range] + geom + ([ambient] if cfg["ambient"] else [])
            return aovs, hit0

    _CLASSES[key] = ToFIntegrator
    return ToFIntegrator


def _postprocess(cfg: dict, names: list, img: np.ndarray, intrinsics=None) -> dict:
    img = np.asarray(img, dtype=np.float32)
    if img.shape[-1] != len(names):
        raise RuntimeError(f"tof integrator returned {img.shape[-1]} channels, expected {len(names)}")
    ch = {n: np.ascontiguousarray(img[..., i]) for i, n in enumerate(names)}
    cov = ch["coverage"]
    ch["hit_range"] = np.where(cov > 0, ch["hit_range"] / np.maximum(cov, 1e-12), np.nan).astype(np.float32)
    lin = linear_channels(cfg)
    r = cfg["denoise_radius_px"]
    if r > 0:
        # guide: first-hit range, misses pushed far away so they do not mix with surfaces
        guide = np.where(np.isfinite(ch["hit_range"]), ch["hit_range"], 1e3).astype(np.float32)
        filt = guided_filter(guide, [ch[f"indirect_{n}"] for n in lin], r, cfg["denoise_eps_m"] ** 2)
        if cfg["denoise_filter"] == "edge_aware":
            filt = _edge_aware(cfg, ch, lin, filt, intrinsics)
        for n, f in zip(lin, filt):
            ch[f"indirect_{n}"] = np.where(cov > 0, f, 0.0).astype(np.float32)
    for n in GEOMETRY_CHANNELS:
        ch.pop(n, None)
    for n in lin:
        ch[n] = ch[f"direct_{n}"] + ch[f"indirect_{n}"]
    return ch


def _edge_aware(cfg: dict, ch: dict, lin: list, guided: list, intrinsics) -> list:
    """The indirect channels filtered along surfaces (:func:`simsensors.render.denoise.atrous_linear_filter`)
    where a pixel's samples all hit one shape with one normal; the guided filter's result elsewhere (mixed
    pixels at depth edges, whose geometry is no single surface)."""
    if intrinsics is None:
        raise ValueError("tof integrator: denoise_filter 'edge_aware' needs the imager's intrinsics")
    cov = ch["coverage"]
    n = np.stack([ch[c] for c in GEOMETRY_CHANNELS[:3]], axis=-1) / np.maximum(cov, 1e-12)[..., None]
    nlen = np.linalg.norm(n, axis=-1)
    sid = ch["hit_shape"] / np.maximum(cov, 1e-12)
    pure = ((cov >= 1.0 - 1e-6) & (nlen > 0.99) & (ch["hit_shape_mixed"] == 0)
            & (np.abs(sid - np.rint(sid)) < 1e-3))
    n = (n / np.maximum(nlen, 1e-12)[..., None]).astype(np.float32)
    pts = (pixel_rays_cam_cached(intrinsics) * np.where(pure, ch["hit_range"], 0.0)[..., None]).astype(np.float32)
    sid = np.where(pure, np.rint(sid), -1).astype(np.int64)

    weights = atrous_linear_weights(pts, n, pure, cfg["denoise_iterations"], cfg["denoise_plane_tol"],
                                    cfg["denoise_normal_power"], sid)

    def F(chans):
        return atrous_linear_filter(chans, weights=weights)

    # a guided filter whose box is the edge-aware smoothing F: each channel is regressed on the first-hit range
    # over F's support, so a gradient of the indirect light along the surface (a board at incidence, lit
    # again by the floor and walls) is kept while the sample noise around it is averaged away; plain F
    # flattened the 60 deg / 3 m board's multipath gradient (measured on the study board; docs/physics.md,
    # Basler ToF, "Rendering-only"). Linear in the channels.
    rng_m = np.where(pure, ch["hit_range"], np.nan)
    Ir = np.where(pure, rng_m - (np.nanmedian(rng_m) if pure.any() else 0.0), 0.0).astype(np.float32)
    eps = np.float32(cfg["denoise_eps_m"] ** 2)
    first = F([Ir, Ir * Ir] + list(guided) + [Ir * g for g in guided])
    mI, mII = first[0], first[1]
    k = len(guided)
    den = np.maximum(mII - mI * mI, 0.0) + eps
    a = [(first[2 + k + c] - mI * first[2 + c]) / den for c in range(k)]
    b = [first[2 + c] - a[c] * mI for c in range(k)]
    second = F(a + b)
    return [np.where(pure, second[c] * Ir + second[k + c], guided[c]).astype(np.float32) for c in range(k)]


@register_integrator("tof")
def _build(mi, imager, request):
    cfg = tof_config(dict(imager.integrator_params))
    integ = _integrator_class(mi)().configure(cfg, imager.T_world_cam, imager.intrinsics)
    names = integ.aov_names()
    return integ, (lambda img: _postprocess(cfg, names, img, imager.intrinsics))
