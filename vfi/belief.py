"""One belief about the socket, carried through the stages of an episode.

The state is the offset ``g = (dx, dy, yaw)`` (m, m, rad) that, added to the
tool target in the *estimated* socket frame (the wrist camera's pose, Zhang
et al.), puts the held plug on the true opening: the socket's error and the
grasp's error together, the one quantity every stage measures. The belief is
a probability grid over ``g`` (pure numpy): a grid, not a Gaussian, because
what a press tells is not Gaussian — a press that stalled on the face says
"not within the capture range of where I pressed", a ring around the press —
and not particles, because a grid is deterministic (the same episode gives
the same record) and its box sums are exact.

Every stage adds a measurement with its noise model, measured on
development seeds (docs/belief.md):

- the prior, the wrist pose (:meth:`GridBelief.gaussian`);
- a look of the two-camera paper's fixed cameras, or a force network's
  correction: a Gaussian reading of some components of ``g``
  (:meth:`GridBelief.fuse_gaussian`), *gated*: a reading the belief finds
  implausible (its Mahalanobis distance to the belief's prediction beyond
  the gate's chi-square quantile) is rejected and moves nothing;
- a press that stalled on the face (:meth:`GridBelief.fuse_stall`: the
  truth is not inside the capture box around the press) or inside the
  opening (:meth:`GridBelief.fuse_inside`: the truth is within the
  clearance of the press).

What the policy does next reads the belief: :meth:`GridBelief.best_target`
is the offset whose capture box holds the most probability, and that mass is
the chance an insertion there is captured; the policy inserts when it is at
least 0.95 (the 95 % region inside the capture range) and probes otherwise
(Chhatpar and Branicky's particle filter over contact configurations, and
Petrovskaya and Khatib's Monte Carlo touch localisation, are the methods
this follows; the grid is their deterministic form for three dimensions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

GATE_P = 1e-3
"""A Gaussian reading is rejected when a reading at least as far from the
belief's prediction has less than this probability (chi-square tail)."""
GRID_N = (121, 121, 41)
"""Grid points along dx, dy, yaw: a step of a fifteenth of the prior's sigma
laterally, so a reading 5x sharper than the prior (a look) still spans
three steps."""
TAIL_SCALE = 3.0
"""How much broader than the prior's core its tail component is."""
EXTENT_SIGMAS = 4.0
"""Half-extent of the grid in prior sigmas: nothing outside it is believed,
and no correction goes past it ("never past what the prior allows")."""
STALL_EPS = 0.02
"""Likelihood, inside the capture box, of a press that stalled anyway (a
jam of friction at the chamfer's edge)."""
INSIDE_EPS = 1e-3
"""Likelihood, outside the clearance, of a press that went past the chamfer:
the body cannot pass the opening's edge further off than its clearance."""
EDGE_M = 1e-5
"""Width (m) of the soft edge of a box likelihood: a box edge is only known
to the encoder's and the chamfer's precision."""
YAW_EDGE = np.radians(0.2)
"""Width (rad) of the soft edge of a box likelihood in yaw: the yaw the
insertion's compliance takes up is known to a few tenths of a degree."""


@dataclass(frozen=True)
class Reading:
    """What one measurement did to the belief: the record's line for it."""

    kind: str
    """``prior``, ``look``, ``network``, ``stall``, ``inside``, ``insert_stall``."""
    accepted: bool
    reason: str | None
    """Why it was rejected (or added nothing), or None."""
    z: list[float] | None = None
    """The reading (mm, mm, deg for the components it measures)."""
    d2: float | None = None
    """Its squared Mahalanobis distance to the belief's prediction."""

    def to_record(self) -> dict:
        return dict(kind=self.kind, accepted=self.accepted, reason=self.reason, z=self.z,
                    d2=None if self.d2 is None else round(self.d2, 3))


def _box1d(a: np.ndarray, axis: int, k: int) -> np.ndarray:
    """Sums of ``a`` over windows [i - k, i + k] along ``axis`` (clipped at the ends)."""
    n = a.shape[axis]
    c = np.cumsum(a, axis=axis)
    c = np.concatenate([np.zeros_like(np.take(c, [0], axis=axis)), c], axis=axis)
    i = np.arange(n)
    hi = np.minimum(i + k + 1, n)
    lo = np.maximum(i - k, 0)
    return np.take(c, hi, axis=axis) - np.take(c, lo, axis=axis)


