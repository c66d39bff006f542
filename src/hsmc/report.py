"""One self-contained HTML report of a ``run``, ``reproduce``, ``sweep`` or ``compare`` folder.

``write_report(folder)`` looks at what the folder holds (:func:`detect_kind`) and writes
``folder/report.html`` (or ``out``): the config when the folder records one, the metric
tables, the paper's claims with their margins (``claims.json``), every PNG of the folder
and, for a sweep, its summary table and default plots (:func:`hsmc.study.sweep_plots.plot_sweep`).
Figures are embedded as base64 PNG, the style sheet is inline and there is no script and
no link, so the file opens offline, can be mailed, and shows the same everywhere.  All
text from the folder is escaped; the file is written atomically.

:func:`cli_report` is the body of ``hsmc report``.  It sits above ``study`` and ``paper``
(a reproduction's report shows the bundled configs of its runs), below the CLI.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from ._io import atomic_open

__all__ = ["detect_kind", "build_report", "write_report", "cli_report", "REPORT_NAME"]

REPORT_NAME = "report.html"
MAX_FOLDER_FIGURES = 60        # PNGs of the folder embedded (a sweep that kept many trajectories)
MAX_TABLE_ROWS = 200           # rows of a long table (switch log, failed runs)
MAX_TEXT = 200_000             # characters of a config / record file shown
DPI = 110

#: the headline metrics, in table order, with a one-line meaning (hsmc.study.metrics)
METRICS = {
    "rms_error": "RMS tracking error, whole run, all joints [rad]",
    "peak_error": "max |e| after the transient [rad]",
    "iae": "integral of |e|, all joints [rad·s]",
    "control_effort": "mean τᵀτ [(N·m)²]",
    "chattering": "total variation of τ per second [N·m/s]",
    "peak_torque": "max |τ| [N·m]",
    "switches": "changes of the candidate in the loop",
    "resets": "estimator resets",
    "final_candidate": "candidate in the loop at the end (0 = none)",
}
WINDOW_METRICS = ("rms_error", "iae", "peak_error")

CSS = """
:root { --fg:#1d2330; --muted:#5b6474; --line:#d9dde5; --bg:#ffffff; --panel:#f5f7fa; --ok:#1a7f37;
        --bad:#c62828; --accent:#2457a6; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: var(--fg); background: var(--bg); }
main { max-width: 1120px; margin: 0 auto; padding: 28px 32px 60px; }
header { border-bottom: 3px solid var(--accent); margin-bottom: 18px; padding-bottom: 10px; }
h1 { font-size: 26px; margin: 0 0 4px; }
h2 { font-size: 20px; margin: 34px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--line); }
h3 { font-size: 16px; margin: 22px 0 8px; }
.meta { color: var(--muted); font-size: 13px; }
.meta code { font-size: 12px; }
nav { margin: 10px 0 0; font-size: 14px; }
nav a { color: var(--accent); text-decoration: none; margin-right: 14px; }
.cards { display: flex; flex-wrap: wrap; gap: 10px; margin: 14px 0; }
.card { background: var(--panel); border: 1px solid var(--line); border-radius: 6px; padding: 8px 14px;
        min-width: 120px; }
