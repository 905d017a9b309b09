"""Two finished studies side by side: which findings of the thesis study changed status, with the evidence under
each, and which result values moved. Two Pepper studies compare too (their result, input and sweep values; the
Pepper study has no findings table).

Typical uses: the truth-mask ROI against the thesis' own segmentation (``--roi segment``), a sensitivity run
with ``--param`` against the default study, or the same study before and after a code change.

``simsensors compare BASE OTHER --out DIR`` writes into ``DIR``:

- ``comparison.html``: the two runs' configurations (what differs is marked), the status counts, every finding
  with its status and evidence in both runs, and the values that moved most;
- ``comparison_findings.csv``: one row per finding (``id, claim, criterion, status_base, status_other,
  changed, evidence_base, evidence_other``);
- ``comparison_values.csv``: every value that moved, then those in one run only (empty ``base`` or
  ``other``); see :func:`compare_studies` for the rule.

Each file is written to a temporary name first and renamed, so an interrupted run leaves no half file.
"""
from __future__ import annotations

import csv
import html
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from .common import atomic_write_text

__all__ = ["KEY", "PEPPER_KEY", "StudyComparison", "compare_studies", "study_kind", "write_comparison"]

#: Columns that identify one result value across two thesis studies (a configuration and its metric).
KEY = ("experiment", "sensor", "preset", "artefact", "material", "sphere_set", "pocket", "pipeline", "distance_mm",
       "angle_deg", "metric")
#: The same for two Pepper studies: ``table`` names the file (``results``, ``inputs``, ``sweep``).
PEPPER_KEY = ("table", "method", "depth_sensor", "parameter", "parameter_value", "distance_m", "metric")
#: The Pepper study's value files.
PEPPER_TABLES = ("results", "inputs", "sweep")
#: Metrics that are run times, not results: never compared.
TIMING = frozenset({"pipeline_time"})
#: Run-configuration entries shown side by side (from each study's ``run.json``).
CONFIG_KEYS = ("roi", "quick", "repeats", "seed", "sensor_params", "presets", "experiments", "pipelines")
#: Finding statuses (:mod:`simsensors.studies.thesis.findings`), in the order the counts are given.
STATUS_ORDER = ("reproduced", "partly reproduced", "not reproduced", "not available")
_CSS_CLASS = {"reproduced": "reproduced", "partly reproduced": "partly", "not reproduced": "not"}


@dataclass
class StudyComparison:
    """What :func:`compare_studies` found. ``findings`` holds every finding of either study (dicts with the
    columns of ``comparison_findings.csv``); ``values`` the values present in both that moved, as dicts with
    the :data:`KEY` columns plus ``base``, ``other``, ``change``, ``rel_change`` (change over the base; None
    for a base of 0) and ``score`` (``|change| / max(|base|, abs_tol)``, the ranking, largest first);
    ``appeared`` the values present in one study only (``base`` or ``other`` None)."""

    base: Path
    other: Path
    base_run: dict
    other_run: dict
    findings: list = field(default_factory=list)
    values: list = field(default_factory=list)
    appeared: list = field(default_factory=list)
    n_values: int = 0
    rel: float = 0.05
    abs_tol: float = 0.1
    kind: str = "thesis"
    key: tuple = KEY

    @property
    def changed(self) -> list:
        return [f for f in self.findings if f["changed"]]

    def counts(self, which: str) -> dict:
        """Status counts of ``which`` ("base" or "other")."""
        out = {s: 0 for s in STATUS_ORDER}  # unknown statuses are counted under their own name
        for f in self.findings:
            s = f[f"status_{which}"]
            if s:
                out[s] = out.get(s, 0) + 1
        return out

    def config_rows(self) -> list:
        """(key, base value, other value, differs) for the run configuration."""
        cb, co = self.base_run.get("config", {}), self.other_run.get("config", {})
        rows = []
        for k in CONFIG_KEYS:
            if k in cb or k in co:
                a, b = cb.get(k), co.get(k)
                rows.append((k, a, b, a != b))
        a, b = self.base_run.get("sensors"), self.other_run.get("sensors")
        rows.append(("sensors", a, b, sorted(a or []) != sorted(b or [])))
        for k in ("n_units", "elapsed_s", "finished"):
            rows.append((k, self.base_run.get(k), self.other_run.get(k), False))
        return rows


