"""`vfi report`: one self-contained HTML page (plots embedded) and a markdown
summary with its PNGs, from any set of results files or directories of them.
It only reads its inputs (through :mod:`vfi.results`, which never
writes them); its outputs are new files in ``--out``.

Every episode counts once (a file given twice, or a copy of one, adds
nothing), and a row holds one run: records whose configuration differs in
anything but the campaign seed (calibration, force limit, code version,
checkpoints) are rows of their own, labelled by what differs.

Contents: success with Wilson 95 % intervals per policy x socket x
condition; the exact McNemar test for every pair of policies on paired
episodes; success against magnitude for every swept cell setting (all
policies on one axis); distributions of T_detect, T_insert, T_total, attempts
and peak force; failure reasons; and the papers' own figures beside ours.
"""

from __future__ import annotations

import base64
import glob
import html
import io
import os
from dataclasses import dataclass

import numpy as np
import tyro

from vfi.errors import InputError
from vfi.eval.stats import paired_comparisons, wilson_interval
from vfi.eval.trial import row_labels, summarize, summary_table, variants
from vfi.results import read_records, unique_records

OUTPUTS = ("report.html", "report.md", "success.png", "distributions.png")
METRICS = (("t_detect_s", "T_detect (s)"), ("t_insert_s", "T_insert (s)"), ("t_total_s", "T_total (s)"),
           ("attempts", "attempts"), ("peak_force_n", "peak force (N)"))

PAPER_FIGURES = (
    ("Zhang et al., vision-only insertion success, RJ45", "94 %", "vision-only", "rj45", "rate"),
    ("Zhang et al., vision-only insertion success, HDMI", "77 %", "vision-only", "hdmi", "rate"),
    ("Zhang et al., Table I mean ε_ori, RJ45 (ours: these episodes' estimates, not the Table I grid)", "1.57°",
     "vision-only", "rj45", "eps_ori"),
    ("Zhang et al., Table I mean ε_ori, HDMI (ours: these episodes' estimates, not the Table I grid)", "1.60°",
     "vision-only", "hdmi", "eps_ori"),
    ("Two-camera paper, insertion in two steps (ours: vision-force seated within 2 corrections)", "70–90 %",
     "vision-force", "*", "two_steps"),
)
"""(figure, the paper's value, our policy, socket type ('*': each), what of ours)
for the papers' figures our records can stand beside. Zhang et al.: "Vision-based
Six-Dimensional Peg-in-Hole for Practical Connector Insertion"; the two-camera
paper: "An integrated vision-force system for peg-in-hole assembly operations"."""


REQUIRED = ("config", "config.policy", "config.socket", "episode", "success")
"""What every record a report reads must hold."""


def results_paths(items: list[str]) -> list[str]:
    """Result files named directly, or every ``*.jsonl`` under a directory;
    each file once, however often it is named."""
    paths = []
    for p in items:
        if os.path.isdir(p):
            found = sorted(glob.glob(os.path.join(p, "**", "*.jsonl"), recursive=True))
            if not found:
                raise InputError(f"results directory {p!r} holds no .jsonl file")
            paths += found
        elif os.path.exists(p):
            paths.append(p)
        else:
            raise InputError(f"results file {p!r} does not exist")
    once: dict[str, str] = {}
    for p in paths:
        once.setdefault(os.path.realpath(p), p)
    return list(once.values())


def _sweeps(recs: list[dict]) -> dict[str, list[int]]:
    """For each numeric cell setting that takes two or more values over
    conditions alike in everything else, the indices of the records of those
    conditions (one where it is not set counts at the cell's default value)."""
    from collections import Counter

    def rest(r, k):
        return tuple(sorted(p for p in r["config"].get("perturb", []) if p.split("=", 1)[0] != k))

    keys = {p.split("=", 1)[0] for r in recs for p in r["config"].get("perturb", [])}
    out = {}
    for k in sorted(keys):
        base = Counter(rest(r, k) for r in recs if any(p.startswith(k + "=") for p in r["config"]["perturb"])).most_common(1)
        sel = [i for i, r in enumerate(recs) if rest(r, k) == base[0][0]]
        vals = {recs[i]["config"]["cell"].get(k) for i in sel}
        if len(vals) >= 2 and all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            out[k] = sel
    return out


