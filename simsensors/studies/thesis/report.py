"""Figures and ``report.html`` of the simulated thesis study.

:func:`write_report` reads the merged results (rows of ``results.csv``), the per-unit figure data in
``parts/*.npz`` and the run status, and writes into the study directory:

* ``figures/*.png`` (matplotlib, Agg backend): the figures the thesis shows - sphere errors and point
  counts against distance, flatness box plots and distance errors against distance per incidence
  angle, point counts, side views of the board clouds, concave profile errors against distance and
  pocket width, profile side views, the pedal scan's error histogram and error map, ISO-style
  characteristics - plus the derived decision charts;
* ``findings.csv`` and ``guidance.json``;
* ``report.html``: run summary, the findings table (each behaviour the thesis reports: reproduced or not,
  with the numbers), the derived decision guidance, summary tables per experiment, the figures, and
  every skipped or failed unit with its reason.
"""
from __future__ import annotations

import csv
import html
import io
import json
import math
from pathlib import Path

import numpy as np

from ...metrology.iso import PROBING_SHELL_HALF_WIDTH
from ..common import finite, pyplot, save_figure
from .findings import (
    NOT_AVAILABLE,
    NOT_REPRODUCED,
    PARTLY,
    REFERENCE_SENSOR,
    REPRODUCED,
    THESIS_SENSORS,
    Results,
    decision_guidance,
    INDICATIVE,
    ROBUST,
    headline,
    judge_findings,
    label,
    repeat_summary,
)

__all__ = ["write_report", "FIGURES"]

_STATUS_CLASS = {REPRODUCED: "ok", PARTLY: "partly", NOT_REPRODUCED: "no", NOT_AVAILABLE: "na"}
_PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
            "#7f7f7f"]


class _Style:
    """Consistent colour per sensor and line style per preset."""

    def __init__(self, res: Results):
        self.sensors = res.unique("sensor")
        self.colour = {s: _PALETTE[i % len(_PALETTE)] for i, s in enumerate(self.sensors)}
        presets = []
        for s in self.sensors:
            for p in res.unique("preset", sensor=s):
                if p not in presets:
                    presets.append(p)
        styles = ["-", "--", ":", "-."]
        self.ls = {p: styles[i % len(styles)] for i, p in enumerate(presets)}
        self.markers = {p: "osD^v"[i % 5] for i, p in enumerate(presets)}

    def kw(self, sensor, preset):
        return {"color": self.colour.get(sensor, "k"), "ls": self.ls.get(preset, "-"),
                "marker": self.markers.get(preset, "o"), "ms": 4, "lw": 1.3, "label": label(sensor, preset)}


def _overrides_text(sensor_params: dict) -> str:
    """The study's sensor parameter overrides as one line ("device defaults" when there are none)."""
    items = [f"{s}.{k}={json.dumps(v)}" for s, kv in sorted(sensor_params.items()) for k, v in sorted(kv.items())]
    return "overrides: " + ", ".join(items) if items else "device defaults (no overrides)"


def _configs(res: Results, **filters):
    out = []
    for s in res.unique("sensor", **filters):
        for p in res.unique("preset", sensor=s, **filters):
            out.append((s, p))
    return out


def _save(fig, fig_dir: Path, name: str) -> str:
    save_figure(fig, fig_dir, name, dpi=90, pad_inches=0.1)  # long tick labels are not cut off
    return name


def _legend(fig, axes):
    """One legend for all panels, above them, and the layout (tight, leaving room for the legend)."""
    handles, labels = {}, []
    for ax in np.ravel(axes):
        for h, l in zip(*ax.get_legend_handles_labels()):
            if l not in handles:
                handles[l] = h
                labels.append(l)
    top = 1.0
    if handles:
        ncol = min(5, len(labels))
        nrow = math.ceil(len(labels) / ncol)
        height_in = fig.get_size_inches()[1]
        top = max(0.5, 1.0 - (0.22 * nrow + 0.1) / height_in)
        fig.legend([handles[l] for l in labels], labels, loc="upper center", ncol=ncol, bbox_to_anchor=(0.5, 1.0),
                   fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, top))


#: lowest value a log-scale line panel draws (in the plotted unit, mm): smaller values sit on it
LOG_FLOOR = 0.01


def _line_panels(res, style, exp, metric, panel_key, panel_values, title_fmt, ylabel, name, fig_dir, logy=False,
                 extra_filter=None):
    plt = pyplot()
    panel_values = [v for v in panel_values if res.select(experiment=exp, metric=metric, **{panel_key: v}).rows]
    if not panel_values:
        return None
    n = len(panel_values)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.3), squeeze=False)
    for ax, pv in zip(axes[0], panel_values):
        f = {panel_key: pv, **(extra_filter or {})}
        for s, p in _configs(res, experiment=exp, metric=metric, **f):
            byd = res.by_distance(metric, experiment=exp, sensor=s, preset=p, **f)
            if byd:
                y = np.asarray(list(byd.values()), float)
                if logy:
                    # a log axis cannot show 0 (the ideal sensor's E_f under the truth ROI) and stretches to
                    # rounding-level values (1e-5 mm): both are drawn on the floor
                    y = np.maximum(y, LOG_FLOOR)
                ax.plot(list(byd), y, **style.kw(s, p))
        ax.set_title(title_fmt.format(pv), fontsize=9)
        ax.set_xlabel("distance (mm)")
        ax.set_ylabel(ylabel)
        if logy:
            ax.set_yscale("log")
            ax.set_ylim(bottom=LOG_FLOOR * 0.7)
            ax.text(0.01, 0.01, f"values below {LOG_FLOOR:g} drawn at {LOG_FLOOR:g}", transform=ax.transAxes,
                    fontsize=6, color="0.4", va="bottom")
        ax.grid(alpha=0.3)
    _legend(fig, axes)
    return _save(fig, fig_dir, name)


