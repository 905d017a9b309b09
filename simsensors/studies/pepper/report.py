"""Figures and ``report.html`` of the Pepper study: simulated tables beside the published ones.

Published values: Bauer et al. 2019 (IEEE Access 7, doi:10.1109/ACCESS.2019.2960798), tables 1-3.
The pattern checks test, on the simulated and on the published numbers alike, the behaviour the
paper reports: FusionV2 keeps Pepper's distance accuracy and the monocular density, Pepper's density is about
a quarter and its planarity worsens with distance. FusionV1's properties (the monocular scale error, Pepper's
low density) hold by construction of the method and are stated, not scored (:data:`BY_CONSTRUCTION`).

The headline (:func:`headline_agreement`) counts the predicted numbers only (``role`` of results.csv,
:mod:`simsensors.studies.validation`); the fitted ones are shown beside it, labelled fitted.
"""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from ..common import finite, format_number, pyplot, save_figure
from ..validation import fitted_numbers, role_of


def _save(fig, fig_dir: Path, name: str) -> str:
    save_figure(fig, fig_dir, name, dpi=100)
    return f"figures/{name}"

__all__ = ["PUBLISHED", "METHOD_LABELS", "AGREE_FACTOR", "BY_CONSTRUCTION", "pattern_checks", "by_construction",
           "headline_agreement", "write_report"]

_DIST = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5)


def _col(*vals):
    return dict(zip(_DIST, vals))


#: metric -> method -> {distance_m: published value} (Bauer et al. 2019, tables 1, 2, 3; mm and %).
PUBLISHED = {
    "planarity_rmse_mm": {
        "pepper": _col(12.422, 23.2205, 37.6301, 56.4277, 70.0697, 112.202),
        "monocular": _col(22.0738, 11.9214, 19.7721, 69.0246, 62.7262, 47.8647),
        "fusion_v1": _col(22.2634, 12.3538, 21.2261, 67.4973, 61.3264, 38.4259),
        "fusion_v2": _col(15.1578, 12.079, 22.2253, 73.1071, 71.8479, 53.9838),
    },
    "distance_rmse_mm": {
        "pepper": _col(93.7632, 81.9094, 55.7695, 70.1055, 119.266, 285.817),
        "monocular": _col(430.007, 23.0732, 214.786, 198.306, 427.858, 758.839),
        "fusion_v1": _col(430.114, 23.5829, 214.566, 197.639, 427.958, 758.784),
        "fusion_v2": _col(91.2979, 79.1551, 129.712, 120.525, 106.923, 345.566),
    },
    "density_pct": {
        "pepper": _col(23.9551, 23.5073, 23.4122, 23.2482, 23.2825, 22.9414),
        "monocular": _col(100, 100, 100, 100, 100, 100),
        "fusion_v1": _col(23.9551, 39.8207, 23.4122, 23.2482, 23.2825, 22.9414),
        "fusion_v2": _col(100, 100, 100, 100, 100, 100),
    },
}
METHOD_LABELS = {"pepper": "Pepper", "monocular": "Monocular", "fusion_v1": "FusionV1", "fusion_v2": "FusionV2"}
METRIC_LABELS = {"planarity_rmse_mm": "Planarity RMSE to the fitted plane (mm)",
                 "distance_rmse_mm": "RMSE to the true plane (mm)",
                 "density_pct": "Density on the 640 x 480 grid (%)"}
_COLOURS = {"pepper": "#d62728", "monocular": "#1f77b4", "fusion_v1": "#ff7f0e", "fusion_v2": "#2ca02c",
            "xtion": "#9467bd", "d415": "#8c564b", "pepper_xtion": "#d62728"}


# --------------------------------------------------------------------------- pattern checks


