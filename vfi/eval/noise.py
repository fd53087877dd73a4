"""The belief's noise models, measured from truth-scored campaign records
(``policies.noise``: what each reading's sigma and outlier share are).

Offsets are in the estimated socket frame, mm and deg. At a press made at
offset g the record's truth residual r is where the plug sat against the true
opening, so the truth's offset is g - r and a reading z of it errs by
z - (g - r):

- the wrist pose: ``wrist-force``'s first press is made at g = 0, so the
  prior's error is -r;
- an approach look: the plug hovers at the approach's target ``at`` at the
  last look, whose E the look reads as the offset z; the truth is at - r
  there (``approach_residual_mm``), so the look errs by z - at + r;
- a network correction c after the press at g: the reading is g + c, its
  error c + r.
"""

from __future__ import annotations

import json

import numpy as np

from vfi.results import read_records


def robust_sigma(e: np.ndarray) -> np.ndarray:
    """Per column: 1.4826 x the median absolute deviation, the core's sigma
    (the tails are the prior's tail share and a reading's outlier share)."""
    e = np.atleast_2d(e)
    return 1.4826 * np.median(np.abs(e - np.median(e, axis=0)), axis=0)


def outlier_share(e: np.ndarray, sigma: np.ndarray) -> float:
    """Share of rows with any component beyond three sigmas."""
    return float(np.mean(np.any(np.abs(np.atleast_2d(e)) > 3 * sigma, axis=1))) if len(e) else 0.0


def tail_share(e: np.ndarray, sigma: np.ndarray) -> list[float]:
    """Per column: share of rows beyond 2.5 sigmas (a Gaussian puts 1.2 % there)."""
    return [round(float(np.mean(np.abs(e[:, j]) > 2.5 * sigma[j])), 4) for j in range(e.shape[1])]


def errors(records: list[dict]) -> dict[str, list]:
    """Each reading's error (mm, mm, deg) in the records of one campaign cell."""
    out = dict(wrist=[], look=[], straight=[], face=[])
    for r in records:
        res = r.get("force_residuals") or []
        steps = r.get("force_steps") or []
        if r["config"]["policy"] == "wrist-force" and res:
            out["wrist"].append([-v for v in res[0]])
        looks = [x for x in (r.get("policy_record") or {}).get("readings", []) if x["kind"] == "look" and x.get("z")]
        if looks and r.get("approach_residual_mm") is not None:
            # z = at + (E's correction); the truth is at - r, so z errs by z - at + r.
            z, at = looks[0]["z"], looks[0]["at"]
            out["look"].append([zi - ai + ri for zi, ai, ri in zip(z, at, r["approach_residual_mm"])])
        for st, rr in zip(steps, res):
            c = st.get("correction")
            if c is None or any(v is None for v in c) or not np.all(np.isfinite(c)):
                continue
            e = [ci + ri for ci, ri in zip(c, rr)]
            if st.get("lateral_held"):
                e[0] = e[1] = np.nan
            out["straight" if st.get("probe") == "straight" else "face"].append(e)
    return out


def measure(paths: list[str]) -> dict:
    """Per socket type: sigma and outlier share of each reading, and counts."""
    by_type: dict[str, dict[str, list]] = {}
    for p in paths:
        recs = read_records(p)
        if not recs:
            continue
        acc = by_type.setdefault(recs[0]["config"]["socket"], dict(wrist=[], look=[], straight=[], face=[]))
        for k, v in errors(recs).items():
            acc[k].extend(v)
    table = {}
    for socket, acc in sorted(by_type.items()):
        row = {}
        for k, v in acc.items():
            e = np.array(v, float).reshape(-1, 3 if k != "look" else 2)
            if k != "look":
                e = np.array([x for x in e if np.all(np.isfinite(x[2:]))])
            if not len(e):
                row[k] = None
                continue
            sig = np.array([robust_sigma(e[np.isfinite(e[:, j]), j][:, None])[0] if np.isfinite(e[:, j]).any()
                            else np.nan for j in range(e.shape[1])])
            fin = np.where(np.isfinite(e), e, 0.0)
            row[k] = dict(n=len(e), sigma=[round(float(s), 4) if np.isfinite(s) else None for s in sig],
                          outlier=round(outlier_share(fin, np.where(np.isfinite(sig), sig, np.inf)), 4),
                          tail=tail_share(fin, np.where(np.isfinite(sig), sig, np.inf)))
        table[socket] = row
    return table


def main(paths: list[str], out: str | None = None) -> dict:
    """The table of :func:`measure` over results files or directories of them
    (as ``vfi report`` reads them), written to ``out`` too if given."""
    from vfi.eval.report import results_paths

    table = measure(results_paths(paths))
    if out:
        with open(out, "x") as f:
            json.dump(table, f, indent=1, allow_nan=False)
    return table