def _read_csv(d: Path, name: str) -> list:
    p = d / name
    if not d.is_dir():
        raise ValueError(f"{d} is not a directory (expected a finished thesis study's --out directory)")
    if not p.is_file():
        raise ValueError(f"{p} not found: is {d} a finished thesis study? (rerun it, or rewrite its report with "
                         f"`simsensors study thesis --report-only --out {d}`)")
    with open(p, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return rows


def _checked(d: Path, rows: list, name: str, columns) -> list:
    if rows:
        missing = [c for c in columns if c not in rows[0]]
        if missing:
            raise ValueError(f"{d / name} has no column(s) {', '.join(missing)}: not a thesis study's {name}")
    return rows


def _read_run(d: Path) -> dict:
    p = d / "run.json" if (d / "run.json").is_file() else d / "study.json"   # thesis, Pepper
    if not p.is_file():
        return {}
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _num(v):
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(x) else x


def _key_order(i: str):
    head = "".join(ch for ch in i if ch.isdigit())
    return (int(head) if head else 0, i)


def _index(rows, metrics, key=KEY):
    """Mean value per ``key`` (several rows under one key, e.g. repeats, compare by their mean)."""
    acc = {}
    for r in rows:
        m = r.get("metric", "")
        if m in TIMING or (metrics and m not in metrics):
            continue
        acc.setdefault(tuple(r.get(k, "") for k in key), []).append(_num(r.get("value")))
    out = {}
    for k, vs in acc.items():
        good = [v for v in vs if v is not None]
        out[k] = sum(good) / len(good) if good else None
    return out


def study_kind(d) -> str:
    """``"thesis"`` or ``"pepper"``: which study wrote the directory ``d`` (by the files each writes: the thesis
    study ``run.json`` and ``findings.csv``, the Pepper study ``study.json``). Raises ValueError otherwise."""
    d = Path(d)
    if not d.is_dir():
        raise ValueError(f"{d} is not a directory (expected a finished study's --out directory)")
    if (d / "study.json").is_file() and (d / "results.csv").is_file():
        return "pepper"
    return "thesis"   # _read_csv names what is missing


def compare_studies(base, other, metrics=None, rel: float = 0.05, abs_tol: float = 0.1) -> StudyComparison:
    """Compare two study directories of the same kind (:func:`study_kind`).

    Parameters
    ----------
    base, other : path
        Finished study directories: two thesis studies (``simsensors study thesis --out DIR``; each needs
        ``findings.csv`` and ``results.csv``, ``run.json`` is optional), or two Pepper studies (``simsensors
        study pepper --out DIR``: ``study.json``, ``results.csv`` and, where written, ``inputs.csv`` and
        ``sweep.csv``).
    metrics : iterable of str, optional
        Compare only these metrics (default: every metric but the run times).
    rel, abs_tol : float
        A value counts as moved when ``|other - base| > abs_tol`` (in the value's unit, mm for the measures)
        AND ``|other - base| > rel * |base|``, or when it is present in one study only.

    Raises
    ------
    ValueError
        A directory or one of its files is missing, or a tolerance is negative.
    """
    base, other = Path(base), Path(other)
    if not (rel >= 0 and abs_tol >= 0):
        raise ValueError(f"tolerances must be >= 0 (rel={rel}, abs={abs_tol})")
    metrics = set(metrics) if metrics else None
    kind = study_kind(base)
    if study_kind(other) != kind:
        raise ValueError(f"{base} is a {kind} study and {other} a {study_kind(other)} study: nothing to compare")
    if kind == "thesis":
        fa, fb = ({r["id"]: r for r in _checked(d, _read_csv(d, "findings.csv"), "findings.csv", ("id", "status"))}
                  for d in (base, other))
        ra, rb = (_checked(d, _read_csv(d, "results.csv"), "results.csv", ("metric", "value")) for d in (base, other))
        key = KEY
    else:   # the Pepper study: no findings table; its three value files, each row tagged with its file
        fa = fb = {}
        ra, rb = ([{**r, "table": t} for t in PEPPER_TABLES if (d / f"{t}.csv").is_file()
                   for r in _checked(d, _read_csv(d, f"{t}.csv"), f"{t}.csv", ("metric", "value"))]
                  for d in (base, other))
        key = PEPPER_KEY
    cmp = StudyComparison(base=base, other=other, base_run=_read_run(base), other_run=_read_run(other),
                          rel=rel, abs_tol=abs_tol, kind=kind, key=key)
    for i in sorted(set(fa) | set(fb), key=_key_order):
        a, b = fa.get(i, {}), fb.get(i, {})
        cmp.findings.append({
            "id": i, "claim": a.get("claim") or b.get("claim", ""),
            "criterion": a.get("criterion") or b.get("criterion", ""),
            "status_base": a.get("status", ""), "status_other": b.get("status", ""),
            "changed": a.get("status", "") != b.get("status", ""),
            "evidence_base": a.get("evidence", ""), "evidence_other": b.get("evidence", ""),
        })
    if metrics:
        known = {r.get("metric", "") for r in ra} | {r.get("metric", "") for r in rb}
        unknown = sorted(metrics - known)
        if unknown:
            raise ValueError(f"metric(s) {', '.join(unknown)} appear in neither results.csv; known: "
                             f"{', '.join(sorted(m for m in known if m and m not in TIMING))}")
    va, vb = _index(ra, metrics, key), _index(rb, metrics, key)
    keys = [k for k in set(va) | set(vb) if va.get(k) is not None or vb.get(k) is not None]
    cmp.n_values = len(keys)
    for k in keys:
        a, b = va.get(k), vb.get(k)
        if a is None or b is None:
            cmp.appeared.append({**dict(zip(cmp.key, k)), "base": a, "other": b, "change": None, "rel_change": None,
                                 "score": None})
            continue
        change = b - a
        r = abs(change) / abs(a) if a else None
        if not (abs(change) > abs_tol and (r is None or r > rel)):
            continue
        # ranked by the change over max(|base|, abs_tol): a move away from zero counts by its size
        score = abs(change) / max(abs(a), abs_tol) if abs_tol > 0 or a else math.inf
        cmp.values.append({**dict(zip(cmp.key, k)), "base": a, "other": b, "change": change, "rel_change": r,
                           "score": score})
    cmp.values.sort(key=lambda v: (-v["score"], tuple(str(v[c]) for c in cmp.key)))
    cmp.appeared.sort(key=lambda v: tuple(str(v[c]) for c in cmp.key))
    return cmp


def _csv_text(header, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def _fmt(v) -> str:
    if v is None:
        return "missing"
    if isinstance(v, float):
        if math.isinf(v):
            return "new/gone"
        return f"{v:.4g}"
    return str(v)


def _e(x) -> str:
    return html.escape("" if x is None else str(x))


def _cfg(v) -> str:
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True) if v else "(none)"
    if isinstance(v, float):
        return f"{v:.0f}" if abs(v) >= 10 else f"{v:.3g}"
    return "" if v is None else str(v)


def _html(cmp: StudyComparison, labels, most: int) -> str:
    la, lb = labels
    ca, cb = cmp.counts("base"), cmp.counts("other")
    css = ("body{font-family:sans-serif;margin:1.5em;max-width:90em}table{border-collapse:collapse;margin:.5em 0}"
           "td,th{border:1px solid #bbb;padding:3px 6px;vertical-align:top;font-size:90%}th{background:#eee}"
           ".reproduced{background:#d8f0d8}.partly{background:#f6ecc8}.not{background:#f3d0d0}"
           "tr.changed td:first-child{font-weight:bold}.diff{background:#fff3b0}.small{font-size:80%}")
    out = [f"<!doctype html><html><head><meta charset='utf-8'><title>Study comparison: {_e(la)} vs {_e(lb)}"
           f"</title><style>{css}</style></head><body>",
           f"<h1>Thesis study: {_e(la)} against {_e(lb)}</h1>",
           f"<p>Base <code>{_e(cmp.base)}</code>, other <code>{_e(cmp.other)}</code>.</p>",
           "<h2>Runs</h2><table><tr><th>setting</th>"
           f"<th>{_e(la)}</th><th>{_e(lb)}</th></tr>"]
    for k, a, b, differs in cmp.config_rows():
        cls = " class='diff'" if differs else ""
        out.append(f"<tr{cls}><td>{_e(k)}</td><td>{_e(_cfg(a))}</td><td>{_e(_cfg(b))}</td></tr>")
    out.append("</table>")
    out.append("<h2>Findings of the thesis</h2><p>")
    for lab, c in ((la, ca), (lb, cb)):
        out.append(f"{_e(lab)}: " + ", ".join(f"{s} {c[s]}" for s in STATUS_ORDER if c.get(s) or s != STATUS_ORDER[-1])
                   + "<br>")
    out.append(f"{len(cmp.changed)} of {len(cmp.findings)} findings change status "
               f"({', '.join(_e(f['id']) for f in cmp.changed) or 'none'}).</p>")
    out.append(f"<table><tr><th>id</th><th>claim</th><th>{_e(la)}</th><th>{_e(lb)}</th>"
               f"<th>evidence, {_e(la)}</th><th>evidence, {_e(lb)}</th></tr>")
    for f in cmp.findings:
        tr = "<tr class='changed'>" if f["changed"] else "<tr>"
        sa, sb = f["status_base"] or "-", f["status_other"] or "-"
        out.append(f"{tr}<td>{_e(f['id'])}</td><td>{_e(f['claim'])}<div class='small'>{_e(f['criterion'])}</div>"
                   f"</td><td class='{_CSS_CLASS.get(sa, '')}'>{_e(sa)}</td>"
                   f"<td class='{_CSS_CLASS.get(sb, '')}'>{_e(sb)}</td>"
                   f"<td class='small'>{_e(f['evidence_base'])}</td><td class='small'>{_e(f['evidence_other'])}</td>"
                   "</tr>")
    out.append("</table>")
    by = {}
    # a thesis value is placed by its experiment and sensor, a Pepper value by its table and method
    where = ("experiment", "sensor") if cmp.kind != "pepper" else ("table", "method")
    for v in cmp.values + cmp.appeared:
        k = (str(v.get(where[0], "")), str(v.get(where[1], "")))
        by[k] = by.get(k, 0) + 1
    if by:
        out.append(f"<h2>Where values moved</h2><table><tr><th>{where[0]}</th><th>{where[1]}</th>"
                   "<th>moved values</th></tr>")
        for (ex, se), n in sorted(by.items(), key=lambda t: (-t[1], t[0])):
            out.append(f"<tr><td>{_e(ex)}</td><td>{_e(se)}</td><td>{n}</td></tr>")
        out.append("</table>")
    shown = cmp.values[:most]
    out.append(f"<h2>Values that moved</h2><p>{len(cmp.values)} of {cmp.n_values} compared values moved by more "
               f"than {cmp.abs_tol:g} (in their unit) and more than {100 * cmp.rel:g} % of the base value; the "
               f"{len(shown)} that moved most (change over max(|base|, {cmp.abs_tol:g})) are listed, all in "
               f"<code>comparison_values.csv</code>. {len(cmp.appeared)} values exist in one run only (listed "
               "below). Run times are not compared.</p>")

    def table(items, with_change=True):
        if not items:
            return
        cols = [c for c in cmp.key if any(v[c] not in ("", None) for v in items)]
        out.append("<table><tr>" + "".join(f"<th>{_e(c)}</th>" for c in cols)
                   + f"<th>{_e(la)}</th><th>{_e(lb)}</th>" + ("<th>change</th>" if with_change else "") + "</tr>")
        for v in items:
            out.append("<tr>" + "".join(f"<td>{_e(v[c])}</td>" for c in cols)
                       + f"<td>{_fmt(v['base'])}</td><td>{_fmt(v['other'])}</td>"
                       + (f"<td>{_fmt(v['change'])}</td>" if with_change else "") + "</tr>")
        out.append("</table>")

    table(shown)
    if cmp.appeared:
        out.append(f"<h2>Values in one run only</h2><p>{len(cmp.appeared)} values (a fit that failed in one run, a "
                   f"configuration only one run has); the first {min(most, len(cmp.appeared))} are listed.</p>")
        table(cmp.appeared[:most], with_change=False)
    out.append("</body></html>")
    return "\n".join(out)


def write_comparison(cmp: StudyComparison, out, labels=None, most: int = 200) -> Path:
    """Write ``comparison.html``, ``comparison_findings.csv`` and ``comparison_values.csv`` into ``out``
    (created if missing). ``labels`` names the two runs (default: their ROI where it differs, else the
    directory names). Returns the HTML path."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    if labels is None:
        ra = cmp.base_run.get("config", {}).get("roi")
        rb = cmp.other_run.get("config", {}).get("roi")
        if ra and rb and ra != rb:
            labels = (f"ROI {ra}", f"ROI {rb}")
        else:
            labels = (cmp.base.resolve().name or "base", cmp.other.resolve().name or "other")
            if labels[0] == labels[1]:
                labels = ("base", "other")
    labels = tuple(str(x) for x in labels)
    if len(labels) != 2:
        raise ValueError(f"labels must name two runs, got {labels!r}")
    fcols = ("id", "claim", "criterion", "status_base", "status_other", "changed", "evidence_base", "evidence_other")
    findings_csv = _csv_text(fcols, ([f[c] for c in fcols] for f in cmp.findings))
    vcols = (*cmp.key, "base", "other", "change", "rel_change", "score")
    values_csv = _csv_text(vcols, ([("" if v[c] is None else v[c]) for c in vcols]
                                   for v in cmp.values + cmp.appeared))
    page = _html(cmp, labels, most)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "comparison_findings.csv", findings_csv)
    atomic_write_text(out / "comparison_values.csv", values_csv)
    atomic_write_text(out / "comparison.html", page)
    return out / "comparison.html"