.card b { display: block; font-size: 20px; }
.card span { color: var(--muted); font-size: 12px; }
.card.bad b { color: var(--bad); } .card.good b { color: var(--ok); }
table { border-collapse: collapse; margin: 8px 0 14px; font-size: 13.5px; max-width: 100%; }
caption { text-align: left; font-weight: 600; padding: 4px 0; color: var(--muted); }
th, td { border: 1px solid var(--line); padding: 4px 9px; vertical-align: top; }
th { background: var(--panel); text-align: left; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr:nth-child(even) td { background: #fafbfc; }
.scroll { overflow-x: auto; }
.yes { color: var(--ok); font-weight: 700; white-space: nowrap; }
.no { color: var(--bad); font-weight: 700; white-space: nowrap; }
.note { color: var(--muted); font-size: 13px; margin: 4px 0 10px; }
.warn { background: #fff4e5; border-left: 4px solid #f0a020; padding: 6px 12px; margin: 10px 0; }
figure { margin: 16px 0 26px; }
.grid { display: grid; grid-template-columns: repeat(auto-fit, minmax(460px, 1fr)); gap: 0 18px; }
.grid figure { margin: 8px 0 18px; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--line); border-radius: 4px; display: block; }
figcaption { color: var(--muted); font-size: 13px; margin-top: 4px; }
pre { background: var(--panel); border: 1px solid var(--line); border-radius: 4px; padding: 10px 12px;
      overflow-x: auto; font-size: 12.5px; line-height: 1.4; max-height: 520px; }
details { margin: 8px 0; } summary { cursor: pointer; color: var(--accent); }
footer { margin-top: 40px; color: var(--muted); font-size: 12px; border-top: 1px solid var(--line);
         padding-top: 8px; }
"""


# ----------------------------------------------------------------------------- folder kinds

def detect_kind(folder) -> str:
    """"compare", "run", "reproduce" or "sweep" by the files of ``folder``; ValueError if none fits."""
    folder = Path(folder)
    if not folder.exists():
        raise ValueError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder (give a run, reproduce or sweep output folder)")
    if (folder / "compare.json").is_file():
        return "compare"
    if (folder / "results.parquet").is_file() or (folder / "sweep.jsonl").is_file():
        return "sweep"
    if (folder / "claims.json").is_file():
        return "reproduce"
    metrics = folder / "metrics.json"
    if metrics.is_file():
        data = _read_json(metrics)
        if isinstance(data, dict) and "rms_error" in data:
            return "run"
        if isinstance(data, dict) and data and all(isinstance(v, dict) and v and
                                                   all(isinstance(m, dict) and "rms_error" in m for m in v.values())
                                                   for v in data.values()):
            return "reproduce"
        raise ValueError(f"{metrics}: neither a run's metrics nor a reproduction's")
    if (folder / "trajectory.csv").is_file():
        return "run"
    found = ", ".join(sorted(p.name for p in folder.iterdir())[:12]) or "nothing"
    raise ValueError(f"{folder}: not a run, reproduce or sweep folder (expected metrics.json, claims.json, "
                     f"results.parquet or sweep.jsonl; found {found})")


def _read_json(path: Path):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read it ({exc.__class__.__name__}: {exc})") from None


def _read_text(path: Path) -> str:
    raw = path.read_bytes()[:MAX_TEXT + 1]
    text = raw.decode("utf-8", errors="replace")
    if len(raw) > MAX_TEXT:
        text = text[:MAX_TEXT] + f"\n… (cut: {path.stat().st_size} bytes in all)"
    return text


# ----------------------------------------------------------------------------- HTML pieces

def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool) or isinstance(v, np.bool_):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "NaN"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


class _Cell:
    """A table cell: raw HTML (already escaped) with a class."""

    def __init__(self, markup: str, cls: str = ""):
        self.markup, self.cls = markup, cls


def _td(v) -> str:
    if isinstance(v, _Cell):
        return f'<td class="{v.cls}">{v.markup}</td>' if v.cls else f"<td>{v.markup}</td>"
    numeric = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
    return f'<td class="num">{_e(_fmt(v))}</td>' if numeric else f"<td>{_e(_fmt(v))}</td>"


def _table(headers, rows, caption: str | None = None, kind: str = "") -> str:
    rows = list(rows)
    out = [f'<div class="scroll"><table data-table="{_e(kind)}">']
    if caption:
        out.append(f"<caption>{_e(caption)}</caption>")
    # a long key (control_effort, windows.after_2s.rms_error) may wrap after _ and .
    out.append("<thead><tr>" + "".join(f"<th>{_e(h).replace('_', '_<wbr>').replace('.', '.<wbr>')}</th>"
                                       for h in headers) + "</tr></thead><tbody>")
    shown = rows[:MAX_TABLE_ROWS]
    for r in shown:
        out.append("<tr>" + "".join(_td(v) for v in r) + "</tr>")
    out.append("</tbody></table></div>")
    if len(rows) > len(shown):
        out.append(f'<p class="note">{len(shown)} of {len(rows)} rows shown.</p>')
    return "".join(out)


def _png_figure(png: bytes, caption: str, source: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (f'<figure data-source="{_e(source)}"><img src="data:image/png;base64,{data}" alt="{_e(caption)}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _is_png(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == b"\x89PNG\r\n\x1a\n"
    except OSError:
        return False


def _folder_pngs(folder: Path) -> list[Path]:
    """The PNGs of the folder and its subfolders (not hidden ones, not temporary files)."""
    pngs = [p for p in sorted(folder.rglob("*.png"))
            if not any(part.startswith(".") for part in p.relative_to(folder).parts) and p.is_file()]
    return [p for p in pngs if _is_png(p)]


def _embed_pngs(folder: Path, pngs: list[Path], notes: list) -> str:
    out = []
    for p in pngs[:MAX_FOLDER_FIGURES]:
        rel = p.relative_to(folder).as_posix()
        out.append(_png_figure(p.read_bytes(), rel, rel))
    if len(pngs) > MAX_FOLDER_FIGURES:
        notes.append(f"{len(pngs)} PNG files in the folder; the first {MAX_FOLDER_FIGURES} are shown")
    return "".join(out)


def _config_section(folder: Path, skip=()) -> str:
    """The TOML files of the folder and its other JSON records (not those in ``skip``): a
    list of flat records as a table, anything else as text."""
    parts = []
    for p in sorted(folder.glob("*.toml")):
        parts.append(f"<h3>{_e(p.name)}</h3><pre data-config=\"{_e(p.name)}\">{_e(_read_text(p))}</pre>")
    for p in sorted(folder.glob("*.json")):
        if p.name in skip:
            continue
        parts.append(_json_record(p))
    return "".join(parts)


def _json_record(p: Path) -> str:
    try:
        data = json.loads(p.read_text(encoding="utf-8")) if p.stat().st_size <= MAX_TEXT else None
    except (OSError, UnicodeDecodeError, ValueError):
        data = None
    if isinstance(data, list) and data and all(isinstance(r, dict) for r in data) and all(
            not isinstance(v, (dict, list)) for r in data for v in r.values()):
        keys = list(dict.fromkeys(k for r in data for k in r))
        return f"<h3>{_e(p.name)}</h3>" + _table(keys, [[r.get(k) for k in keys] for r in data],
                                                 kind=f"file:{p.name}")
    return f"<details><summary>{_e(p.name)}</summary><pre>{_e(_read_text(p))}</pre></details>"


def _claims_table(claims: list, kind: str = "claims") -> tuple[str, int, int, int]:
    """The claims table, how many tested claims hold, how many there are, and how many of
    the paper's statements our runs bear out.  Reads claims.json as ``reproduce`` writes it
    (paper_claim, paper_claim_holds, tested_claim, value, relation, threshold, holds,
    margin, credits) and the older {claim, value, relation, threshold, holds}."""
    rows, held, borne = [], 0, 0
    for c in claims:
        if not isinstance(c, dict):
            continue
        value, thr, rel = c.get("value"), c.get("threshold"), str(c.get("relation", ""))
        holds = bool(c.get("holds"))
        held += holds
        tested = c.get("tested_claim", c.get("claim", ""))
        margin = c["margin"] if "margin" in c else _margin(value, thr, rel)
        row = [c.get("figure", ""), tested, value, _Cell(_e(f"{rel} {_fmt(thr)}")),
               _Cell(_e(_margin_text(margin, value, thr, rel)), "num"),
               _Cell("✓ yes" if holds else "✗ NO", "yes" if holds else "no")]
        if "paper_claim" in c:
            paper_holds = bool(c.get("paper_claim_holds", holds))
            borne += paper_holds
            stated = ("yes" if paper_holds else "NO") + ("*" if c.get("paper_claim_quantified_by_us") else "")
            row = row[:1] + [c.get("paper_claim", ""), _Cell(_e(stated), "yes" if paper_holds else "no")] + row[1:]
            row.append(c.get("credits", ""))
        else:
            borne += holds
            row = row[:1] + ["", _Cell("")] + row[1:] + [""]
        rows.append(row)
    headers = ["figure", "the paper says", "borne out", "tested claim", "value", "needs", "margin", "holds",
               "credits (the mechanism the claim rests on)"]
    return _table(headers, rows, kind=kind), held, len(rows), borne


def _margin(value, threshold, relation: str):
    """How far a claim clears its threshold as a factor (> 1: holds), as claims.json's
    ``margin``: value / threshold for >=, threshold / value for < and <=; None for ==."""
    try:
        v, t = float(value), float(threshold)
    except (TypeError, ValueError):
        return None
    if relation == "==" or not (math.isfinite(v) and math.isfinite(t)):
        return None
    if relation in (">=", ">"):
        return v / t if t else math.inf
    if relation in ("<", "<="):
        return t / v if v else math.inf
    return None


def _margin_text(margin, value, threshold, relation: str) -> str:
    if isinstance(margin, (int, float)) and not isinstance(margin, bool):
        return "∞" if math.isinf(margin) else f"×{margin:.3g}"
    if relation == "==":
        try:
            d = abs(float(value) - float(threshold))
        except (TypeError, ValueError):
            return ""
        return "exact" if d == 0 else f"off by {d:.4g}"
    return "" if margin is None else str(margin)


def _windows_rows(name_cols: list, windows: dict) -> list:
    rows = []
    for wname, w in (windows or {}).items():
        if not isinstance(w, dict):
            continue
        rows.append(name_cols + [wname, _Cell(_e(f"[{_fmt(w.get('start'))}, {_fmt(w.get('stop'))})"))]
                    + [w.get(k) for k in WINDOW_METRICS])
    return rows


def _version() -> str:
    try:
        from importlib.metadata import version
        return version("hsmc")
    except Exception:  # noqa: BLE001
        return "?"


def _assemble(title: str, kind: str, folder: Path, sections: list[tuple[str, str, str]], notes: list) -> str:
    nav = "".join(f'<a href="#{_e(sid)}">{_e(heading)}</a>' for sid, heading, _ in sections)
    warn = "".join(f'<p class="warn">{_e(n)}</p>' for n in notes)
    body = "".join(f'<section id="{_e(sid)}"><h2>{_e(heading)}</h2>{content}</section>'
                   for sid, heading, content in sections)
    stamp = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            # no scripts, no remote anything: the page is one file that opens offline
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; "
            "style-src 'unsafe-inline'\">"
            f"<title>{_e(title)}</title><style>{CSS}</style></head><body><main>"
            f"<header><h1>{_e(title)}</h1><div class=\"meta\">hsmc {_e(kind)} report · folder "
            f"<code>{_e(folder.resolve())}</code></div><nav>{nav}</nav></header>{warn}{body}"
            f"<footer>Written by hsmc {_e(_version())} on {_e(stamp)}. Self-contained: figures are embedded, "
            "nothing is loaded from elsewhere.</footer></main></body></html>\n")


# ----------------------------------------------------------------------------- run

def _run_report(folder: Path) -> tuple[str, list, list]:
    notes: list = []
    sections = []
    m = _read_json(folder / "metrics.json") if (folder / "metrics.json").is_file() else None
    name = (m or {}).get("scenario") or folder.name
    if m is not None:
        if m.get("diverged"):
            notes.append(f"The run diverged (status {m.get('status')}); the outputs are partial.")
        cards = _cards([("status", m.get("status"), "bad" if m.get("diverged") else "good"),
                        ("RMS error [rad]", m.get("rms_error"), ""), ("IAE [rad·s]", m.get("iae"), ""),
                        ("resets", m.get("resets"), ""), ("final candidate", m.get("final_candidate_label",
                                                                                       m.get("final_candidate")), ""),
                        ("path", m.get("path"), "")])
        rows = [[k, m.get(k), METRICS[k]] for k in METRICS if k in m]
        rows += [[k, m.get(k), ""] for k in ("duration", "transient", "path", "status") if k in m]
        content = cards + _table(["metric", "value", "meaning"], rows, kind="metrics")
        per = [k for k in m if k.endswith("_per_joint") and isinstance(m[k], list)]
        n = max((len(m[k]) for k in per), default=0)
        if n:
            content += _table(["joint"] + [k.removesuffix("_per_joint") for k in per],
                              [[j + 1] + [m[k][j] if j < len(m[k]) else None for k in per] for j in range(n)],
                              caption="per joint", kind="per_joint")
        if isinstance(m.get("final_theta_hat"), list) and m["final_theta_hat"]:
            content += _table(["parameter", "final estimate θ̂"],
                              [[f"θ{k + 1}", v] for k, v in enumerate(m["final_theta_hat"])],
                              caption="estimate at the end", kind="theta_hat")
        sections.append(("metrics", "Metrics", content))
        wrows = _windows_rows([], m.get("windows"))
        if wrows:
            sections.append(("windows", "Windows", _table(["window", "[start, stop) s"] + list(WINDOW_METRICS),
                                                            wrows, kind="windows")))
        log = m.get("switch_log")
        if isinstance(log, list) and log:
            keys = list(dict.fromkeys(k for r in log if isinstance(r, dict) for k in r))
            sections.append(("switches", "Resets (the switch log)", _table(keys, [[r.get(k) for k in keys] for r in log
                                                                     if isinstance(r, dict)], kind="switch_log")))
    else:
        notes.append("No metrics.json in this folder.")
    figs = _embed_pngs(folder, _folder_pngs(folder), notes)
    sections.insert(1 if sections else 0,
                    ("figures", "Figures", figs or '<p class="note">No figures in this folder.</p>'))
    if m is not None and isinstance(m.get("baseline"), dict):
        sections.append(("baseline", "Against the baseline", _baseline_table(m["baseline"])))
    prov = _provenance_section(folder)
    config = _config_section(folder, skip={"metrics.json", "provenance.json"})
    sections.insert(0, ("config", "Config", (config + prov) or '<p class="note">This folder records no config '
                                                               "(hsmc run writes config.toml and provenance.json "
                                                               "beside trajectory.csv and metrics.json).</p>"))
    files = _files_table(folder)
    sections.append(("files", "Files", files))
    return f"Run: {name}", sections, notes


def _baseline_table(b: dict) -> str:
    rows = [[r.get("window"), r.get("hybrid"), r.get("baseline"), r.get("ratio")] for r in b.get("windows", [])
            if isinstance(r, dict)]
    worse = b.get("worse_in") or []
    note = (f'<p class="note">The hybrid controller ends worse than its baseline in {_e(", ".join(worse))}.</p>'
            if worse else "")
    return _table(["window", "hybrid RMS [rad]", "baseline RMS [rad]", "baseline / hybrid"], rows,
                  caption=f"adaptive SMC with the same gains ({_e(b.get('folder', 'baseline/'))})",
                  kind="baseline") + note


def _provenance_section(folder: Path) -> str:
    """provenance.json of ``hsmc run``: the versions, the command, the files the config names
    with their sha256, and whether each file still has that content."""
    p = folder / "provenance.json"
    if not p.is_file():
        return ""
    try:
        prov = _read_json(p)
    except ValueError:
        return _json_record(p)
    if not isinstance(prov, dict):
        return _json_record(p)
    out = ["<h3>provenance.json</h3>"]
    versions = prov.get("versions") if isinstance(prov.get("versions"), dict) else {}
    out.append(_table(["package", "version"], [[k, str(v)] for k, v in versions.items()], kind="versions"))
    files = [f for f in prov.get("files") or [] if isinstance(f, dict)]
    src = prov.get("source_config")
    if isinstance(src, dict):
        files = [{"role": "source config", **src}] + files
    rows = []
    for f in files:
        path = Path(str(f.get("path", "")))
        now = None
        if path.is_file():
            from .study.provenance import file_sha256
            try:
                now = "unchanged" if file_sha256(path) == f.get("sha256") else "CHANGED since the run"
            except OSError:
                now = "unreadable"
        rows.append([f.get("role"), str(path), str(f.get("sha256", ""))[:16], now or "missing"])
    if rows:
        out.append(_table(["file", "path", "sha256 (first 16)", "now"], rows, kind="files_hashed"))
    if prov.get("command"):
        out.append(f'<p class="note">command: <code>{_e(" ".join(map(str, prov["command"])))}</code></p>')
    if prov.get("set"):
        out.append(f'<p class="note">--set: <code>{_e(", ".join(map(str, prov["set"])))}</code></p>')
    return "".join(out)


def _cards(items) -> str:
    out = ['<div class="cards">']
    for label, value, cls in items:
        if value is None:
            continue
        out.append(f'<div class="card {cls}"><b>{_e(_fmt(value))}</b><span>{_e(label)}</span></div>')
    return "".join(out) + "</div>"


def _files_table(folder: Path) -> str:
    rows = []
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if p.is_file() and not any(s.startswith(".") for s in rel.parts) and p.name != REPORT_NAME:
            rows.append([rel.as_posix(), _Cell(_e(_size(p.stat().st_size)), "num")])
    return _table(["file", "size"], rows, kind="files")


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return str(n)


# ----------------------------------------------------------------------------- reproduce

def _reproduce_report(folder: Path) -> tuple[str, list, list]:
    notes: list = []
    sections = []
    metrics = _read_json(folder / "metrics.json") if (folder / "metrics.json").is_file() else {}
    claims = _read_json(folder / "claims.json") if (folder / "claims.json").is_file() else []
    if not isinstance(metrics, dict):
        metrics, _ = {}, notes.append("metrics.json is not a {figure: {run: metrics}} mapping")
    if not isinstance(claims, list):
        claims, _ = [], notes.append("claims.json is not a list of claims")
    table, held, total, borne = _claims_table(claims)
    figures = [f for f in metrics if not str(f).endswith("_variants")]
    if total:
        head = _cards([("tested claims hold", f"{held} of {total}", "good" if held == total else "bad"),
                       ("paper's statements borne out", f"{borne} of {total}", "good" if borne == total else "bad"),
                       ("figures", len(figures), ""),
                       ("runs", sum(len(v) for v in metrics.values() if isinstance(v, dict)), "")])
        sections.append(("claims", "The paper's claims",
                         head + table + '<p class="note">margin: how far the tested value clears its threshold, '
                                        "as a factor (value / threshold for ≥, threshold / value for &lt; and ≤; "
                                        "above 1: the claim holds)"
                                        + ("; * the paper states it in words: the tested claim is our reading "
                                           "of it" if any(isinstance(c, dict) and c.get("paper_claim_quantified_by_us")
                                                          for c in claims) else "") + ".</p>"))
        if held < total:
            notes.append(f"{total - held} of {total} tested claims do not hold.")
    else:
        notes.append("No claims.json in this folder (or it holds no claims).")
    pngs = _folder_pngs(folder)
    used: set = set()
    for figure in figures:
        runs = metrics[figure]
        if not isinstance(runs, dict):
            continue
        variants = metrics.get(f"{figure}_variants")
        variants = variants if isinstance(variants, dict) else {}
        parts = []
        rows = []
        wrows = []
        for label, group in (("", runs), (" (variant)", variants)):
            for run, m in group.items():
                if not isinstance(m, dict):
                    continue
                rows.append([f"{run}{label}", _Cell(_e(m.get("status", "")), "no" if m.get("diverged") else "")]
                            + [m.get(k) for k in METRICS] + [m.get("path")])
                wrows += _windows_rows([f"{run}{label}"], m.get("windows"))
        parts.append(_table(["run", "status"] + list(METRICS) + ["path"], rows,
                            caption="metrics" + (" (variants: the baselines and mechanism-off runs behind the "
                                                 "claims)" if variants else ""), kind=f"metrics:{figure}"))
        if wrows:
            parts.append(_table(["run", "window", "[start, stop) s"] + list(WINDOW_METRICS), wrows,
                                caption="windows", kind=f"windows:{figure}"))
        fig_claims = [c for c in claims if isinstance(c, dict) and c.get("figure") == figure]
        if fig_claims and len(figures) > 1:
            parts.append("<h3>claims</h3>" + _claims_table(fig_claims, kind=f"claims:{figure}")[0])
        mine = [p for p in pngs if p.parent == folder and (p.stem == figure or p.stem.startswith(figure + "_"))]
        mine += [p for p in pngs if p.parent == folder / figure]
        used.update(mine)
        parts.append(_embed_pngs(folder, mine, notes))
        parts.append(_bundled_configs(figure, runs, variants))
        sections.append((f"fig-{figure}", f"{figure}", "".join(parts)))
    robust, robust_files = _robustness_section(folder, pngs, notes)
    if robust:
        used.update(p for p in pngs if p.name in robust_files)
        sections.append(("robustness", "Robustness: the settings grid and sensor noise", robust))
    rest = [p for p in pngs if p not in used]
    if rest:
        sections.append(("other-figures", "Other figures", _embed_pngs(folder, rest, notes)))
    config = _config_section(folder, skip={"metrics.json", "claims.json"} | robust_files)
    if config:
        sections.append(("records", "Other records", config))
    sections.append(("files", "Files", _files_table(folder)))
    return "Reproduction of the paper's Section IV", sections, notes


def _robustness_section(folder: Path, pngs: list, notes: list) -> tuple[str, set]:
    """``reproduce --sensitivity`` (sensitivity_<config>.json) and ``--noise`` (noise.json):
    their claims as tables and their figures; returns (html, names of the files shown)."""
    parts, shown = [], set()
    for p in sorted(folder.glob("sensitivity_*.json")):
        grid = _read_json(p)
        if not isinstance(grid, dict) or not isinstance(grid.get("claims"), list):
            notes.append(f"{p.name} is not a sensitivity grid")
            continue
        n = grid.get("summary", {}).get("points")
        rows = [[c.get("claim"), _Cell(_e(f"{c.get('hold')} of {n}"), "" if c.get("hold") == n else "no"),
                 c.get("worst_margin"), ", ".join(f"{k} {v:g}" for k, v in (c.get("worst_at") or {}).items())]
                for c in grid["claims"] if isinstance(c, dict)]
        parts.append(_table(["claim", "holds at", "worst margin", "worst at"], rows,
                            caption=f"Fig. 3 claims over the settings grid: {grid.get('config')}",
                            kind=f"sensitivity:{grid.get('config')}"))
        stem = p.stem
        mine = [q for q in pngs if q.parent == folder and q.stem.startswith(stem + "_")]
        parts.append(_embed_pngs(folder, mine, notes))
        shown |= {p.name} | {q.name for q in mine}
    p = folder / "noise.json"
    if p.is_file():
        study = _read_json(p)
        if isinstance(study, dict) and isinstance(study.get("claims"), list):
            rows = [[c.get("figure"), f"{c.get('sigma_q')}, {c.get('sigma_dq')}", c.get("claim"), c.get("value"),
                     _Cell("yes" if c.get("holds") else "NO", "" if c.get("holds") else "no")]
                    for c in study["claims"] if isinstance(c, dict)]
            parts.append(_table(["figure", "sigma q, dq", "claim", "value", "holds"], rows,
                                caption=f"sensor noise, {study.get('seeds')} seeds per level", kind="noise"))
            mine = [q for q in pngs if q.parent == folder and q.name == "noise.png"]
            parts.append(_embed_pngs(folder, mine, notes))
            shown |= {p.name} | {q.name for q in mine}
        else:
            notes.append("noise.json is not a noise study")
    return "".join(parts), shown


def _bundled_configs(figure: str, runs: dict, variants: dict) -> str:
    """The bundled scenario files of the runs (the reproduction runs them unchanged) and the
    overrides of the variants."""
    from .paper import experiments as ex
    out = []
    for run in runs:
        if figure in ex.FIGURES and run in ex.FIGURES[figure]:
            path = ex.config_path(figure, run)
            if path.is_file():
                out.append(f'<details><summary>config of {_e(figure)}/{_e(run)} (bundled '
                           f'{_e(path.name)})</summary><pre data-config="{_e(path.name)}">'
                           f"{_e(_read_text(path))}</pre></details>")
    known = getattr(ex, "VARIANTS", {})
    for name in variants:
        if (figure, name) in known:
            base, over = known[(figure, name)]
            text = f"{base}.toml" + ("".join(f"\n  {k} = {json.dumps(v)}" for k, v in over.items())
                                     if over else " unchanged")
            out.append(f"<details><summary>config of the variant {_e(figure)}/{_e(name)}</summary>"
                       f"<pre>{_e(text)}</pre></details>")
    return "".join(out)


# ----------------------------------------------------------------------------- sweep

def _summary_rows(data) -> list:
    ok = data.ok()
    rows = []
    for key in data.metric_keys:
        short = key[2:]
        if ("_per_joint" in short or short.endswith((".start", ".stop")) or short.startswith("final_")
                or short in ("diverged", "duration", "transient", "index")):
            continue
        v = data.columns[key][ok].astype(float)
        v = v[np.isfinite(v)]
        if not v.size:
            rows.append([short, 0] + [None] * 7)
            continue
        q05, q50, q95 = np.quantile(v, [0.05, 0.5, 0.95])
        rows.append([short, int(v.size), float(v.mean()), float(v.std()), float(v.min()), float(q05), float(q50),
                     float(q95), float(v.max())])
    return rows


def _sweep_report(folder: Path) -> tuple[str, list, list]:
    from .study.sweep_plots import default_plot_keys, load_sweep, plot_sweep

    notes: list = []
    data = load_sweep(folder)
    notes += [f"{data.source}: {n}" for n in data.notes]
    status = [str(s) for s in data.status]
    n_ok, n_div = status.count("ok"), status.count("diverged")
    n_err = len(status) - n_ok - n_div
    s = data.summary
    cards = _cards([("runs recorded", len(data), ""), ("ok", n_ok, "good"),
                    ("diverged", n_div, "bad" if n_div else ""), ("failed", n_err, "bad" if n_err else ""),
                    ("planned", s.get("runs") if isinstance(s.get("runs"), int) and s.get("runs") != len(data)
                     else None, "")])
    if n_ok == 0:
        notes.append("No run of this sweep finished: every run diverged or failed.")
    definition = []
    for key in ("config", "vary", "seed", "resumed"):
        if key in s:
            definition.append([key, _Cell(_e(", ".join(map(str, s[key])) if isinstance(s[key], list)
                                             else s[key]))])
    sections = [("overview", "Overview",
                 cards + (_table(["sweep", "value"], definition, kind="definition") if definition else "")
                 + f'<p class="note">read from {_e(data.source)}</p>')]
    # drawn values
    xrows = []
    for k in data.x_keys:
        col = data.columns[k]
        if col.dtype.kind == "f":
            fin = col[np.isfinite(col)]
            xrows.append([k[2:], float(fin.min()) if fin.size else None, float(np.median(fin)) if fin.size else None,
                          float(fin.max()) if fin.size else None, int(len(np.unique(fin)))])
        else:
            vals = sorted({str(v) for v in col.tolist()})
            xrows.append([k[2:], _Cell(_e(", ".join(vals[:8]) + (" …" if len(vals) > 8 else ""))), None, None,
                          len(vals)])
    summary = _table(["metric", "runs", "mean", "std", "min", "5 %", "median", "95 %", "max"], _summary_rows(data),
                     caption="over the runs that finished (status ok)", kind="summary")
    sections.append(("summary", "Summary", summary))
    if xrows:
        sections.append(("drawn", "Drawn values",
                         _table(["key", "min", "median", "max", "distinct"], xrows, kind="drawn")))
    # default plots
    plots = []
    x, y = default_plot_keys(data)
    metric = _default_metric(data)
    wanted = []
    if x and y and metric:
        wanted.append((x, y))
    if metric:
        varying = [k for k in data.x_keys if k in (x, y)] + [k for k in data.x_keys if k not in (x, y)]
        for k in varying[:4]:
            if k in (x, y) or len(set(data.columns[k].tolist())) > 1:
                wanted.append((k, None))
    heat, curves = [], []
    for px, py in wanted:
        try:
            fig = plot_sweep(data, px, py, metric)
        except ValueError as exc:
            plots.append(f'<p class="note">{_e(exc)}</p>')
            continue
        what = f"{metric} over {px[2:]}" + (f" × {py[2:]}" if py else "")
        (heat if py else curves).append(_png_figure(_fig_png(fig), what, "plot_sweep"))
    plots += heat + ([f'<div class="grid">{"".join(curves)}</div>'] if len(curves) > 1 else curves)
    if not wanted and metric:
        try:
            plots.append(_png_figure(_fig_png(_histogram(data, metric)), f"distribution of {metric}", "histogram"))
        except ValueError as exc:
            plots.append(f'<p class="note">{_e(exc)}</p>')
    if not x:
        plots.append(f'<p class="note">No drawn values to plot against ({_e(data._available("x"))}).</p>')
    sections.append(("plots", "Plots", "".join(plots)))
    # failed runs
    bad = [i for i, st in enumerate(status) if st != "ok"]
    if bad:
        err = data.columns.get("error")
        rows = [[data.columns["run_id"][i], _Cell(_e(status[i]), "no"),
                 "" if err is None or err[i] is None or (isinstance(err[i], float) and math.isnan(err[i]))
                 else err[i]] + [data.columns[k][i] for k in data.x_keys[:4]] for i in bad]
        sections.append(("failed", "Runs that did not finish",
                         _table(["run", "status", "error"] + [k[2:] for k in data.x_keys[:4]], rows, kind="failed")))
    pngs = _folder_pngs(folder)
    if pngs:
        sections.append(("figures", "Figures in the folder", _embed_pngs(folder, pngs, notes)))
    config = _config_section(folder, skip=set())
    if config:
        sections.append(("config", "Config and records", config))
    sections.append(("files", "Files", _files_table(folder)))
    return f"Sweep: {data.name} ({len(data)} runs)", sections, notes


def _default_metric(data):
    """The metric the report plots: the RMS error of the base config's first metrics window
    (the whole run's RMS is dominated by the t = 0 transient), else the whole run's."""
    windows = (data.summary or {}).get("windows")
    names = list(windows) if isinstance(windows, dict) else []
    if not names:
        names = [k[len("m.windows."):-len(".rms_error")] for k in data.columns
                 if k.startswith("m.windows.") and k.endswith(".rms_error")]
    for name in names:
        if f"m.windows.{name}.rms_error" in data.columns:
            return f"windows.{name}.rms_error"
    if "m.rms_error" in data.columns:
        return "rms_error"
    return data.metric_keys[0][2:] if data.metric_keys else None


def _histogram(data, metric: str):
    from matplotlib.figure import Figure
    key = data.resolve(metric, "m", "metric")
    v = data.columns[key][data.ok()].astype(float)
    v = v[np.isfinite(v)]
    if not v.size:
        raise ValueError(f"no run has a finite {metric}")
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    ax.hist(v, bins=int(np.clip(np.sqrt(v.size), 5, 40)), color="tab:blue", alpha=0.8)
    ax.set_xlabel(metric)
    ax.set_ylabel("runs")
    ax.grid(True, linewidth=0.4, alpha=0.4)
    fig.suptitle(f"{data.name}: {metric} over {v.size} runs", fontsize=11)
    return fig


# ----------------------------------------------------------------------------- compare

def _compare_report(folder: Path) -> tuple[str, list, list]:
    """``hsmc compare``'s folder: the gains table, the metrics table (ratios to the first
    config; mean ± 95 % CI with seeds), compare.png and compare_box.png, compare.md."""
    from .study.compare import gains_rows, metric_rows, reidentification_rows
    data = _read_json(folder / "compare.json")
    if isinstance(data, dict) and data.get("kind") == "compare_grid":
        return _compare_grid_report(folder, data)
    if not isinstance(data, dict) or not isinstance(data.get("configs"), list) or not data["configs"]:
        raise ValueError(f"{folder / 'compare.json'}: not a comparison (no configs)")
    notes = [f"warning: {w}" for w in data.get("warnings") or []]
    try:
        gh, gr = gains_rows(data)
        mh, mr = metric_rows(data)
        reid = reidentification_rows(data)
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{folder / 'compare.json'}: not a comparison this hsmc reads ({exc!r})") from None
    seeds = data.get("seeds")
    rows = [[c.get("name"), c.get("path"), _fmt(c.get("status"))] for c in data["configs"]]
    caption = (f"mean ± half-width of the 95 % confidence interval over {seeds} seeds (Student t); "
               if seeds else "") + "in parentheses the ratio to the first config's value"
    sections = [("configs", "Configs", _table(["config", "file", "status"], rows, kind="compare_configs")),
                ("gains", "Controllers and their gains", _table(gh, gr, caption="the gains each controller ran "
                                                                "with (applied, per joint after scaling)",
                                                                kind="compare_gains")),
                ("comparison", "Comparison", _table(mh, mr, caption=caption, kind="compare"))]
    if reid is not None:
        sections.append(("reidentification", "Re-identification", _table(
            *reid, caption="seconds after each parameter jump until the candidate in the loop stays within one "
                           "candidate spacing of the plant's parameters" + (" (seed 0)" if seeds else ""),
            kind="compare_reidentification")))
    pngs = [folder / n for n in ("compare.png", "compare_box.png") if _is_png(folder / n)]
    figs = "".join(_png_figure(p.read_bytes(), p.name, p.name) for p in pngs)
    sections.append(("figures", "Figures", figs or '<p class="note">No figures in this folder.</p>'))
    if (folder / "compare.md").is_file():
        sections.append(("markdown", "compare.md", f"<details><summary>compare.md</summary><pre>"
                                                   f"{_e(_read_text(folder / 'compare.md'))}</pre></details>"))
    sections.append(("files", "Files", _files_table(folder)))
    names = ", ".join(str(c.get("name")) for c in data["configs"])
    return f"Comparison: {data['name']} ({names})" if data.get("name") else f"Comparison: {names}", sections, notes


def _compare_grid_report(folder: Path, data: dict) -> tuple[str, list, list]:
    """A grid comparison's folder (scenarios x controllers x conditions x seeds): the controllers
    and conditions, the tuning statement and gains, per scenario and condition the table of
    mean ± 95 % CI and its box plots and traces, compare.md."""
    from .study.compare import (_arms_rows, auto_tune_parts, grid_figure_names, grid_gains_rows, grid_table,
                                tuning_lines)
    try:
        arms = _arms_rows(data)
        gh, gr = grid_gains_rows(data)
        tables = {(s, k["name"]): grid_table(data, s, k["name"]) for s in data["scenarios"]
                  for k in data["conditions"]}
        figs = grid_figure_names(data)
        tune = tuning_lines(data)
        auto = auto_tune_parts(data["auto_tune"], mark=("", " (chosen)")) if data.get("auto_tune") else None
    except (KeyError, TypeError, AttributeError, IndexError) as exc:
        raise ValueError(f"{folder / 'compare.json'}: not a comparison this hsmc reads ({exc!r})") from None
    runs = (f"{len(data['scenarios'])} scenario(s) × {len(data['controllers'])} controllers × "
            f"{len(data['conditions'])} conditions × {data['seeds']} seeds = {data['runs']} runs ({data['file']})")
    sections = [("grid", "Runs", f"<p>{_e(runs)}</p>" + _table(["", "name", "description", "set"], arms,
                                                                 kind="compare_grid_arms")),
                ("gains", "Tuning and gains", "".join(f"<p>{_e(x)}</p>" for x in tune)
                 + _table(gh, gr, caption="the gains each controller ran with (applied, per joint after scaling)",
                          kind="compare_gains"))]
    if auto is not None:
        sections.append(("auto-tune", "Auto-tune on a training scenario", f"<p>{_e(auto[0])}</p>" + "".join(
            f"<p>{_e(line)}</p>" + _table(header, rows, kind="compare_auto_tune") for line, header, rows in auto[1])))
    for (s, k), (header, rows) in tables.items():
        body = _table(header, rows, kind="compare", caption=f"mean ± half-width of the 95 % confidence interval "
                      f"over {data['seeds']} seeds (Student t); in parentheses the ratio to "
                      f"{data['controllers'][0]['name']}'s mean")
        body += "".join(_png_figure((folder / n).read_bytes(), n, n) for n in figs[s, k] if _is_png(folder / n))
        sections.append((f"cell-{s}-{k}", f"{s}, {k}", body))
    if (folder / "compare.md").is_file():
        sections.append(("markdown", "compare.md", f"<details><summary>compare.md</summary><pre>"
                                                   f"{_e(_read_text(folder / 'compare.md'))}</pre></details>"))
    sections.append(("files", "Files", _files_table(folder)))
    return f"Comparison: {data.get('name')} ({runs.split(' (')[0]})", sections, []


# ----------------------------------------------------------------------------- entry points

def build_report(folder) -> str:
    """The report of ``folder`` as one HTML document (a str)."""
    folder = Path(folder)
    kind = detect_kind(folder)
    title, sections, notes = {"run": _run_report, "reproduce": _reproduce_report, "sweep": _sweep_report,
                              "compare": _compare_report}[kind](folder)
    return _assemble(title, kind, folder, sections, notes)


def write_report(folder, out=None) -> Path:
    """Write the report of ``folder`` (a run, reproduce, sweep or compare output folder) to ``out``
    (default ``folder/report.html``) atomically; returns the path written.  ValueError for
    a folder that is none of these; OSError if ``out`` cannot be written."""
    folder = Path(folder)
    text = build_report(folder)
    out = Path(out) if out is not None else folder / REPORT_NAME
    if out.is_dir():
        out = out / REPORT_NAME
    with atomic_open(out, "wb") as fh:
        fh.write(text.encode("utf-8"))
    return out


def _error(message: str) -> None:
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def cli_report(folder, out=None) -> int:
    """``hsmc report FOLDER [--out FILE]``: writes the report and prints its path.

    Returns the exit code: 0 written; 2 bad input (no such folder, not a run / reproduce /
    sweep folder, unreadable records, ``out`` not writable), with a one-line
    ``error: ...`` on stderr and never a traceback."""
    try:
        folder = Path(folder)
        if out is not None:
            out = Path(out)
            target = out / REPORT_NAME if out.is_dir() else out
            if target.suffix.lower() not in (".html", ".htm"):
                _error(f"--out: {target}: the report is HTML; give a file name ending in .html")
                return 2
            if not target.parent.is_dir():
                _error(f"--out: cannot write {target} ({target.parent} is not a folder)")
                return 2
        path = write_report(folder, out)
    except ValueError as exc:
        _error(str(exc))
        return 2
    except OSError as exc:
        _error(f"cannot write the report: {exc.strerror or exc}"
               + (f" ({exc.filename})" if getattr(exc, "filename", None) else ""))
        return 2
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    except Exception as exc:  # noqa: BLE001 - a CLI never shows a traceback
        _error(f"report failed: {exc.__class__.__name__}: {exc}")
        return 2
    print(f"wrote {path}", flush=True)
    return 0