def _paper_rows(recs: list[dict], labels: list[str]) -> list[tuple[str, str, str]]:
    """(figure, the paper's value, ours) for every row of the default cell
    (``labels``: each record's row) that one of PAPER_FIGURES stands beside."""
    rows = []
    default = [(r, lab) for r, lab in zip(recs, labels) if not r["config"].get("perturb")]
    for what, paper, pol, sock, kind in PAPER_FIGURES:
        socks = sorted({r["config"]["socket"] for r, _ in default if r["config"]["policy"] == pol}) if sock == "*" else [sock]
        for s in socks:
            by: dict[str, list[dict]] = {}
            for r, lab in default:
                if r["config"]["policy"] == pol and r["config"]["socket"] == s:
                    by.setdefault(lab, []).append(r)
            for lab, rs in sorted(by.items()):
                if kind == "rate":
                    k = sum(r["success"] for r in rs)
                    ours = f"{lab}: {k}/{len(rs)} ({100 * k / len(rs):.0f} %)"
                elif kind == "eps_ori":
                    e = [r["eps_ori_deg"] for r in rs if r.get("eps_ori_deg") is not None]
                    if not e:
                        continue
                    ours = f"{lab}: {np.mean(e):.2f}° over {len(e)} episodes"
                else:
                    k = sum(bool(r["success"]) and r.get("attempts", 1) - 1 <= 2 for r in rs)
                    ours = f"{lab}: {k}/{len(rs)} ({100 * k / len(rs):.0f} %)"
                rows.append((what.replace("RJ45", s.upper()) if sock == "*" else what, paper, ours))
    return rows


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def _plots(recs: list[dict], summary: dict, labels: list[str], series: list[str]) -> dict[str, bytes]:
    """The PNGs: success per row, the distributions, one plot per sweep.
    ``labels``: each record's summary row; ``series``: its line in a sweep
    plot (its policy and what tells its run apart)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(summary)
    out = {}
    fig, ax = plt.subplots(figsize=(8, 0.6 + 0.32 * len(keys)))
    rate = np.array([summary[k]["rate"] for k in keys]) * 100
    lo = np.array([summary[k]["ci95"][0] for k in keys]) * 100
    hi = np.array([summary[k]["ci95"][1] for k in keys]) * 100
    y = np.arange(len(keys))[::-1]
    pols = sorted({k.split("/")[0] for k in keys})
    colour = {p: f"C{i % 10}" for i, p in enumerate(pols)}
    ax.barh(y, rate, xerr=[rate - lo, hi - rate], capsize=3, color=[colour[k.split("/")[0]] for k in keys], alpha=0.85)
    ax.set_yticks(y, keys, fontsize=8)
    ax.set_xlim(0, 100)
    ax.set_xlabel("success (%), 95 % Wilson interval")
    fig.tight_layout()
    out["success.png"] = _png(fig)
    plt.close(fig)

    by: dict[str, list[dict]] = {k: [] for k in keys}
    for r, lab in zip(recs, labels):
        by[lab].append(r)
    fig, axes = plt.subplots(1, len(METRICS), figsize=(3.2 * len(METRICS), 0.9 + 0.32 * len(keys)), sharey=True)
    for ax, (m, label) in zip(axes, METRICS):
        data = [[r[m] for r in by[k] if r.get(m) is not None] or [np.nan] for k in keys]
        ax.boxplot(data[::-1], orientation="horizontal", widths=0.6, flierprops=dict(markersize=3))
        ax.set_xlabel(label)
    axes[0].set_yticks(np.arange(1, len(keys) + 1), keys[::-1], fontsize=8)
    fig.tight_layout()
    out["distributions.png"] = _png(fig)
    plt.close(fig)

    for key, idx in _sweeps(recs).items():
        sel = [(recs[i], series[i]) for i in idx]
        socks = sorted({r["config"]["socket"] for r, _ in sel})
        fig, axes = plt.subplots(1, len(socks), figsize=(5 * len(socks), 3.6), squeeze=False)
        for ax, s in zip(axes[0], socks):
            for pol in sorted({name for r, name in sel if r["config"]["socket"] == s}):
                pts: dict[float, list[bool]] = {}
                for r, name in sel:
                    if r["config"]["socket"] == s and name == pol:
                        pts.setdefault(float(r["config"]["cell"][key]), []).append(bool(r["success"]))
                xs = sorted(pts)
                ks = [sum(pts[x]) for x in xs]
                ns = [len(pts[x]) for x in xs]
                ci = np.array([wilson_interval(k, n) for k, n in zip(ks, ns)]) * 100
                p = np.array(ks) / np.array(ns) * 100
                ax.errorbar(xs, p, yerr=[p - ci[:, 0], ci[:, 1] - p], marker="o", capsize=3, label=pol)
            ax.set_title(s)
            ax.set_xlabel(key)
            ax.set_ylabel("success (%)")
            ax.set_ylim(-3, 103)
            ax.legend(fontsize=8)
        fig.tight_layout()
        out[f"sweep_{key}.png"] = _png(fig)
        plt.close(fig)
    return out


def _failures(summary: dict) -> list[str]:
    lines = ["| policy/socket [condition] | failure reasons |", "|---|---|"]
    lines += [f"| {k} | {', '.join(f'{r}: {n}' for r, n in sorted(s['failures'].items())) or '-'} |"
              for k, s in summary.items()]
    return lines


def success_grid(recs: list[dict], series: list[str]) -> list[str]:
    """Success at a glance: per condition a table, a row per policy (its
    ``series``: the policy and what tells its runs apart) and a column per
    socket type, each cell seated / episodes with the 95 % Wilson interval."""
    cells: dict[str, dict[str, dict[str, list[int]]]] = {}
    sockets: list[str] = []
    for r, row in zip(recs, series):
        cond = " ".join(r["config"].get("perturb", [])) or "default"
        sock = r["config"]["socket"]
        if sock not in sockets:
            sockets.append(sock)
        k_n = cells.setdefault(cond, {}).setdefault(row, {}).setdefault(sock, [0, 0])
        k_n[0] += bool(r["success"])
        k_n[1] += 1
    lines: list[str] = []
    for cond in sorted(cells, key=lambda c: (c != "default", c)):
        if len(cells) > 1:
            lines += [f"**{cond}**", ""]
        lines += ["| policy | " + " | ".join(sockets) + " |", "|---" * (len(sockets) + 1) + "|"]
        for row in sorted(cells[cond]):
            out = []
            for sock in sockets:
                k, n = cells[cond][row].get(sock, (0, 0))
                if n:
                    lo, hi = wilson_interval(k, n)
                    out.append(f"{k} / {n} ({100 * lo:.1f}–{100 * hi:.1f} %)")
                else:
                    out.append("-")
            lines.append(f"| {row} | " + " | ".join(out) + " |")
        lines.append("")
    return lines


def _markdown(summary, grid, pairs, papers, sources, images, duplicates: int) -> str:
    counted = f"{sum(s['n'] for s in summary.values())} episodes"
    if duplicates:
        counted += f"; {duplicates} records of an episode already counted, from a file given twice or a copy, left out"
    lines = ["# vfi results", "", f"From {len(sources)} results files ({counted}).", "",
             "## Success: policy × socket type (seated / episodes, 95 % Wilson interval)", "", *grid,
             "## Paired comparisons (same episodes; exact McNemar)", ""]
    if pairs:
        lines += ["| socket | condition | A | B | paired episodes | only A seated | only B seated | p |",
                  "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {q['socket']} | {' '.join(q['perturb']) or 'default'} | {q['a']} | {q['b']} | {q['n']} | "
                  f"{q['a_only']} | {q['b_only']} | {q['p']} |" for q in pairs]
    else:
        lines.append("No two policies ran on the same episodes.")
    lines += ["", "## Success per policy, socket type and condition", "", summary_table(summary), "",
              "![success](success.png)"]
    sweeps = [n for n in images if n.startswith("sweep_")]
    if sweeps:
        lines += ["", "## Success against magnitude", ""] + [f"![{n}]({n})" for n in sweeps]
    lines += ["", "## Distributions", "", "![distributions](distributions.png)", "", "## Failure reasons", ""]
    lines += _failures(summary)
    lines += ["", "## The papers' figures beside ours", ""]
    if papers:
        lines += ["| figure | paper | ours |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in papers]
    else:
        lines.append("None of these records has a counterpart in the papers.")
    lines += ["", "## Sources", ""] + [f"- `{s}`" for s in sources]
    return "\n".join(lines) + "\n"


_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:13px}th,td{border:1px solid #ccc;padding:4px 8px;text-align:left}
th{background:#f0f0f0}tr:nth-child(even){background:#fafafa}img{max-width:100%}code{font-size:12px}h1{margin-bottom:.2em}"""