def pattern_checks(table: dict, distances) -> list[dict]:
    """The published pattern as checks on ``table[(method, metric, distance)] -> value``.

    Returns a list of ``{"name", "rule", "ok", "detail", "uses"}``; ``ok`` is None when no distance applies;
    ``uses``: the ``(method, metric, distance)`` numbers the check read (the report marks the fitted ones).
    FusionV1's properties are not among them: they hold by construction (:func:`by_construction`).
    """
    read = []

    def v(method, metric, d):
        read.append((method, metric, d))
        x = table.get((method, metric, d))
        return float(x) if finite(x) else float("nan")

    checks = []

    def add(name, rule, per_d):
        per_d = [(d, ok, txt) for d, ok, txt in per_d if ok is not None]
        ok = all(o for _, o, _ in per_d) if per_d else None
        detail = "; ".join(f"{d:.1f} m: {txt}{'' if o else ' (fails)'}" for d, o, txt in per_d)
        checks.append({"name": name, "rule": rule, "ok": ok, "detail": detail or "no distance applies",
                       "uses": list(dict.fromkeys(read))})
        read.clear()

    add("FusionV2 keeps the monocular density", "FusionV2 density >= 99 % at every distance",
        [(d, v("fusion_v2", "density_pct", d) >= 99.0, f"{format_number(v('fusion_v2', 'density_pct', d))} %")
         for d in distances])
    rows = []
    for d in distances:
        p, m, f2 = (v(k, "distance_rmse_mm", d) for k in ("pepper", "monocular", "fusion_v2"))
        applies = m - p > 50.0
        rows.append((d, (f2 <= p + 0.5 * (m - p)) if applies else None,
                     f"V2 {format_number(f2)} vs Pepper {format_number(p)}, mono {format_number(m)} mm"))
    add("FusionV2 keeps Pepper's distance accuracy",
        "FusionV2 distance RMSE <= Pepper + half of the monocular excess, wherever the monocular map is "
        "more than 50 mm worse than Pepper", rows)
    add("Pepper density about a quarter", "Pepper density between 20 and 26 % at every distance",
        [(d, 20.0 <= v("pepper", "density_pct", d) <= 26.0, f"{format_number(v('pepper', 'density_pct', d))} %")
         for d in distances])
    near, far = min(distances), max(distances)
    pn, pf = v("pepper", "planarity_rmse_mm", near), v("pepper", "planarity_rmse_mm", far)
    add("Pepper planarity worsens with distance", f"Pepper planarity at {far:.1f} m > 3 x that at {near:.1f} m",
        [(far, (pf > 3 * pn) if far > near else None, f"{format_number(pf)} vs {format_number(pn)} mm")])
    return checks


#: FusionV1 keeps the raw monocular depth where Pepper has a reading (simsensors.fusion.fusion_v1): what follows
#: from that definition is stated, not scored as a finding (it cannot fail). name -> statement.
BY_CONSTRUCTION = {
    "FusionV1 inherits the monocular scale error":
        "FusionV1's depth is the unscaled monocular depth, so its RMSE to the true plane is the monocular one "
        "on a subset of the board's pixels",
    "FusionV1 has Pepper's low density":
        "FusionV1 keeps a pixel only where Pepper has a registered reading, so its density is at most Pepper's "
        "(about a quarter: 320 x 240 registered onto 640 x 480)",
}


def by_construction(table: dict, distances) -> list[dict]:
    """The :data:`BY_CONSTRUCTION` statements with the values that illustrate them (``{"name", "statement",
    "detail"}``): not checks; a value that contradicts one is an implementation error, caught by the tests."""
    def v(method, metric, d):
        x = table.get((method, metric, d))
        return format_number(float(x) if finite(x) else float("nan"))

    out = []
    for name, statement in BY_CONSTRUCTION.items():
        if "scale error" in name:
            detail = "; ".join(f"{d:.1f} m: V1 {v('fusion_v1', 'distance_rmse_mm', d)} vs mono "
                               f"{v('monocular', 'distance_rmse_mm', d)} mm" for d in distances)
        else:
            detail = "; ".join(f"{d:.1f} m: V1 {v('fusion_v1', 'density_pct', d)} vs Pepper "
                               f"{v('pepper', 'density_pct', d)} %" for d in distances)
        out.append({"name": name, "statement": statement, "detail": detail})
    return out


