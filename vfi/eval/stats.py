"""Statistics of success rates: the Wilson interval."""

from __future__ import annotations

import math


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value of ``b`` and ``c`` discordant pairs (a
    binomial test of b against b + c at 1/2)."""
    from scipy.stats import binomtest

    return 1.0 if b + c == 0 else float(binomtest(b, b + c, 0.5).pvalue)


def paired_comparisons(records: list[dict], series: list[str] | None = None) -> list[dict]:
    """For every pair of series run on the same episodes (socket,
    perturbations, episode seed), the discordant counts and McNemar's p:
    ``a_only`` episodes only the first seated, ``b_only`` only the second.
    ``series`` names each record's side, its policy by default; the report
    gives the policy with what tells its runs apart (``vfi.eval.trial.variants``),
    so that a run with other calibration, force limit or code is a side of
    its own and not merged into, or written over by, the other."""
    names = [r["config"]["policy"] for r in records] if series is None else series
    by: dict[tuple, dict[str, bool]] = {}
    for r, name in zip(records, names):
        c = r["config"]
        by.setdefault((c["socket"], tuple(c.get("perturb", [])), r["seed"] if "seed" in r else r["episode"]), {})[
            name] = bool(r["success"])
    groups: dict[tuple, dict[tuple[str, str], list[int]]] = {}
    for (sock, pert, _), res in by.items():
        pols = sorted(res)
        for i, a in enumerate(pols):
            for b in pols[i + 1:]:
                n = groups.setdefault((sock, pert), {}).setdefault((a, b), [0, 0, 0])
                n[0] += 1
                n[1] += res[a] and not res[b]
                n[2] += res[b] and not res[a]
    out = []
    for (sock, pert), pairs in sorted(groups.items()):
        for (a, b), (n, a_only, b_only) in sorted(pairs.items()):
            out.append(dict(socket=sock, perturb=list(pert), a=a, b=b, n=n, a_only=a_only, b_only=b_only,
                            p=float(f"{mcnemar_exact(a_only, b_only):.3g}")))
    return out