# --------------------------------------------------------------------------- figures per experiment


def fig_spheres(res, style, parts, fig_dir):
    plt = pyplot()
    sets = res.unique("sphere_set", experiment="spheres")
    if not sets:
        return []
    metrics = [("E_r", "E_r (mm)"), ("E_s", "E_s (mm)"), ("points_per_sphere", "points per sphere")]
    fig, axes = plt.subplots(len(metrics), len(sets), figsize=(4.0 * len(sets), 2.8 * len(metrics)), squeeze=False)
    for j, sset in enumerate(sets):
        for i, (m, yl) in enumerate(metrics):
            ax = axes[i, j]
            for s, p in _configs(res, experiment="spheres", sphere_set=sset):
                byd = res.by_distance(m, experiment="spheres", sensor=s, preset=p, sphere_set=sset)
                if byd:
                    ax.plot(list(byd), list(byd.values()), **style.kw(s, p))
            ax.set_title(f"{sset} spheres: {m}", fontsize=9)
            ax.set_xlabel("distance (mm)")
            ax.set_ylabel(yl)
            ax.grid(alpha=0.3)
    _legend(fig, axes)
    out = [(_save(fig, fig_dir, "spheres_errors.png"),
            "Sphere shape error E_r, spacing error E_s and mean points per sphere against distance, per sphere set "
            "(thesis fig. 5.1). Missing points: the fit failed.")]
    # ISO characteristics
    fig, axes = plt.subplots(1, 3, figsize=(12.6, 3.3), squeeze=False)
    for ax, m in zip(axes[0], ("PF", "PS", "SD")):
        for s, p in _configs(res, experiment="spheres"):
            byd = res.by_distance(m, experiment="spheres", sensor=s, preset=p)
            if byd:
                ax.plot(list(byd), list(byd.values()), **style.kw(s, p))
        ax.set_title(f"{m} (mean over sphere sets)", fontsize=9)
        ax.set_xlabel("distance (mm)")
        ax.set_ylabel(f"{m} (mm)")
        ax.grid(alpha=0.3)
    _legend(fig, axes)
    out.append((_save(fig, fig_dir, "spheres_iso.png"),
                "ISO 10360-13 / VDI/VDE 2634-2 style probing form PF (largest over the spheres), probing size PS "
                "and sphere spacing SD (largest deviation) from least-squares fits to the points inside the probing "
                f"crop (the shell of +-{PROBING_SHELL_HALF_WIDTH:g} nominal radii about the RANSAC sphere); "
                "probing_cropped gives the share of the sphere's ROI left out (e.g. a limb ring that reads the "
                "background). PF cannot exceed about one nominal radius plus the refit's shift: a PF near it "
                "means at least that much."))
    return out


def _bxp_panels(res, style, exp, fig_dir):
    plt = pyplot()
    angles = res.unique("angle_deg", experiment=exp, metric="E_f_median")
    if not angles:
        return None
    cfgs = _configs(res, experiment=exp, metric="E_f_median")
    dists = [d for d in res.unique("distance_mm", experiment=exp) if finite(d)]
    fig, axes = plt.subplots(len(angles), 1,
                             figsize=(max(7.0, 1.1 * len(dists) * max(1, len(cfgs)) * 0.45), 3.0 * len(angles)),
                             squeeze=False)
    width = 0.8 / max(1, len(cfgs))
    for ax, a in zip(axes[:, 0], angles):
        for k, (s, p) in enumerate(cfgs):
            stats, pos = [], []
            for i, d in enumerate(dists):
                sel = res.select(experiment=exp, sensor=s, preset=p, angle_deg=a, distance_mm=d)
                q = {m: sel.mean(m) for m in ("E_f_p05", "E_f_q1", "E_f_median", "E_f_q3", "E_f_p95", "E_f")}
                if not all(finite(v) for v in q.values()):
                    continue
                stats.append({"whislo": q["E_f_p05"], "q1": q["E_f_q1"], "med": q["E_f_median"], "q3": q["E_f_q3"],
                              "whishi": q["E_f_p95"], "mean": q["E_f"], "fliers": [], "label": ""})
                pos.append(i + (k - (len(cfgs) - 1) / 2) * width)
            if stats:
                c = style.colour.get(s, "k")
                ax.bxp(stats, positions=pos, widths=width * 0.85, showmeans=True, showfliers=False,
                       patch_artist=True, boxprops={"facecolor": c, "alpha": 0.35, "edgecolor": c},
                       medianprops={"color": c}, whiskerprops={"color": c}, capprops={"color": c},
                       meanprops={"marker": "x", "markeredgecolor": "k", "markersize": 5})
                ax.plot([], [], color=c, lw=6, alpha=0.5, label=label(s, p))
        ax.set_xticks(range(len(dists)))
        ax.set_xticklabels([str(int(d)) for d in dists])
        ax.set_xlabel("distance (mm)")
        ax.set_ylabel("|distance to plane| (mm)")
        ax.set_title(f"{exp}, {a:.0f} deg: point-to-plane distances (box 25-75 %, whiskers 5-95 %, x = E_f)",
                     fontsize=9)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, axis="y")
    _legend(fig, axes)
    return _save(fig, fig_dir, f"{exp}_flatness_box.png")