#: A simulated number agrees with the published one when their ratio lies within [1 / F, F] (fixed with the
#: protocol, docs/validation.md, before the held-out refit's results were seen).
AGREE_FACTOR = 1.25
#: (method, metric) numbers left out of the headline whatever their role: they hold by construction. FusionV1's
#: are the monocular (or Pepper's) numbers again on a subset of pixels (counting them would count those twice);
#: the monocular density is 100 % because the network's output is dense.
BY_CONSTRUCTION_ROWS = frozenset({("fusion_v1", "planarity_rmse_mm"), ("fusion_v1", "distance_rmse_mm"),
                                  ("fusion_v1", "density_pct"), ("monocular", "density_pct")})


def headline_agreement(rows, factor: float = AGREE_FACTOR, exclude=BY_CONSTRUCTION_ROWS) -> dict:
    """Agreement counts of results.csv ``rows`` with a published value, by role.

    Returns ``{"predicted": {...}, "fitted": {...}, "by_construction": {...}, "factor": factor}``, each with
    ``n`` (numbers with a published value), ``agree`` (ratio within [1 / factor, factor]) and ``by_method``
    ({method: [agree, n]}). The headline is ``predicted``; ``fitted`` numbers agree partly because of the fit and
    are no evidence; rows of ``exclude`` ((method, metric) pairs) are counted under ``by_construction`` only.
    A row without ``role`` gets it from :func:`simsensors.studies.validation.role_of` (results.csv of older runs).
    """
    out = {"factor": float(factor)}
    fitted = None
    for role in ("predicted", "fitted", "by_construction"):
        out[role] = {"n": 0, "agree": 0, "by_method": {}}
    for r in rows:
        pub, val = r.get("published"), r.get("value")
        if not finite(pub) or float(pub) == 0:
            continue
        role = r.get("role")
        if role not in ("fitted", "predicted"):
            fitted = fitted_numbers("pepper") if fitted is None else fitted
            role = role_of("pepper", r["method"], r["metric"], r["distance_m"], fitted=fitted)
        ok = finite(val) and float(val) > 0 and 1.0 / factor <= float(val) / float(pub) <= factor
        c = out["by_construction" if (r["method"], r["metric"]) in exclude else role]
        c["n"] += 1
        c["agree"] += int(ok)
        bm = c["by_method"].setdefault(r["method"], [0, 0])
        bm[0] += int(ok)
        bm[1] += 1
    return out


# --------------------------------------------------------------------------- figures


def fig_metrics(table, distances, fig_dir) -> str:
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, (metric, label) in zip(axes, METRIC_LABELS.items()):
        for method, name in METHOD_LABELS.items():
            c = _COLOURS[method]
            sim = [table.get((method, metric, d), np.nan) for d in distances]
            ax.plot(distances, sim, "-o", color=c, label=f"{name} (sim.)", ms=5)
            pub = PUBLISHED[metric][method]
            ax.plot(list(pub), list(pub.values()), "--s", color=c, mfc="none", alpha=0.7, label=f"{name} (paper)",
                    ms=5)
        ax.set_xlabel("distance (m)")
        ax.set_title(label, fontsize=10)
        if metric == "distance_rmse_mm":
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    return _save(fig, fig_dir, "metrics_vs_published.png")


