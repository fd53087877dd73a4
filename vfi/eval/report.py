"""`vfi report`: markdown report and PNG plots of results files. It only
reads its inputs (through :mod:`vfi.eval.results`, which never writes them)."""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass

import numpy as np
import tyro

from vfi.eval.results import read_records
from vfi.eval.stats import paired_comparisons
from vfi.eval.trial import summarize, summary_table


def write_report(files: list[str], out: str) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = []
    paths = results_paths(files)
    outputs = {os.path.realpath(os.path.join(out, n)) for n in ("summary.png", "report.md")}
    clash = [p for p in paths if os.path.realpath(p) in outputs]
    if clash:
        raise ValueError(f"--out {out!r} would overwrite the input {clash[0]!r}")
    for p in paths:
        recs += read_records(p, required=("config", "episode", "success"))
    if not recs:
        raise ValueError("no result records in " + ", ".join(files))
    os.makedirs(out, exist_ok=True)
    summary = summarize(recs)
    keys = list(summary)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    rates = [summary[k]["rate"] * 100 for k in keys]
    err = np.array([[summary[k]["rate"] - summary[k]["ci95"][0], summary[k]["ci95"][1] - summary[k]["rate"]]
                    for k in keys]).T * 100
    ax[0].bar(range(len(keys)), rates, yerr=err, capsize=4, color="tab:blue")
    ax[0].set_xticks(range(len(keys)), keys, rotation=30, ha="right")
    ax[0].set_ylabel("success (%) with 95% Wilson CI")
    for k in keys:
        pol, sock = k.split("/")
        ti = [r["t_insert_s"] for r in recs if r["config"]["policy"] == pol and r["config"]["socket"] == sock]
        ax[1].hist(ti, bins=20, alpha=0.5, label=k)
    ax[1].set_xlabel("t_insert (s)")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    png = os.path.join(out, "summary.png")
    fig.savefig(png, dpi=110)
    plt.close(fig)
    md = os.path.join(out, "report.md")
    pairs = paired_comparisons(recs)
    lines = ["", "## Paired comparisons (same episodes; exact McNemar)", "",
             "| socket | perturb | A | B | paired episodes | only A seated | only B seated | p |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {q['socket']} | {' '.join(q['perturb']) or '-'} | {q['a']} | {q['b']} | {q['n']} | {q['a_only']} | "
              f"{q['b_only']} | {q['p']} |" for q in pairs]
    with open(md, "w") as f:
        f.write("# vfi results\n\n" + summary_table(summary) + "\n" + ("\n".join(lines) if pairs else "")
                + "\n\n![summary](summary.png)\n")
    return dict(markdown=md, plot=png, summary=summary, paired=pairs)


def results_paths(items: list[str]) -> list[str]:
    """Result files named directly, or every ``*.jsonl`` under a directory."""
    paths = []
    for p in items:
        if os.path.isdir(p):
            found = sorted(glob.glob(os.path.join(p, "**", "*.jsonl"), recursive=True))
            if not found:
                raise ValueError(f"results directory {p!r} holds no .jsonl file")
            paths += found
        elif os.path.exists(p):
            paths.append(p)
        else:
            raise ValueError(f"results file {p!r} does not exist")
    return paths


@dataclass
class Report:
    """Markdown report and PNG plots of one or more results files."""

    files: tyro.conf.Positional[list[str]]
    """Results files (JSON lines), or directories of them."""
    out: str = "out/report"
    """Output directory."""
    seed: int = 0
    """Unused (every subcommand takes --seed)."""


def run_report(a: Report) -> dict:
    return dict(command="report", **write_report(a.files, a.out))