def fig_plane(res, style, parts, fig_dir, exp):
    if not res.select(experiment=exp).rows:
        return []
    out = []
    what = "wooden board" if exp == "board" else "concrete wall"
    n = _bxp_panels(res, style, exp, fig_dir)
    if n:
        out.append((n, f"Flat-form distortion on the {what}: distribution of the point-to-plane distances, per "
                       f"distance and incidence angle (thesis figs. 5.2 / 5.3); E_f is the mean (x)."))
    angles = res.unique("angle_deg", experiment=exp)
    for metric, yl, name, cap, logy in (
            ("E_f", "E_f (mm)", f"{exp}_Ef.png", f"E_f against distance on the {what}, per angle.", True),
            ("E_f_z", "E_f_z (mm)", f"{exp}_Ef_z.png",
             f"E_f_z, the thesis' own formula (eq. 3.5: distance along z, E_f / |n_z|, twice E_f at 60 deg), on the "
             f"{what}: the quantity the thesis' figures 5.2 / 5.3 plot.", True),
            ("E_d", "E_d = d - z (mm)", f"{exp}_Ed.png",
             f"Distance estimation error E_d (thesis definition, negative = too far) on the {what} (thesis figs. 5.4 / "
             f"5.6). The ideal sensor's curve is the perspective part of E_d on a tilted plane.", False),
            ("E_d_vs_truth", "true z - measured z (mm)", f"{exp}_Ed_truth.png",
             f"Sensor distance bias on the {what}: mean true minus measured z over the ROI points.", False),
            ("valid_share", "valid share of the ROI", f"{exp}_points.png",
             f"Share of the {what}'s ROI with valid depth (thesis figs. 5.5 / 5.7 count points).", False),
            ("F", "F (mm)", f"{exp}_F.png",
             f"ISO-style flatness F (range of residuals to the LSQ plane) on the {what}.", True)):
        f = _line_panels(res, style, exp, metric, "angle_deg", angles, exp + ", {:.0f} deg", yl, name, fig_dir,
                         logy=logy)
        if f:
            out.append((f, cap))
    sv = _side_view(res, style, parts, fig_dir, exp)
    if sv:
        out.append(sv)
    return out