def _html(md: str, images: dict[str, bytes]) -> str:
    """The markdown summary as HTML, its images embedded: tables, headings,
    images, lists and paragraphs are all it uses."""
    body, table = [], []

    def flush():
        if table:
            head, rows = table[0], table[2:]
            cells = [c.strip() for c in head.strip("|").split("|")]
            body.append("<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells) + "</tr>")
            for r in rows:
                body.append("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in r.strip("|").split("|")) + "</tr>")
            body.append("</table>")
            table.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("!["):
            name = line[line.index("(") + 1:-1]
            b64 = base64.b64encode(images[name]).decode()
            body.append(f'<p><img alt="{html.escape(name)}" src="data:image/png;base64,{b64}"></p>')
        elif line.startswith("#"):
            n = len(line) - len(line.lstrip("#"))
            body.append(f"<h{n}>{html.escape(line[n:].strip())}</h{n}>")
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:].strip('`'))}</li>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    flush()
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>vfi results</title>"
            f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def write_report(files: list[str], out: str) -> dict:
    """Read ``files`` (results files or directories of them; every record
    must hold REQUIRED, or an InputError names the file and line), count each
    episode of a run once, and write OUTPUTS and the sweep plots to ``out``.
    Returns the paths written, the summary, the paired comparisons and how
    many duplicate records were left out."""
    paths = results_paths(files)
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError(f"--out {out!r} is a file; give a directory")
    inputs = {os.path.realpath(p) for p in paths}
    clash = [n for n in OUTPUTS if os.path.realpath(os.path.join(out, n)) in inputs]
    if clash:
        raise InputError(f"--out {out!r} would overwrite the input {os.path.join(out, clash[0])!r}")
    recs = []
    for p in paths:
        recs += read_records(p, required=REQUIRED)
    if not recs:
        raise InputError("no result records in " + ", ".join(files))
    recs, duplicates = unique_records(recs)
    summary = summarize(recs)
    labels = row_labels(recs)
    series = [f"{r['config']['policy']} {v}".rstrip() for r, v in zip(recs, variants(recs))]
    pairs = paired_comparisons(recs, series)
    images = _plots(recs, summary, labels, series)
    if any(os.path.realpath(os.path.join(out, n)) in inputs for n in images):
        raise InputError(f"--out {out!r} would overwrite an input")
    md = _markdown(summary, success_grid(recs, series), pairs, _paper_rows(recs, labels), paths, images, duplicates)
    os.makedirs(out, exist_ok=True)
    for name, data in images.items():
        with open(os.path.join(out, name), "wb") as f:
            f.write(data)
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(md)
    page = os.path.join(out, "report.html")
    with open(page, "w") as f:
        f.write(_html(md, images))
    return dict(html=page, markdown=os.path.join(out, "report.md"), plots=sorted(images), summary=summary, paired=pairs,
                duplicates=duplicates)


@dataclass
class Report:
    """An HTML page and a markdown summary of one or more results files."""

    files: tyro.conf.Positional[list[str]]
    """Results files (JSON lines), or directories of them."""
    out: str = "out/report"
    """Output directory."""
    seed: int = 0
    """Unused (every subcommand takes --seed)."""


def run_report(a: Report) -> dict:
    return dict(command="report", **write_report(a.files, a.out))