def _soft_inside(d: np.ndarray, half: float, edge: float = EDGE_M) -> np.ndarray:
    """Probability that a signed distance ``d`` lies within ``half`` of 0, with a soft edge."""
    return 1.0 / (1.0 + np.exp(np.clip((np.abs(d) - half) / edge, -50, 50)))


class GridBelief:
    """A normalised probability grid over the offset (dx, dy, yaw)."""

    def __init__(self, axes: tuple[np.ndarray, np.ndarray, np.ndarray], p: np.ndarray, prior_sigma=None):
        self.axes = tuple(np.asarray(a, float) for a in axes)
        self.prior_sigma = np.asarray(prior_sigma if prior_sigma is not None else
                                      [(a[-1] - a[0]) / (2 * EXTENT_SIGMAS) for a in self.axes], float)
        """The prior's sigmas: how far off a reading that is an outlier may be."""
        if p.shape != tuple(len(a) for a in self.axes):
            raise ValueError(f"belief grid {p.shape} does not match its axes {[len(a) for a in self.axes]}")
        s = p.sum()
        if not np.isfinite(s) or s <= 0:
            raise ValueError("a belief needs a positive, finite total probability")
        self.p = p / s

    @classmethod
    def gaussian(cls, sigma: tuple[float, float, float], mean=(0.0, 0.0, 0.0), n: tuple[int, int, int] = GRID_N,
                 extent: float = EXTENT_SIGMAS, tail: float = 0.0, floor: float = 0.0,
                 floor_half: tuple[float, float, float] | None = None) -> GridBelief:
        """The prior: independent per axis, each a Gaussian of ``sigma`` (m,
        m, rad) about ``mean`` with a share ``tail`` of its mass in a
        component ``TAIL_SCALE`` times broader (the few wrist poses that are
        far off: a prior that rules them out can never be corrected to
        them), on a grid of ``extent`` sigmas of the broadest component each
        way. A share ``floor`` of the mass spread evenly over the grid, which
        then reaches at least ``floor_half`` (m, m, rad) about ``mean``
        each way: errors beyond the measured ones that the cell may have (a
        knocked wrist camera, a plug off in the hand), so that a reading of
        one is weighed rather than ruled out."""
        sigma = np.asarray(sigma, float)
        if sigma.shape != (3,) or not np.all(sigma > 0):
            raise ValueError(f"prior sigma must be three positive numbers, not {sigma.tolist()}")
        if not 0.0 <= tail < 1.0:
            raise ValueError(f"prior tail share must lie in [0, 1), not {tail}")
        if not 0.0 <= floor < 1.0:
            raise ValueError(f"prior floor share must lie in [0, 1), not {floor}")
        wide = TAIL_SCALE if tail > 0 else 1.0
        half = extent * wide * sigma
        if floor > 0:
            fh = np.asarray(floor_half, float) if floor_half is not None else half
            if fh.shape != (3,) or not np.all(fh > 0):
                raise ValueError(f"prior floor half-widths must be three positive numbers, not {fh.tolist()}")
            half = np.maximum(half, fh)
        axes = tuple(m + np.linspace(-h, h, k) for m, h, k in zip(mean, half, n))
        b = cls(axes, np.ones(tuple(n)), sigma)

        def gauss(i, scale):
            s = scale * sigma[i]
            return np.exp(-0.5 * ((b._grid(i) - mean[i]) / s) ** 2) / s

        # Each axis its own tail: a far lateral error says nothing of the yaw's.
        p = 1.0
        for i in range(3):
            p = p * ((1.0 - tail) * gauss(i, 1.0) + (tail * gauss(i, TAIL_SCALE) if tail > 0 else 0.0))
        p = p / p.sum()
        b.p = (1.0 - floor) * p + floor / p.size if floor > 0 else p
        return b

    @classmethod
    def uniform(cls, half, n: tuple[int, int, int] = GRID_N) -> GridBelief:
        """A flat prior over the box of half-widths ``half`` (m, m, rad)
        about zero: what a trial that draws its starts uniformly knows."""
        half = np.asarray(half, float)
        if half.shape != (3,) or not np.all(half > 0):
            raise ValueError(f"a uniform prior needs three positive half-widths, not {half.tolist()}")
        axes = tuple(np.linspace(-h, h, k) for h, k in zip(half, n))
        return cls(axes, np.ones(tuple(n)), half / np.sqrt(3.0))

    def _grid(self, i: int) -> np.ndarray:
        shape = [1, 1, 1]
        shape[i] = -1
        return self.axes[i].reshape(shape)

    def mean(self) -> np.ndarray:
        return np.array([float((self.p * self._grid(i)).sum()) for i in range(3)])

    def cov(self) -> np.ndarray:
        m = self.mean()
        d = [self._grid(i) - m[i] for i in range(3)]
        return np.array([[float((self.p * d[i] * d[j]).sum()) for j in range(3)] for i in range(3)])

    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov()))

    def _update(self, lik: np.ndarray) -> bool:
        q = self.p * lik
        s = q.sum()
        if not np.isfinite(s) or s <= 1e-300:
            return False
        self.p = q / s
        return True

    def fuse_gaussian(self, kind: str, idx: tuple[int, ...], z, sigma, outlier: float = 0.0,
                      gate_p: float = GATE_P, gate: str = "moments") -> Reading:
        """Fuse a reading ``z`` of components ``idx`` of g with independent
        Gaussian noise ``sigma``, unless it is implausible. ``gate``
        ``moments``: its squared Mahalanobis distance to the belief's
        prediction (the belief's covariance of those components plus the
        noise's) beyond the chi-square quantile of ``gate_p``; ``mass``: the
        belief holds less than ``gate_p`` within that quantile's ellipse of
        the noise about ``z`` (for a belief that is a mixture, a prior with a
        floor, whose moments say little of where its mass lies). ``outlier`` is the measured share
        of readings that are wrong without being implausible (a look that
        saw no error where there was one): the reading's density is then
        ``(1 - outlier) N(z; g, sigma) + outlier N(z; g, sigma_prior)``, so
        that a later contact that contradicts it can still overrule it. A
        non-finite reading adds nothing."""
        z, sigma = np.asarray(z, float), np.asarray(sigma, float)
        if not np.all(np.isfinite(z)):
            return Reading(kind, False, "non_finite", None)
        shown = _shown(idx, z)
        idx = list(idx)
        S = self.cov()[np.ix_(idx, idx)] + np.diag(sigma ** 2)
        r = z - self.mean()[idx]
        d2 = float(r @ np.linalg.solve(S, r))
        q = chi2.ppf(1.0 - gate_p, len(idx))
        if gate == "moments":
            implausible = d2 > q
        elif gate == "mass":
            d2_cells = sum(((z[k] - self._grid(i)) / sigma[k]) ** 2 for k, i in enumerate(idx))
            implausible = float(self.p[np.broadcast_to(d2_cells, self.p.shape) <= q].sum()) < gate_p
        else:
            raise ValueError(f"gate must be 'moments' or 'mass', not {gate!r}")
        if implausible:
            return Reading(kind, False, "implausible", shown, d2)
        lik = _density(self, idx, z, sigma)
        if outlier > 0:
            lik = (1.0 - outlier) * lik + outlier * _density(self, idx, z, self.prior_sigma[idx])
        if not self._update(lik):
            return Reading(kind, False, "no_support", shown, d2)
        return Reading(kind, True, None, shown, d2)

    def _box_lik(self, at, half, inside: bool, eps: float) -> np.ndarray:
        ins = _soft_inside(self._grid(0) - at[0], half[0]) * _soft_inside(self._grid(1) - at[1], half[1])
        if len(half) > 2:
            ins = ins * _soft_inside(self._grid(2) - at[2], half[2], YAW_EDGE)
        return np.broadcast_to(eps + (1.0 - eps) * (ins if inside else 1.0 - ins), self.p.shape)

    def fuse_stall(self, at, capture, kind: str = "stall", eps: float = STALL_EPS) -> Reading:
        """A press or insertion at ``at`` (dx, dy, yaw) stalled short of the
        seat: the truth is not within the capture box (half-widths
        ``capture``: dx, dy, yaw) around it, but for ``eps``."""
        ok = self._update(self._box_lik(at, capture, False, eps))
        return Reading(kind, ok, None if ok else "no_support", _shown((0, 1, 2), np.asarray(at)))

    def fuse_inside(self, at, half_xy, eps: float = INSIDE_EPS) -> Reading:
        """A press at ``at`` went past the chamfer into the opening: the
        truth lies within ``half_xy`` of it, laterally."""
        ok = self._update(self._box_lik(at, half_xy, True, eps))
        return Reading("inside", ok, None if ok else "no_support", _shown((0, 1), np.asarray(at[:2])))

    def covers(self, g, mass: float = 0.95) -> bool:
        """Whether ``g`` lies in the belief's ``mass`` region (the smallest
        set of grid cells holding that probability): the coverage test of
        a calibrated belief."""
        i = tuple(int(np.clip(np.searchsorted(a, v), 0, len(a) - 1)) for a, v in zip(self.axes, g))
        i = tuple(j - 1 if j > 0 and abs(a[j - 1] - v) < abs(a[j] - v) else j for j, a, v in zip(i, self.axes, g))
        q = np.sort(self.p.ravel())[::-1]
        level = q[min(int(np.searchsorted(np.cumsum(q), mass)), len(q) - 1)]
        return bool(self.p[i] >= level)

    def fuse_side(self, axis: int, at: float, sign: float, p: float, kind: str) -> Reading:
        """The truth's component ``axis`` lies on the ``sign`` side of
        ``at`` with probability ``p`` (a jam's moment tells which way the
        plug is turned, not how far)."""
        edge = EDGE_M if axis < 2 else 1e-4
        side = 1.0 / (1.0 + np.exp(np.clip(-sign * (self._grid(axis) - at) / edge, -50, 50)))
        ok = self._update(np.broadcast_to((1.0 - p) + (2.0 * p - 1.0) * side, self.p.shape))
        return Reading(kind, ok, None if ok else "no_support", _shown((axis,), [at]))

    def _halfwidths(self, half) -> list[int]:
        return [int(round(h / (a[1] - a[0]))) for h, a in zip(half, self.axes)]

    def mass_at(self, at, half) -> float:
        """Probability that the truth lies in the box of half-widths ``half``
        (m, m, rad) around ``at``."""
        ins = [_soft_inside(self._grid(i) - at[i], half[i], EDGE_M if i < 2 else YAW_EDGE) for i in range(3)]
        return float((self.p * ins[0] * ins[1] * ins[2]).sum())

    def best_target(self, half) -> tuple[np.ndarray, float]:
        """The grid offset whose box of half-widths ``half`` (m, m, rad)
        holds the most probability, and that probability: where to insert
        and the chance the insertion's capture range holds the truth."""
        m = self.p
        for axis, k in enumerate(self._halfwidths(half)):
            m = _box1d(m, axis, k)
        # Of the boxes that hold the most (a plateau where the box is wider
        # than the belief), the one nearest the belief's mean.
        mu, sd = self.mean(), self.prior_sigma
        near = sum(((self._grid(a) - mu[a]) / sd[a]) ** 2 for a in range(3))
        i = np.unravel_index(int(np.argmin(np.where(m >= m.max() * (1 - 1e-6), near, np.inf))), m.shape)
        return np.array([self.axes[a][i[a]] for a in range(3)]), float(m[i])

    def summary(self, half) -> dict:
        """The belief for a record: mean and sigma (mm, mm, deg), the best
        target and its capture probability."""
        t, pm = self.best_target(half)
        return dict(mean=_shown((0, 1, 2), self.mean()), sigma=_shown((0, 1, 2), self.std()),
                    target=_shown((0, 1, 2), t), p_capture=round(pm, 4))


def _density(b: GridBelief, idx: list[int], z: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """N(z; g, diag(sigma^2)) of components ``idx`` over the grid, up to a
    constant shared by every sigma (so two of them mix by their weights)."""
    out = 1.0
    for i, zi, si in zip(idx, z, sigma):
        out = out * np.exp(-0.5 * ((b._grid(i) - zi) / si) ** 2) / si
    return out


def _shown(idx, v) -> list[float]:
    """Components in record units: mm laterally, degrees of yaw."""
    return [round(float(x) * (1e3 if i < 2 else 180.0 / np.pi), 4) for i, x in zip(idx, v)]