def _side_view(res, style, parts, fig_dir, exp):
    plt = pyplot()
    rows = res.select(experiment=exp, metric="E_f").rows
    if not rows:
        return None
    configs = {(r["distance_mm"], r["angle_deg"]) for r in rows}
    pick = next((c for c in ((1500.0, 30.0), (3000.0, 60.0), (1000.0, 30.0)) if c in configs),
                sorted(configs)[len(configs) // 2])
    sel = [r for r in rows if (r["distance_mm"], r["angle_deg"]) == pick]
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    drawn_truth = False
    for r in sel:
        data = _npz(parts, r)
        if data is None or "side_xz" not in data:
            continue
        xz = data["side_xz"]
        ax.scatter(xz[:, 0] * 1e3, xz[:, 1] * 1e3, s=1.5, alpha=0.35, color=style.colour.get(r["sensor"], "k"),
                   label=label(r["sensor"], r["preset"]))
        if not drawn_truth and "truth_xz" in data and len(data["truth_xz"]):
            t = data["truth_xz"]
            o = np.argsort(t[:, 0])
            ax.plot(t[o, 0] * 1e3, t[o, 1] * 1e3, "k-", lw=1.0, label="truth")
            drawn_truth = True
    if not ax.collections:
        plt.close(fig)
        return None
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.invert_yaxis()
    ax.set_title(f"{exp} at {pick[0]:.0f} mm, {pick[1]:.0f} deg: side view of the ROI points", fontsize=9)
    ax.legend(fontsize=7, markerscale=5, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return (_save(fig, fig_dir, f"{exp}_side_view.png"),
            f"Side view (x-z) of the {exp} point clouds of every sensor at one configuration, with the true plane "
            "(thesis fig. 4.11).")


def fig_cuboid(res, style, parts, fig_dir):
    plt = pyplot()
    if not res.select(experiment="cuboid").rows:
        return []
    out = []
    pockets = res.unique("pocket", experiment="cuboid")
    f = _line_panels(res, style, "cuboid", "E_p", "pocket", pockets, "pocket {} mm", "E_p (mm)", "cuboid_Ep.png",
                     fig_dir)
    if f:
        out.append((f, "Concave profile error E_p against distance, per pocket (thesis fig. 5.8); a missing point: "
                       "no scan point inside the pocket."))
    f = _line_panels(res, style, "cuboid", "pocket_depth", "pocket", pockets, "pocket {} mm", "measured depth (mm)",
                     "cuboid_depth.png", fig_dir)
    if f:
        out.append((f, "Measured pocket depth (median over the pocket's points; true depth 10 mm): a sensor that "
                       "cannot separate the pocket from the top face reads near 0."))
    # E_p against pocket width (thesis fig. 5.9)
    fig, ax = plt.subplots(figsize=(6.0, 3.5))
    for s, p in _configs(res, experiment="cuboid", metric="E_p"):
        byw = {}
        for pk in pockets:
            try:
                w = int(str(pk).split("x")[0])
            except ValueError:
                continue
            v = res.values("E_p", experiment="cuboid", sensor=s, preset=p, pocket=pk)
            if v.size:
                byw.setdefault(w, []).extend(v.tolist())
        if byw:
            ws = sorted(byw)
            ax.plot(ws, [np.mean(byw[w]) for w in ws], **style.kw(s, p))
    ax.set_xlabel("pocket width (mm)")
    ax.set_ylabel("mean E_p (mm)")
    ax.set_title("E_p against pocket width (mean over lengths and distances)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out.append((_save(fig, fig_dir, "cuboid_width.png"), "Influence of the pocket width on E_p (thesis fig. 5.9)."))
    # profile side views at the nearest distance
    pv = [pk for pk in pockets]
    if pv:
        fig, axes = plt.subplots(1, len(pv), figsize=(3.6 * len(pv), 3.2), squeeze=False)
        any_line = False
        for ax, pk in zip(axes[0], pv):
            rows = res.select(experiment="cuboid", metric="E_p", pocket=pk).rows
            if not rows:
                continue
            dmin = min(r["distance_mm"] for r in rows)
            model_drawn = False
            for r in rows:
                if r["distance_mm"] != dmin:
                    continue
                data = _npz(parts, r)
                if data is None or "profile_z_m" not in data:
                    continue
                e = data["profile_edges_m"]
                x = 0.5 * (e[1:] + e[:-1]) * 1e3
                if not model_drawn:
                    ax.plot(x, data["model_z_m"] * 1e3, "k-", lw=1.2, label="model")
                    model_drawn = True
                kw = style.kw(r["sensor"], r["preset"])
                kw.pop("marker")
                ax.plot(x, data["profile_z_m"] * 1e3, **kw)
                any_line = True
            ax.set_title(f"{pk} at {dmin:.0f} mm", fontsize=9)
            ax.set_xlabel("along the pocket (mm)")
            ax.set_ylabel("height (mm)")
            ax.grid(alpha=0.3)
        if any_line:
            _legend(fig, axes)
            out.append((_save(fig, fig_dir, "cuboid_profiles.png"),
                        "Side view of the measured top profile along the pocket (mean height in 1 mm bins through "
                        "the pocket, after ICP to the model) with the model profile (thesis fig. 4.17)."))
        else:
            plt.close(fig)
    return out


def fig_pedal(res, style, parts, fig_dir):
    plt = pyplot()
    rows = res.select(experiment="pedal", metric="E_m").rows
    if not rows:
        return []
    out = []
    pipes = [p for p in ("thesis", "open3d", "true_poses") if any(r["pipeline"] == p for r in rows)]
    fig, axes = plt.subplots(1, len(pipes), figsize=(4.6 * len(pipes), 3.4), squeeze=False)
    bins = np.linspace(0.0, 10.0, 51)
    drawn = 0
    for ax, pipe in zip(axes[0], pipes):
        for r in rows:
            if r["pipeline"] != pipe or r["sensor"] == REFERENCE_SENSOR:
                continue
            data = _npz(parts, r)
            key = f"errors_{pipe}_m"
            if data is None or key not in data or not len(data[key]):
                continue
            e = np.clip(data[key] * 1e3, 0.0, bins[-1] - 1e-9)
            ax.hist(e, bins=bins, histtype="step", weights=np.full(e.shape, 100.0 / e.size),
                    color=style.colour.get(r["sensor"], "k"), ls=style.ls.get(r["preset"], "-"),
                    label=f"{label(r['sensor'], r['preset'])}: E_m {r['value']:.2f} mm")
            drawn += 1
        ax.set_title(f"pipeline {pipe}", fontsize=9)
        ax.set_xlabel("point-to-reference distance (mm; last bin: >= 9.8)")
        ax.set_ylabel("share of the scan's points (%)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
        ax.grid(alpha=0.3)
    if drawn:
        fig.tight_layout()
        out.append((_save(fig, fig_dir, "pedal_histogram.png"),
                    "Histogram of the fused pedal scan's point errors after registration to the reference mesh "
                    "(thesis fig. 5.10), per fusion pipeline (the ideal reference sensor left out)."))
    else:
        plt.close(fig)
    # error map of the thesis-pipeline scans
    th = [r for r in rows if r["pipeline"] == "thesis"]
    th = [r for r in th if (_npz(parts, r) or {}).get("points_thesis_m") is not None]
    if th:
        n = len(th)
        cols = min(4, n)
        nr = math.ceil(n / cols)
        fig, axes = plt.subplots(nr, cols, figsize=(3.8 * cols, 2.9 * nr), squeeze=False)
        sc = None
        for ax, r in zip(axes.ravel(), th):
            data = _npz(parts, r)
            p = data["points_thesis_m"] * 1e3
            e = data["pointerr_thesis_m"] * 1e3
            o = np.argsort(-p[:, 2])
            sc = ax.scatter(p[o, 0], p[o, 1], c=np.clip(e[o], 0, 5), s=1.0, cmap="viridis", vmin=0, vmax=5)
            ax.set_aspect("equal")
            ax.set_title(f"{label(r['sensor'], r['preset'])}\n{r['n_points']} points, E_m {r['value']:.2f} mm",
                         fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
        for ax in axes.ravel()[n:]:
            ax.axis("off")
        if sc is not None:
            fig.colorbar(sc, ax=axes.ravel().tolist(), shrink=0.8, label="error (mm)")
        out.append((_save(fig, fig_dir, "pedal_scan.png"),
                    "Fused pedal scans (thesis pipeline), seen from above, coloured by point error "
                    "(thesis fig. 4.21)."))
    return out


def fig_decisions(guidance, fig_dir):
    plt = pyplot()
    out = []
    for kind in ("distance", "shape"):
        items = guidance.get(kind) or []
        if not items:
            continue
        labels = sorted({r[0] for it in items for r in it["ranking"]})
        if not labels:
            continue
        M = np.full((len(items), len(labels)), np.nan)
        for i, it in enumerate(items):
            best = it["ranking"][0][1]
            for lab, v, _ in it["ranking"]:
                M[i, labels.index(lab)] = v / best if best > 0 else (1.0 if v == 0 else np.inf)
        fig, ax = plt.subplots(figsize=(1.2 * len(labels) + 4.5, 0.42 * len(items) + 1.8))
        im = ax.imshow(np.log10(np.clip(M, 1.0, 100.0)), cmap="RdYlGn_r", vmin=0, vmax=2, aspect="auto")
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=35, ha="right", fontsize=7)
        ax.set_yticks(range(len(items)))
        ax.set_yticklabels([it["situation"] for it in items], fontsize=7)
        for i, it in enumerate(items):
            for j, lab in enumerate(labels):
                if np.isfinite(M[i, j]):
                    txt = "best" if lab == it["best"] else (f"x{M[i, j]:.1f}" if M[i, j] < 100 else ">x100")
                    ax.text(j, i, txt, ha="center", va="center", fontsize=6)
        ax.set_title(f"{kind} measurement: error relative to the best sensor per situation", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8, label="log10(error / best)")
        fig.tight_layout()
        out.append((_save(fig, fig_dir, f"decision_{kind}.png"),
                    f"Decision chart for {kind} measurement derived from the results: per situation, each sensor's "
                    f"error relative to the best one (thesis figs. 5.11 / 5.12 as a table)."))
    return out


FIGURES = ("spheres", "board", "wall", "cuboid", "pedal", "decisions")


# --------------------------------------------------------------------------- helpers


_NPZ_CACHE: dict = {}


#: the seed of a study's first repeat (write_report sets it): figures that draw a unit's own point data show
#: that capture of every configuration; the rows of later repeats (StudyConfig.repeats) have no such data here
_FIRST_SEED = {"seed": None}


def _npz(parts: Path, row: dict):
    sd = row.get("seed")
    if _FIRST_SEED["seed"] is not None and finite(sd) and sd != _FIRST_SEED["seed"]:
        return None
    key = f"{row['experiment']}__{row['sensor']}__{row['preset']}__{row['scene']}"
    key = "".join(c if (c.isalnum() or c in "._-") else "_" for c in key)
    p = parts / f"{key}.npz"
    ck = str(p)
    if ck in _NPZ_CACHE:
        return _NPZ_CACHE[ck]
    data = None
    if p.is_file():
        try:
            with np.load(p) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError):
            data = None
    _NPZ_CACHE[ck] = data
    return data


def _e(x) -> str:
    return html.escape(str(x))


def _num(v, nd=2) -> str:
    if not finite(v):
        return "&ndash;"
    if abs(v) >= 1000:
        return f"{v:.0f}"
    return f"{v:.{nd}f}"


def _pivot_table(res: Results, exp: str, metric: str, col_keys, title: str, nd: int = 2) -> str:
    """HTML table: rows = sensor configurations, columns = configurations (col_keys), mean values."""
    sel = res.select(experiment=exp, metric=metric)
    if not sel.rows:
        return ""
    cols = []
    for r in sel.rows:
        c = tuple(r[k] for k in col_keys)
        if c not in cols:
            cols.append(c)
    try:
        cols.sort(key=lambda c: tuple((x if finite(x) else str(x)) if not isinstance(x, str) else x for x in c))
    except TypeError:
        pass
    head = "".join(f"<th>{_e(' / '.join(_colfmt(k, v) for k, v in zip(col_keys, c)))}</th>" for c in cols)
    body = []
    for s, p in _configs(sel):
        cells = []
        for c in cols:
            f = dict(zip(col_keys, c))
            v = sel.mean(metric, sensor=s, preset=p, **f)
            cells.append(f"<td>{_num(v, nd)}</td>")
        body.append(f"<tr><th>{_e(label(s, p))}</th>{''.join(cells)}</tr>")
    return (f"<h4>{_e(title)}</h4><div class='scroll'><table class='data'><tr><th>sensor</th>{head}</tr>"
            f"{''.join(body)}</table></div>")


def _colfmt(k, v) -> str:
    if k == "distance_mm" and finite(v):
        return f"{v:.0f} mm"
    if k == "angle_deg" and finite(v):
        return f"{v:.0f} deg"
    return str(v)


def _history_text(j) -> str:
    """The earlier criteria of a judged finding with the status under each (``; ``-separated)."""
    out = []
    for h, st, computed in j.previous:
        out.append(f"changed {h.changed}; previous criterion: {h.previous}; reason: {h.reason}; under the previous "
                   f"criterion: {st}" + ("" if computed else " (as recorded then)"))
    return " || ".join(out)


def _write_findings_csv(path: Path, judgements, seeds=None) -> None:
    """``findings.csv``. ``status`` is the counted status (:func:`~.findings.robust_status` over the repeats,
    else the status as it is), ``label`` how far it can be trusted (robust, single-seed, indicative),
    ``counted`` whether the headline counts it, ``status_mean`` the status on the mean over the repeats; with
    repeats, ``per_repeat`` is the status on each repeat alone (``;``-separated, in the order of the seeds) and
    ``repeat_seeds`` those seeds; ``source`` and ``statement`` where the thesis states the finding and our
    paraphrase; ``history`` the earlier criteria with the status under each."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["id", "item", "claim", "criterion", "status", "evidence", "per_repeat", "repeat_seeds", "label",
                "counted", "status_mean", "source", "statement", "history"])
    sd = ";".join(str(s) for s in seeds) if seeds else ""
    for j in judgements:
        f, o = j.finding, j.outcome
        rep = ";".join(j.per_repeat) if j.per_repeat else ""
        w.writerow([f.id, f.item, f.claim, f.criterion, j.status, o.evidence, rep, sd if rep else "", j.label,
                    "yes" if j.counted else "no", o.status, f.source, f.statement, _history_text(j)])
    path.write_text(buf.getvalue(), encoding="utf-8")


_LABEL_TEXT = {
    ROBUST: "robust rule: the worst status over the {n} repeats, reproduced only where every repeat reproduces it",
    "single-seed": "single-seed: one capture per configuration; --repeats 3 gives the robust statuses",
    INDICATIVE: "indicative: a quick study (reduced configurations, 5-frame pedal scan); the full study decides",
}


def _headline_html(head: dict, n_rep: int) -> str:
    c = head["counts"]
    txt = (f"{c[REPRODUCED]} reproduced, {c[PARTLY]} partly, {c[NOT_REPRODUCED]} not"
           + (f", {c[NOT_AVAILABLE]} not available" if c[NOT_AVAILABLE] else "")
           + f" ({_LABEL_TEXT[head['label']].format(n=n_rep)})")
    if head["not_counted"]:
        txt += f"; not counted (indicative whatever the study): {', '.join(head['not_counted'])}"
    return _e(txt)


def _roles_html(res: Results) -> str:
    roles = [r.get("role") or "" for r in res.rows]
    n_fit, n_pred = roles.count("fitted"), roles.count("predicted")
    if not n_fit and not n_pred:
        return "not recorded (results.csv written before the role column)"
    return _e(f"{n_pred} rows predicted, {n_fit} fitted (column role of results.csv): "
              + ("no model constant is fitted to a number of the thesis, so every finding is judged on predicted "
                 "numbers" if not n_fit else "findings judged on fitted rows are agreement by construction")
              + " (simsensors.studies.thesis.roles)")


def _finding_row(j, rep_cell: str) -> str:
    f, o = j.finding, j.outcome
    hist = "".join(
        f"<br><i>changed {_e(h.changed)}</i>: previous criterion: {_e(h.previous)}; reason: {_e(h.reason)}; "
        f"<b>under the previous criterion: {_e(st)}</b>" + ("" if computed else " (as recorded then)")
        for h, st, computed in j.previous)
    status = (f"<b>{_e(j.status)}</b><br><span class='small'>{_e(j.label)}"
              + ("" if j.counted else ", not counted") + "</span>"
              + (f"<br><span class='small'>on the mean of the repeats: {_e(o.status)}</span>"
                 if j.per_repeat and o.status != j.status else ""))
    return (f"<tr class='{_STATUS_CLASS[j.status]}'><td>{_e(f.id)}</td><td>{_e(f.claim)}<br><span class='small'>"
            f"thesis {_e(f.source)}: {_e(f.statement)}</span></td>"
            f"<td class='small'>{_e(f.criterion)}{hist}</td><td>{status}</td>{rep_cell}"
            f"<td class='small'>{_e(o.evidence)}</td></tr>")


def _guidance_html(g: dict) -> str:
    out = []
    for kind, q in (("distance", "Which sensor to measure a distance?"), ("shape", "Which sensor to measure a shape?")):
        items = g.get(kind) or []
        if not items:
            out.append(f"<h4>{_e(q)}</h4><p class='na'>No results to derive it from.</p>")
            continue
        overall = g["summary"].get(kind)
        lis = []
        for it in items:
            rk = ", ".join(f"{_e(l)} {_num(v)}" for l, v, _ in it["ranking"][:5])
            others = [a for a in it["acceptable"] if a != it["best"]]
            acc = ", ".join(_e(a) for a in others)
            lis.append(f"<li><b>{_e(it['situation'])}</b> &rarr; use <b>{_e(it['best'])}</b>"
                       + (f" (also within 1.5x: {acc})" if others else "")
                       + f"<br><span class='small'>{_e(it['metric'])}: {rk}</span></li>")
        out.append(f"<h4>{_e(q)}</h4><p>Overall camera (2 points per situation where it is best, 1 where it is within "
                   f"1.5x of the best): "
                   f"<b>{_e(overall or 'n/a')}</b>.</p><ul class='tree'>{''.join(lis)}</ul>")
    return "".join(out)


_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1200px;color:#222;\
line-height:1.4}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:3px;margin-top:2em}
table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 6px;font-size:.85em;\
vertical-align:top}
th{background:#f3f3f3;text-align:left}table.data td{text-align:right}
.ok{background:#d8f3d8}.partly{background:#fff2c6}.no{background:#f8d4d4}.na{background:#eee;color:#666}
.small{font-size:.8em;color:#555}.scroll{overflow-x:auto}figure{margin:14px 0}figcaption{font-size:.85em;color:#444}
img{max-width:100%;border:1px solid #eee}ul.tree li{margin:4px 0}code{background:#f5f5f5;padding:0 3px}
"""


# --------------------------------------------------------------------------- entry point


def write_report(out, rows, status=(), run_info=None) -> Path:
    """Write figures, ``findings.csv``, ``guidance.json`` and ``report.html`` into ``out``.

    Parameters
    ----------
    out : path
        Study directory (with ``parts/``).
    rows : list of dict
        Result rows (:func:`simsensors.studies.thesis.read_results`).
    status : list of dict
        Unit status records (``status.csv`` rows).
    run_info : dict, optional
        Configuration and timing of the run.

    Returns
    -------
    Path of ``report.html``.
    """
    out = Path(out)
    parts = out / "parts"
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    _NPZ_CACHE.clear()
    res = Results(rows)
    seeds = [r.get("seed") for r in res.rows if finite(r.get("seed"))]
    _FIRST_SEED["seed"] = min(seeds) if seeds else None
    style = _Style(res)
    run_info = run_info or {}
    judged = judge_findings(res, quick=bool(run_info.get("config", {}).get("quick")))
    seeds = sorted({int(r["seed"]) for r in res.rows if finite(r.get("seed"))})
    per_repeat = {"seeds": seeds} if any(j.per_repeat for j in judged) else None
    head = headline(judged)
    guidance = decision_guidance(res)
    guidance_thesis = decision_guidance(res, sensors=THESIS_SENSORS)
    _write_findings_csv(out / "findings.csv", judged, seeds)
    (out / "guidance.json").write_text(json.dumps({"all_sensors": guidance, "thesis_sensors": guidance_thesis},
                                                  indent=2, default=str), encoding="utf-8")

    figures = {}
    for exp, fn in (("spheres", lambda: fig_spheres(res, style, parts, fig_dir)),
                    ("board", lambda: fig_plane(res, style, parts, fig_dir, "board")),
                    ("wall", lambda: fig_plane(res, style, parts, fig_dir, "wall")),
                    ("cuboid", lambda: fig_cuboid(res, style, parts, fig_dir)),
                    ("pedal", lambda: fig_pedal(res, style, parts, fig_dir)),
                    ("decisions", lambda: fig_decisions(guidance, fig_dir))):
        # the figure shows every simulated sensor; the HTML gives both rankings
        try:
            figures[exp] = fn()
        except Exception as e:  # noqa: BLE001 - a broken figure must not lose the report
            figures[exp] = []
            figures.setdefault("_errors", []).append(f"{exp}: {type(e).__name__}: {e}")

    def figs(exp):
        return "".join(f"<figure><img src='figures/{_e(n)}' alt='{_e(n)}'><figcaption>{_e(c)}</figcaption></figure>"
                       for n, c in figures.get(exp, []))

    def rep_cell(j):
        if not per_repeat:
            return ""
        return f"<td class='small'>{_e(repeat_summary(j.per_repeat or []))}</td>"
    frows = "".join(_finding_row(j, rep_cell(j)) for j in judged)
    n_rep = len(per_repeat["seeds"]) if per_repeat else 1
    rep_head = "<th>on each repeat alone</th>" if per_repeat else ""
    rep_note = (f" The study captured every configuration {n_rep} times (seeds "
                f"{', '.join(str(s) for s in per_repeat['seeds'])}): the evidence uses the mean over the "
                "repeats (counts of shots count every repeat), the status is the robust one (the worst status "
                "over the repeats alone: reproduced only where every repeat reproduces it), the status on the "
                "mean is given under it, and the next column gives the status each repeat alone would have, as "
                "the thesis captured each configuration once. Figures of point clouds (side views, pocket "
                "profiles, pedal histograms and scans) show the first capture of each configuration."
                if per_repeat else "")
    sensors_run = res.unique("sensor")
    skipped = [s for s in status if s.get("status") in ("skipped", "error")]
    sk_html = "".join(f"<tr class='{'no' if s['status'] == 'error' else 'na'}'><td>{_e(s['status'])}</td>"
                      f"<td>{_e(s.get('experiment', ''))}</td><td>{_e(s.get('sensor', ''))}</td>"
                      f"<td>{_e(s.get('preset', ''))}</td><td>{_e(s.get('scene', ''))}</td>"
                      f"<td class='small'>{_e(s.get('reason', ''))}</td></tr>" for s in skipped)
    cfg = run_info.get("config", {})

    tables = {
        "spheres": _pivot_table(res, "spheres", "E_r", ("sphere_set", "distance_mm"), "E_r (mm)")
        + _pivot_table(res, "spheres", "E_s", ("sphere_set", "distance_mm"), "E_s (mm)")
        + _pivot_table(res, "spheres", "PF", ("sphere_set", "distance_mm"), "PF (mm)")
        + _pivot_table(res, "spheres", "probing_cropped", ("sphere_set", "distance_mm"),
                       "share of the sphere ROI outside the probing crop (PF, PS, SD)")
        + _pivot_table(res, "spheres", "fit_failures", ("sphere_set", "distance_mm"), "failed sphere fits (of 5)", 0),
        "board": _pivot_table(res, "board", "E_f", ("angle_deg", "distance_mm"), "E_f (mm)")
        + _pivot_table(res, "board", "E_f_z", ("angle_deg", "distance_mm"), "E_f_z (mm, thesis eq. 3.5, along z)")
        + _pivot_table(res, "board", "E_d", ("angle_deg", "distance_mm"), "E_d (mm, thesis definition)")
        + _pivot_table(res, "board", "E_d_vs_truth", ("angle_deg", "distance_mm"), "E_d_vs_truth (mm)")
        + _pivot_table(res, "board", "F", ("angle_deg", "distance_mm"), "F (mm)"),
        "wall": _pivot_table(res, "wall", "E_f", ("angle_deg", "distance_mm"), "E_f (mm)")
        + _pivot_table(res, "wall", "E_f_z", ("angle_deg", "distance_mm"), "E_f_z (mm, thesis eq. 3.5, along z)")
        + _pivot_table(res, "wall", "E_d", ("angle_deg", "distance_mm"), "E_d (mm, thesis definition)")
        + _pivot_table(res, "wall", "E_d_vs_truth", ("angle_deg", "distance_mm"), "E_d_vs_truth (mm)"),
        "cuboid": _pivot_table(res, "cuboid", "E_p", ("pocket", "distance_mm"), "E_p (mm)")
        + _pivot_table(res, "cuboid", "pocket_depth", ("pocket", "distance_mm"), "measured pocket depth (mm; true 10)"),
        "pedal": _pivot_table(res, "pedal", "E_m", ("pipeline",), "E_m (mm)")
        + _pivot_table(res, "pedal", "registration_fitness", ("pipeline",), "registration fitness")
        + _pedal_points_table(res),
    }
    sections = []
    titles = {"spheres": "Spheres: shape and spacing (E_r, E_s, PF, PS, SD)",
              "board": "Wooden board: flat form and distance (E_f, E_d, F)",
              "wall": "Concrete wall: flat form and distance (E_f, E_d, F)",
              "cuboid": "Cut-out cuboids: concave profile (E_p)",
              "pedal": "Free-form pedal: multi-view scan (E_m) and the cost of the fusion pipeline"}
    for exp, t in titles.items():
        body = tables.get(exp, "") + figs(exp)
        if exp == "pedal" and body:
            body = ("<p>Three pipelines fuse the same frames: <b>thesis</b> (frame-to-frame ICP without an initial "
                    "guess, append only new points), <b>open3d</b> (multiway registration with loop closures, then "
                    "TSDF integration) and <b>true_poses</b> (TSDF with the exact trajectory: the sensor's floor). "
                    "The difference between the rows is what the pipeline costs.</p>" + body)
        sections.append(f"<h2 id='{exp}'>{_e(t)}</h2>" + (body or "<p class='na'>Not run.</p>"))
    errs = figures.get("_errors", [])
    doc = f"""<!doctype html><html><head><meta charset='utf-8'><title>simsensors: simulated thesis study</title>
<style>{_CSS}</style></head><body>
<h1>Simulated depth-camera study (thesis replication)</h1>
<p>Depth cameras simulated on physically rendered scenes and measured like the metrology study of the thesis
(F. Čacký, <i>Creation of 3D model using common depth sensors and its limitations</i>, bachelor's thesis,
Czech Technical University in Prague, 2022: artefacts section 3.2, measures sections 3.4-3.7, results
chapter 5). Values in millimetres. Results: <code>results.csv</code> (long format),
findings: <code>findings.csv</code>, decision guidance: <code>guidance.json</code>, \
unit status: <code>status.csv</code>.</p>
<table><tr><th>sensors with results</th><td>{_e(', '.join(sensors_run) or 'none')}</td></tr>
<tr><th>mode</th><td>{'quick' if cfg.get('quick') else 'full'}; ROI by {_e(cfg.get('roi', 'truth'))}; \
seed {_e(cfg.get('seed', 0))}; {n_rep} capture(s) per configuration</td></tr>
<tr><th>sensor parameters</th><td>{_e(_overrides_text(cfg.get('sensor_params') or {}))}</td></tr>
<tr><th>units</th><td>{_e(run_info.get('n_units', '?'))} ({_e(run_info.get('n_reused', 0))} reused from a previous run,
{_e(run_info.get('n_errors', 0))} failed, {len([s for s in status if s.get('status') == 'skipped'])} skipped)</td></tr>
<tr><th>run time</th><td>{_num(run_info.get('elapsed_s'), 0)} s with {_e(run_info.get('jobs', 1))} job(s) \
on {_e(run_info.get('cpu_count', '?'))} cores</td></tr>
<tr><th>findings</th><td>{_headline_html(head, n_rep)}</td></tr>
<tr><th>fitted or predicted</th><td>{_roles_html(res)}</td></tr></table>
<h2 id='findings'>Findings: the thesis' results against the simulation</h2>
<p class='small'>Each row restates one behaviour the thesis reports, where the thesis states it (section, figure) with
our paraphrase of the statement, the criterion used to decide it with every earlier criterion (changed after
simulated results had been seen) and the status under it, and the simulated numbers. "not available": the
sensor or experiment did not run. Distance criteria use E_d_vs_truth (the sensor's own
bias); E_d as the thesis defines it also carries the perspective weighting of a tilted plane, which the ideal sensor
shows too.{rep_note}</p>
<table><tr><th>id</th><th>thesis behaviour</th><th>criterion</th><th>status</th>{rep_head}\
<th>simulated evidence</th></tr>{frows}</table>
<h2 id='guidance'>Decision guidance derived from the results</h2>
<p class='small'>Situations and rankings come from this run's numbers (lower error is better; the ideal sensor is
left out; for distance a sensor must return at least half of the ROI).</p>
<h3>Among the thesis' three cameras (Basler ToF, RealSense D415, OAK-D-Lite)</h3>
{_guidance_html(guidance_thesis)}
<h3>Among every simulated sensor</h3>
{_guidance_html(guidance)}{figs('decisions')}
{''.join(sections)}
<h2 id='skipped'>Skipped and failed units</h2>
{('<table><tr><th>status</th><th>experiment</th><th>sensor</th><th>preset</th><th>scene</th><th>reason</th></tr>'
  + sk_html + '</table>') if sk_html else '<p>None.</p>'}
{('<p class="no">Figure errors: ' + _e('; '.join(errs)) + '</p>') if errs else ''}
<h2>Configuration</h2><pre class='small'>{_e(json.dumps(run_info, indent=1, default=str))}</pre>
</body></html>"""
    path = out / "report.html"
    tmp = out / ".report.html.tmp"
    tmp.write_text(doc, encoding="utf-8")
    tmp.replace(path)
    return path


def _pedal_points_table(res: Results) -> str:
    sel = res.select(experiment="pedal", metric="E_m")
    if not sel.rows:
        return ""
    pipes = [p for p in ("thesis", "open3d", "true_poses") if sel.select(pipeline=p).rows]
    body = []
    for s, p in _configs(sel):
        cells = []
        for pipe in pipes:
            r = sel.select(sensor=s, preset=p, pipeline=pipe).rows
            cells.append(f"<td>{r[0]['n_points']}</td>" if r and r[0]["n_points"] is not None else "<td>&ndash;</td>")
        body.append(f"<tr><th>{_e(label(s, p))}</th>{''.join(cells)}</tr>")
    head = "".join(f"<th>{_e(p)}</th>" for p in pipes)
    return (_pivot_table(res, "pedal", "E_m_sampled", ("pipeline",),
                         "E_m with the thesis' finite reference sampling (nearest of 60000 mesh samples, mm)")
            + f"<h4>points in the fused scan</h4><table class='data'><tr><th>sensor</th>{head}</tr>"
            f"{''.join(body)}</table>")