def fig_maps(pairs, fig_dir) -> str | None:
    if not pairs:
        return None
    plt = pyplot()
    ds = sorted(pairs)
    pick = sorted({ds[0], ds[len(ds) // 2], ds[-1]})
    fig, axes = plt.subplots(len(pick), 5, figsize=(17, 2.9 * len(pick)), squeeze=False)
    from matplotlib.colors import ListedColormap  # deferred: matplotlib, the studies extra
    src_cmap = ListedColormap(["black", "#2ca02c", "#d62728"])
    for row, d in zip(axes, pick):
        pr = pairs[d]
        v2 = pr["v2"]
        mono = np.asarray(pr["mono_frame"].depth_m, float)
        board = pr["mask"]
        lo, hi = np.nanpercentile(v2.depth_m[board], [1, 99]) if board.any() else (None, None)
        panels = [(v2.registered_depth_m, f"{d:.1f} m: Pepper (registered)"),
                  (mono, "monocular (raw scale)"),
                  (v2.depth_m, "FusionV2 depth")]
        for ax, (img, title) in zip(row[:3], panels):
            im = ax.imshow(np.where(np.isfinite(img), img, np.nan), cmap="turbo",
                           vmin=None if title.startswith("mono") else lo, vmax=None if title.startswith("mono") else hi,
                           interpolation="nearest")
            fig.colorbar(im, ax=ax, fraction=0.035, label="m")
            ax.set_title(title, fontsize=9)
        row[3].imshow(v2.source, cmap=src_cmap, vmin=-0.5, vmax=2.5, interpolation="nearest")
        row[3].contour(board, levels=[0.5], colors="w", linewidths=0.7)
        row[3].set_title("FusionV2 source: green mono, red Pepper, black none", fontsize=8)
        im = row[4].imshow(v2.planarity, cmap="viridis", vmin=0, vmax=1, interpolation="nearest")
        fig.colorbar(im, ax=row[4], fraction=0.035)
        row[4].set_title(f"planarity (r = {v2.params['r_m'] * 100:.0f} cm, d = {v2.params['d_m'] * 1000:.0f} mm)",
                         fontsize=9)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    return _save(fig, fig_dir, "maps.png")


def fig_inputs(input_rows, fig_dir) -> str | None:
    if not input_rows:
        return None
    plt = pyplot()
    sensors = list(dict.fromkeys(r["depth_sensor"] for r in input_rows))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, metric in zip(axes, METRIC_LABELS):
        for s in sensors:
            c = _COLOURS.get(s, "k")
            for method, ls in (("depth", "--"), ("fusion_v2", "-")):
                pts = sorted((r["distance_m"], r["value"]) for r in input_rows
                             if r["depth_sensor"] == s and r["method"] == method and r["metric"] == metric)
                if pts:
                    ax.plot(*zip(*pts), ls, marker="o", color=c, ms=4,
                            label=f"{s} {'alone' if method == 'depth' else '+ mono, FusionV2'}")
        pts = sorted((r["distance_m"], r["value"]) for r in input_rows
                     if r["depth_sensor"] == sensors[0] and r["method"] == "monocular" and r["metric"] == metric)
        if pts:
            ax.plot(*zip(*pts), ":", marker="x", color=_COLOURS["monocular"], label="monocular alone")
        ax.set_title(METRIC_LABELS[metric], fontsize=10)
        ax.set_xlabel("distance (m)")
        if metric == "distance_rmse_mm":
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return _save(fig, fig_dir, "inputs.png")


def _sweep_means(sweep_rows):
    """{parameter: [(value, mean planarity, mean distance, mean density, mean mono share)]} over distances."""
    out = {}
    for p in dict.fromkeys(r["parameter"] for r in sweep_rows):
        vals = sorted({r["parameter_value"] for r in sweep_rows if r["parameter"] == p})
        lines = []
        for val in vals:
            def mean(metric):
                xs = [r["value"] for r in sweep_rows if r["parameter"] == p and r["parameter_value"] == val
                      and r["metric"] == metric and finite(r["value"])]
                return float(np.mean(xs)) if xs else float("nan")
            lines.append((val, mean("planarity_rmse_mm"), mean("distance_rmse_mm"), mean("density_pct"),
                          mean("mono_share_pct")))
        out[p] = lines
    return out


def fig_sweep(sweep_rows, table, distances, fig_dir) -> str | None:
    if not sweep_rows:
        return None
    plt = pyplot()
    means = _sweep_means(sweep_rows)
    fig, axes = plt.subplots(2, len(means), figsize=(5 * len(means), 8), squeeze=False,
                             gridspec_kw={"height_ratios": [1.4, 1]})
    ref = {m: (np.nanmean([table.get((m, "planarity_rmse_mm", d), np.nan) for d in distances]),
               np.nanmean([table.get((m, "distance_rmse_mm", d), np.nan) for d in distances]))
           for m in ("pepper", "monocular")}
    unit = {"r_m": ("r", 100, "cm"), "d_m": ("d", 1000, "mm"), "Tp": ("Tp", 1, "")}
    for k, (p, lines) in enumerate(means.items()):
        ax, bx = axes[0, k], axes[1, k]
        sym, scale, u = unit.get(p, (p, 1, ""))
        x = [l[1] for l in lines]
        y = [l[2] for l in lines]
        ax.plot(x, y, "-o", color=_COLOURS["fusion_v2"], label="FusionV2")
        for i, (val, xi, yi, _, _) in enumerate(lines):
            ax.annotate(f"{val * scale:g}{u}", (xi, yi), fontsize=7, xytext=(4, 6 if i % 2 else -10),
                        textcoords="offset points")
        for m, (px, py) in ref.items():
            ax.plot([px], [py], "s", color=_COLOURS[m], label=METHOD_LABELS[m] + " alone")
        ax.set_xlabel("planarity RMSE (mm)")
        ax.set_ylabel("RMSE to the true plane (mm)")
        ax.set_yscale("log")
        ax.set_title(f"sweep of {sym} (others at defaults), means over distances", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        vals = [l[0] * scale for l in lines]
        bx.plot(vals, [l[4] for l in lines], "-o", color=_COLOURS["monocular"], label="board from monocular (%)")
        bx.plot(vals, [l[3] for l in lines], "--s", color=_COLOURS["fusion_v2"], label="FusionV2 density (%)")
        if p in ("r_m", "d_m"):
            bx.set_xscale("log")
            bx.minorticks_off()
        bx.set_xticks(vals)
        bx.set_xticklabels([f"{v:g}" for v in vals], fontsize=8)
        bx.set_xlabel(f"{sym} ({u})" if u else sym)
        bx.set_ylim(-5, 105)
        bx.grid(alpha=0.3)
        bx.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, fig_dir, "sweep.png")


# --------------------------------------------------------------------------- html


_CSS = """body{font-family:system-ui,sans-serif;max-width:1250px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.6em 0 1.4em;font-size:0.9em}th,td{border:1px solid #ccc;padding:3px 7px;
text-align:right}th{background:#f2f2f2}td.fit{background:#fdf6e3}td.l,th.l{text-align:left}td.pub{color:#666}.ok{color:#1a7f37;font-weight:600}
.no{color:#c62828;font-weight:600}.na{color:#777}img{max-width:100%}code{background:#f4f4f4;padding:0 3px}
.small{font-size:0.85em;color:#555}"""


def _table_html(metric, table, distances, roles=None) -> str:
    """Simulated beside published; a simulated value whose published number a fit used is labelled fitted."""
    roles = roles or {}
    nd = 1
    head = "<tr><th>distance (m)</th>" + "".join(
        f"<th>{METHOD_LABELS[m]}<br>sim.</th><th>{METHOD_LABELS[m]}<br>paper</th>" for m in METHOD_LABELS) + "</tr>"
    body = []
    for d in distances:
        cells = []
        for m in METHOD_LABELS:
            fit = roles.get((m, metric, d)) == "fitted"
            cells.append(f"<td{' class=fit' if fit else ''}>{format_number(table.get((m, metric, d)), nd)}"
                         f"{' <i>fitted</i>' if fit else ''}</td>")
            cells.append(f"<td class='pub'>{format_number(PUBLISHED[metric][m].get(d), nd)}</td>")
        body.append(f"<tr><td>{d:.1f}</td>{''.join(cells)}</tr>")
    return f"<h3>{html.escape(METRIC_LABELS[metric])}</h3><table>{head}{''.join(body)}</table>"


def _checks_html(sim_checks, pub_checks, roles=None) -> str:
    roles = roles or {}

    def mark(ok):
        return {True: "<span class='ok'>yes</span>", False: "<span class='no'>no</span>",
                None: "<span class='na'>n/a</span>"}[ok]
    rows = []
    for s, p in zip(sim_checks, pub_checks):
        fit = [f"{METHOD_LABELS.get(m, m)} {m2.split('_')[0]} {d:.1f} m" for m, m2, d in s.get("uses", [])
               if roles.get((m, m2, d)) == "fitted"]
        rows.append(f"<tr><td class='l'><b>{html.escape(s['name'])}</b><br><span class='small'>"
                    f"{html.escape(s['rule'])}</span></td><td>{mark(s['ok'])}</td><td class='l small'>"
                    f"{html.escape(s['detail'])}</td><td>{mark(p['ok'])}</td>"
                    f"<td class='l small'>{html.escape(', '.join(fit)) or 'none'}</td></tr>")
    return ("<table><tr><th class='l'>published pattern</th><th>simulated</th><th class='l'>simulated values</th>"
            "<th>paper</th><th class='l'>fitted numbers it reads</th></tr>" + "".join(rows) + "</table>")


def _by_construction_html(items) -> str:
    lis = "".join(f"<li><b>{html.escape(i['name'])}</b>: {html.escape(i['statement'])}. <span class='small'>"
                  f"({html.escape(i['detail'])})</span></li>" for i in items)
    return ("<h3>By construction (not findings)</h3><p class='small'>These follow from FusionV1's definition "
            "and cannot fail; they are not counted as reproduced behaviour.</p><ul>" + lis + "</ul>")


def _headline_html(h) -> str:
    f = h["factor"]

    def line(role):
        c = h[role]
        per = ", ".join(f"{METHOD_LABELS.get(m, m)} {a}/{n}" for m, (a, n) in c["by_method"].items())
        return f"{c['agree']} of {c['n']} within x{f:g} of the published value" + (f" ({per})" if per else "")
    return ("<h2>Headline: predicted numbers</h2>"
            f"<p><b>Predicted</b> (no calibration used the published number): {line('predicted')}.</p>"
            f"<p class='small'><i>Fitted</i> (a calibration used the published number; agreement partly built in, "
            f"no evidence): {line('fitted')}.</p>"
            f"<p class='small'>Not counted, by construction (FusionV1's numbers repeat the monocular and Pepper "
            f"ones on a subset of pixels; the monocular output is dense): {line('by_construction')}. Roles: column "
            "<code>role</code> of results.csv, assigned by <code>simsensors.studies.validation</code> "
            "(docs/validation.md).</p>")


def _inputs_html(input_rows) -> str:
    if not input_rows:
        return ""
    sensors = list(dict.fromkeys(r["depth_sensor"] for r in input_rows))
    ds = sorted({r["distance_m"] for r in input_rows})
    idx = {(r["depth_sensor"], r["method"], r["metric"], r["distance_m"]): r["value"] for r in input_rows}
    out = []
    for metric in METRIC_LABELS:
        head = "<tr><th>distance (m)</th><th>monocular</th>" + "".join(
            f"<th>{s}<br>alone</th><th>{s}<br>FusionV1</th><th>{s}<br>FusionV2</th>" for s in sensors) + "</tr>"
        body = []
        for d in ds:
            cells = [f"<td>{format_number(idx.get((sensors[0], 'monocular', metric, d)))}</td>"]
            for s in sensors:
                cells += [f"<td>{format_number(idx.get((s, m, metric, d)))}</td>"
                          for m in ("depth", "fusion_v1", "fusion_v2")]
            body.append(f"<tr><td>{d:.1f}</td>{''.join(cells)}</tr>")
        out.append(f"<h4>{html.escape(METRIC_LABELS[metric])}</h4><table>{head}{''.join(body)}</table>")
    return "".join(out)


def _sweep_html(sweep_rows) -> str:
    if not sweep_rows:
        return ""
    means = _sweep_means(sweep_rows)
    out = ["<table><tr><th class='l'>parameter</th><th>value</th><th>planarity RMSE (mm)</th>"
           "<th>RMSE to true plane (mm)</th><th>density (%)</th><th>monocular share (%)</th></tr>"]
    for p, lines in means.items():
        for val, pl, dist, dens, share in lines:
            out.append(f"<tr><td class='l'>{html.escape(p)}</td><td>{val:g}</td><td>{format_number(pl)}</td>"
                       f"<td>{format_number(dist)}</td><td>{format_number(dens)}</td><td>{format_number(share)}</td></tr>")
    out.append("</table><p class='small'>Means over the distances of the run; one parameter varied at a time, "
               "the others at their defaults; per-distance values in <code>sweep.csv</code>.</p>")
    return "".join(out)


def _sensor_notes(descriptions: dict) -> str:
    """One line per sensor; the Pepper lens-cover provenance called out (it sets Pepper's ripple)."""
    if not descriptions:
        return ""
    items = []
    for name, d in descriptions.items():
        params = d.get("params", {}) if isinstance(d, dict) else {}
        cover = params.get("cover")
        note = ""
        if isinstance(cover, dict):
            note = f" - lens cover: {html.escape(str(cover.get('source', cover)))}"
        elif "cover" in params and cover is None:
            note = " - no lens cover"
        items.append(f"<li><code>{html.escape(str(name))}</code> preset {html.escape(str(d.get('preset')))}{note}</li>")
    return "<p class='small'>Sensors:</p><ul class='small'>" + "".join(items) + "</ul>"


def write_report(out, rows, input_rows=(), sweep_rows=(), pairs=None, run_info=None) -> Path:
    """Write ``figures/*.png`` and ``report.html`` under ``out``; returns the report path."""
    out = Path(out)
    fig_dir = out / "figures"
    run_info = run_info or {}
    table = {(r["method"], r["metric"], float(r["distance_m"])): r["value"] for r in rows}
    distances = sorted({float(r["distance_m"]) for r in rows})
    pub_table = {(m, metric, d): v for metric, by_m in PUBLISHED.items() for m, col in by_m.items()
                 for d, v in col.items()}
    sim_checks = pattern_checks(table, distances)
    pub_checks = pattern_checks(pub_table, distances)
    fitted = fitted_numbers("pepper")
    roles = {(m, metric, d): role_of("pepper", m, metric, d, fitted=fitted)
             for metric in METRIC_LABELS for m in METHOD_LABELS for d in set(distances) | set(_DIST)}
    headline = headline_agreement(rows)
    figs = {"metrics": fig_metrics(table, distances, fig_dir), "maps": fig_maps(pairs or {}, fig_dir),
            "inputs": fig_inputs(list(input_rows), fig_dir),
            "sweep": fig_sweep(list(sweep_rows), table, distances, fig_dir)}

    cfg = run_info.get("config", {})
    v2p = cfg.get("fusion_v2", {})
    per_d = run_info.get("per_distance", {})
    detail_rows = []
    for key, info in per_d.items():
        al = info.get("alignment", {})
        sh = info.get("v2_source_share_board", {})
        tm = info.get("timings_s", {})
        detail_rows.append(
            f"<tr><td>{key}</td><td>{format_number(al.get('scale'), 4)}</td>"
            f"<td>{format_number(1e3 * np.linalg.norm(al.get('t_m', [np.nan] * 3)))}</td>"
            f"<td>{format_number(1e3 * al.get('pair_rmse_m', np.nan))}</td>"
            f"<td>{al.get('n_inliers', '-')}/{al.get('n_pairs', '-')}</td>"
            f"<td>{format_number(100 * sh.get('monocular', np.nan))}</td>"
            f"<td>{format_number(100 * sh.get('depth', np.nan))}</td>"
            f"<td>{format_number(100 * sh.get('none', np.nan))}</td>"
            f"<td>{format_number(info.get('v1_median_ratio'), 3)}</td>"
            f"<td>{format_number(tm.get('total'), 2)}</td></tr>")
    details = ("<table><tr><th>distance (m)</th><th>similarity scale</th><th>|t| (mm)</th><th>pair RMSE (mm)</th>"
               "<th>pairs kept</th><th>board from mono (%)</th><th>from Pepper (%)</th><th>empty (%)</th>"
               "<th>V1 median z_mono/z_Pepper</th><th>V2 time (s)</th></tr>" + "".join(detail_rows) + "</table>")

    def img(key, alt):
        return f"<p><img src='{figs[key]}' alt='{html.escape(alt)}'></p>" if figs.get(key) else ""

    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>Pepper study (simulated)</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>Pepper whiteboard study: simulated against published</h1>",
        f"<p class='small'>Depth sensor <code>{html.escape(str(cfg.get('depth_sensor', '')))}</code>, monocular "
        f"<code>{html.escape(str(cfg.get('mono_sensor', '')))}</code>, seed {cfg.get('seed', '')}, board segmentation "
        f"<code>{html.escape(str(cfg.get('segmentation', '')))}</code>, "
        f"{'quick run, ' if run_info.get('quick') else ''}"
        f"{len(distances)} distance(s), {format_number(run_info.get('elapsed_s'), 0)} s. "
        "Published values: Bauer et al. 2019, "
        "IEEE Access 7, tables 1-3. All measures on the board pixels of the 640 x 480 colour "
        "grid.</p>",
        _sensor_notes(run_info.get("sensors", {})),
        _headline_html(headline),
        "<h2>Published pattern</h2>", _checks_html(sim_checks, pub_checks, roles),
        "<p class='small'>Each rule is evaluated on the simulated values and, for comparison, on the paper's; "
        "the last column names the fitted numbers a rule reads.</p>",
        _by_construction_html(by_construction(table, distances)),
        "<h2>Tables</h2>",
        "<p class='small'>Simulated values marked <i>fitted</i>: a calibration used the published number beside "
        "it; every other simulated value is predicted.</p>",
        *[_table_html(m, table, sorted(set(distances) | set(_DIST)), roles) for m in METRIC_LABELS],
        "<p class='small'>'-': distance not simulated in this run.</p>" if set(_DIST) - set(distances) else "",
        img("metrics", "metrics against distance"),
        "<h2>FusionV2 per distance</h2>", details, img("maps", "depth maps and FusionV2 sources"),
        "<h2>Methods and parameters</h2>",
        "<ul>"
        f"<li>FusionV2: uniform sampling (voxel {format_number(1e3 * v2p.get('sample_voxel_m', np.nan), 0)} mm) of the "
        "registered Pepper cloud and the monocular points at the same pixels; similarity (rotation, translation, "
        "scale) by a trimmed Umeyama fit on the pairs refined by scaled ICP; per-point planarity (radius "
        f"r = {format_number(1e3 * v2p.get('r_m', np.nan), 0)} mm, RANSAC plane, share within d = "
        f"{format_number(1e3 * v2p.get('d_m', np.nan), 0)} mm); monocular point where planarity &gt; Tp = "
        f"{v2p.get('Tp', '')}, else Pepper's point, else empty. The paper gives no values for r, d, Tp: these "
        "defaults are estimates (see the sweep below and <code>simsensors.fusion.fusion</code>).</li>"
        "<li>FusionV1: the paper describes it only by its outcome (strict filter, low density, monocular scale "
        "error kept). Reconstruction: the unscaled monocular depth where Pepper has a reading and the ratio "
        f"z_mono / z_Pepper lies within {cfg.get('fusion_v1', {}).get('ratio_tol', '')} of its median.</li>"
        "<li>Planarity RMSE: best of 60000 random 3-point planes over all board points, refined by least squares; "
        "RMSE to the true plane: the board's analytic front face; density: valid share of the board pixels.</li>"
        "</ul>",
    ]
    if input_rows:
        parts += ["<h2>Beyond the paper: other depth sensors as input</h2>",
                  "<p>The same monocular capture fused with each depth sensor (registered onto the same grid).</p>",
                  _inputs_html(list(input_rows)), img("inputs", "fusion with other depth sensors")]
    if sweep_rows:
        parts += ["<h2>Beyond the paper: sweep of r, d and Tp</h2>",
                  "<p>How each parameter trades FusionV2's planarity against its distance accuracy.</p>",
                  img("sweep", "parameter sweep"), _sweep_html(list(sweep_rows))]
    parts += [f"<details><summary>run information</summary><pre>{html.escape(json.dumps(cfg, indent=1, default=str))}"
              "</pre></details>", "</body></html>"]
    path = out / "report.html"
    tmp = out / ".report.html.tmp"
    tmp.write_text("\n".join(parts), encoding="utf-8")
    tmp.replace(path)
    return path
