"""Figures of the two-camera paper's tests (section 6) from the rig's records: accuracy as
the largest distance of samples from the least-squares line, repeatability
over the repeated acquisitions at one position, inclination error, and the
paper's Fig. 6 (pixels against millimetres) as a PNG. Pure functions of the
JSON records written by ``vfi eval approach``."""

from __future__ import annotations

import numpy as np


def _ok(records: list[dict]) -> list[dict]:
    return [r for r in records if r["failure"] is None and r["dx_px"]]


def _line_figures(E_true: np.ndarray, per_point: list[np.ndarray], pooled: np.ndarray, n_acq: int) -> dict:
    """One camera's linear fit of pixels (``pooled``, one per position) on the
    true 2-D offset (m): its factor and axis, the accuracy (max distance of
    a sample from the fit, in um) with all and with the first acquisition
    (``per_point[k]``: position k's acquisitions), the rms, and the
    repeatability (pooled std over single acquisitions, px)."""
    A = np.column_stack([E_true, np.ones(len(E_true))])
    coef, *_ = np.linalg.lstsq(A, pooled, rcond=None)
    factor = 1.0 / np.linalg.norm(coef[:2])
    res = pooled - A @ coef
    res_first = np.array([d[0] for d in per_point]) - A @ coef
    rep = np.sqrt(np.mean([np.var(d, ddof=1) for d in per_point if len(d) > 1])) if n_acq > 1 else None
    return dict(factor_um_per_px=round(factor * 1e6, 3), axis_deg=round(float(np.degrees(np.arctan2(coef[1], coef[0]))), 2),
                accuracy_um=round(float(np.abs(res).max() * factor * 1e6), 1),
                accuracy_single_um=round(float(np.abs(res_first).max() * factor * 1e6), 1),
                rms_um=round(float(np.sqrt(np.mean(res**2)) * factor * 1e6), 1),
                repeatability_px=None if rep is None else round(float(rep), 4))


def position_summary(records: list[dict]) -> dict:
    """Per camera: the linear fit of Delta X_i (all acquisitions, as the
    approach step pools them: ``dx_pooled_px``; older records, their mean) on
    the true 2-D offset (`_line_figures`); and the error of E (pooled).
    ``plug_only``: the same figures of the plug's reference line alone, as
    the two-camera paper measured them ("during tests the peg error has been considered
    only", section 4: the hole is still, and its own line is a second,
    separate measurement), where the records hold it (``plug_px``)."""
    ok = _ok(records)
    if len(ok) < 4:
        return dict(n=len(records), n_ok=len(ok), failures=[r["failure"] for r in records if r["failure"]][:5])
    E_true = np.array([r["true_E_mm"] for r in ok]) * 1e-3
    dx_all = [np.array(r["dx_px"]) for r in ok]
    dx_mean = np.array([r.get("dx_pooled_px", d.mean(axis=0)) for r, d in zip(ok, dx_all)])
    n_acq = int(min(len(d) for d in dx_all))
    out = dict(n=len(records), n_ok=len(ok), acquisitions=n_acq)
    for i in range(2):
        out[f"camera{i + 1}"] = _line_figures(E_true, [d[:, i] for d in dx_all], dx_mean[:, i], n_acq)
    if all(r.get("plug_px") for r in ok):
        plug = [np.array(r["plug_px"]) for r in ok]
        out["plug_only"] = {f"camera{i + 1}": _line_figures(E_true, [p[:, i] for p in plug],
                                                             np.array([p[:, i].mean() for p in plug]), n_acq)
                            for i in range(2)}
    E_est = np.array([r.get("E_pooled_mm", np.mean(r["E_mm"], axis=0)) for r in ok]) * 1e-3
    err = E_est - E_true
    out["E_error_um"] = dict(mean=[round(float(v), 1) for v in err.mean(axis=0) * 1e6],
                             max_abs=[round(float(v), 1) for v in np.abs(err).max(axis=0) * 1e6],
                             std=[round(float(v), 1) for v in err.std(axis=0) * 1e6])
    pair_ms = np.concatenate([r["pair_ms"] for r in ok])
    out["pair_ms_median"] = round(float(np.median(pair_ms)), 2)
    return out


def inclination_summary(records: list[dict]) -> dict:
    """Mean error (norm of estimated minus true tilt, mean of acquisitions)
    and repeatability (pooled std of the tilt over acquisitions), degrees;
    both from both views (the two-camera paper used one view: ~12 deg mean, 2-3 deg)."""
    ok = _ok(records)
    if not ok:
        return dict(n=len(records), n_ok=0)
    est = [np.array(r["incl_deg"]) for r in ok]
    true = np.array([r["true_incl_deg"] for r in ok])
    err = np.linalg.norm(np.array([e.mean(axis=0) for e in est]) - true, axis=1)
    err_single = np.linalg.norm(np.array([e[0] for e in est]) - true, axis=1)
    rep = np.sqrt(np.mean([np.var(e, axis=0, ddof=1).sum() for e in est if len(e) > 1])) if len(est[0]) > 1 else None
    return dict(n=len(records), n_ok=len(ok), true_tilt_deg=round(float(np.linalg.norm(true.mean(axis=0))), 2),
                mean_error_deg=round(float(err.mean()), 3), max_error_deg=round(float(err.max()), 3),
                mean_error_single_deg=round(float(err_single.mean()), 3),
                repeatability_deg=None if rep is None else round(float(rep), 3))


def plot_fig6(records: list[dict], path: str) -> str:
    """The two-camera paper Fig. 6: each camera's Delta X_i (px) against the true X_w and
    Y_w offsets (mm) of the samples, with the fitted line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = _ok(records)
    E = np.array([r["true_E_mm"] for r in ok])
    dx = np.array([np.mean(r["dx_px"], axis=0) for r in ok])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for i, ax in enumerate(axes):
        for j, (lab, mk) in enumerate((("X_w", "o"), ("Y_w", "x"))):
            ax.plot(dx[:, i], E[:, j], mk, ms=4, label=f"{lab} (mm)")
        k = np.argmax(np.abs(np.corrcoef(dx[:, i], E.T)[0, 1:]))
        c = np.polyfit(dx[:, i], E[:, k], 1)
        xs = np.linspace(dx[:, i].min(), dx[:, i].max(), 2)
        ax.plot(xs, np.polyval(c, xs), "k-", lw=1, label=f"fit: {c[0] * 1e3:.1f} um/px")
        ax.set_xlabel(f"camera {i + 1}: Delta X_{i + 1} (px)")
        ax.set_ylabel("plug offset (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"The two-camera paper Fig. 6 in the cell: {len(ok)} positions, +-2 mm work area")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
