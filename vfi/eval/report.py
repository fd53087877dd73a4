"""Markdown report and PNG plots of results files."""

from __future__ import annotations

import os

import numpy as np

from vfi.eval.trial import read_results, summarize, summary_table


def write_report(files: list[str], out: str) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = []
    for p in files:
        if not os.path.exists(p):
            raise ValueError(f"results file {p!r} does not exist")
        recs += read_results(p)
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
    with open(md, "w") as f:
        f.write("# vfi results\n\n" + summary_table(summary) + "\n\n![summary](summary.png)\n")
    return dict(markdown=md, plot=png, summary=summary)
