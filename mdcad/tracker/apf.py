"""Annealed particle filtering (Deutscher et al., the paper's [15]) over one partition.

All weights are kept as log-weights. Each annealing layer diffuses the partition's DOF
(eq. 6 in the first layer, shrinking noise afterwards), scores the particles, picks the
annealing exponent beta by the survival-rate rule and resamples.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["survival_beta", "normalised_weights", "systematic_resample", "anneal", "anneal_batch",
           "NormalPool"]  # fmt: skip


class NormalPool:
    """Standard normal numbers drawn ahead from a generator of their own.

    :meth:`take` hands out the next numbers in order (drawing more at once when too few are
    left); :meth:`fill` draws ahead up to ``capacity`` numbers, at a moment when nothing waits
    (the tracker calls it after a pose is out, so a frame's diffusion noise is not drawn on
    the pose's path). The numbers handed out depend only on the generator's seed and on the
    sizes taken, never on when :meth:`fill` ran (a generator's draws concatenate, tested).
    """

    def __init__(self, rng: np.random.Generator, capacity: int = 200_000):
        self.rng = rng
        self.capacity = int(capacity)
        self._buf = np.empty(0)
        self._at = 0

    def _top_up(self, size: int) -> None:
        """Draw more numbers, after those not yet handed out, until ``size`` are held."""
        left = self._buf[self._at:]
        if len(left) < size:
            self._buf = np.concatenate([left, self.rng.standard_normal(size - len(left))])
            self._at = 0

    def fill(self) -> None:
        """Draw ahead up to ``capacity`` numbers."""
        self._top_up(self.capacity)

    def take(self, shape) -> np.ndarray:
        """The next ``prod(shape)`` numbers as an array of ``shape`` (read-only)."""
        n = int(np.prod(shape))
        if len(self._buf) - self._at < n:
            self._top_up(max(n, self.capacity))
        out = self._buf[self._at:self._at + n].reshape(shape)
        self._at += n
        out.flags.writeable = False
        return out


def normalised_weights(logw: np.ndarray) -> np.ndarray:
    """``exp(logw)`` normalised to sum 1 (along the last axis), computed stably."""
    w = np.exp(logw - np.max(logw, axis=-1, keepdims=True))
    return w / w.sum(axis=-1, keepdims=True)


def survival_beta(ll: np.ndarray, survival, tol: float = 1e-3, max_iter: int = 40):
    """Annealing exponent beta such that the effective sample size is ``survival * m``.

    Deutscher's survival-rate rule: weights ``w_j = exp(beta * ll_j)``; the fraction
    ESS/m = (sum w)^2 / (m sum w^2) falls monotonically from 1 at beta = 0. The root of
    g(t) = ln(ESS / (survival m)) in t = log10(beta * spread) is found by Newton's method
    (dg/dbeta = 2 (sum d w / sum w - sum d w^2 / sum w^2), d = ll - max ll), safeguarded by
    bisection of the bracket [-6, 4], from the beta that a Gaussian spread of ``ll`` would
    need (ESS/m = exp(-beta^2 var)), until ESS is within ``tol`` (relative) of the target:
    2-6 evaluations of the weights where bisection took 11 for a few per cent. If all
    log-likelihoods are equal any beta gives ESS = m and 1.0 is returned. ``ll`` ``(m,)``
    gives a float; ``(b, m)`` gives ``(b,)`` betas, one per row, ``survival`` a number or
    ``(b,)`` targets (the rows are solved together).
    """
    ll = np.asarray(ll, dtype=np.float64)
    rows = np.atleast_2d(ll)
    b, m = rows.shape
    target = np.broadcast_to(np.asarray(survival, dtype=np.float64), (b,))
    top = rows.max(axis=1, keepdims=True)
    spread = top[:, 0] - rows.min(axis=1)
    flat = ~np.isfinite(spread) | (spread <= 1e-12)
    scale = 1.0 / np.where(flat, 1.0, spread)
    with np.errstate(invalid="ignore"):
        d = np.where(flat[:, None], 0.0, rows - top)  # <= 0: the weights exp(beta d) are at most 1
    lo, hi = np.full(b, -6.0), np.full(b, 4.0)  # the bracket of t: targets in (0, 1) land well inside
    sd = np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) / m - (d.sum(axis=1) / m) ** 2, 0.0))
    with np.errstate(divide="ignore"):
        t = np.clip(np.log10(np.sqrt(-np.log(target)) / (sd * scale)), -5.9, 3.9)
    goal = np.log(target) + np.log(m)
    for _ in range(max_iter):
        beta = 10.0**t * scale
        w = np.exp(beta[:, None] * d)
        w2 = w * w
        s1, s2 = w.sum(axis=1), w2.sum(axis=1)  # s1 >= 1: the best particle has weight 1
        g = 2.0 * np.log(s1) - np.log(s2) - goal  # falls as t grows
        if np.all((np.abs(g) < tol) | flat):
            break
        lo, hi = np.where(g > 0, t, lo), np.where(g > 0, hi, t)
        dw, dw2 = np.einsum("ij,ij->i", d, w), np.einsum("ij,ij->i", d, w2)
        slope = 2.0 * np.log(10.0) * beta * (dw / s1 - dw2 / s2)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a flat slope: bisection
            newton = t - g / slope
        t = np.where((newton >= lo) & (newton <= hi), newton, 0.5 * (lo + hi))
    beta = np.where(flat, 1.0, 10.0**t * scale)
    return float(beta[0]) if ll.ndim == 1 else beta


def systematic_resample(rng: np.random.Generator, weights: np.ndarray, m: int | None = None) -> np.ndarray:
    """Indices of ``m`` particles drawn by systematic resampling from normalised ``weights``:
    ``(n,)`` weights give ``(m,)`` indices; ``(b, n)`` give ``(b, m)``, row by row, one
    uniform number per row (the same numbers as ``b`` calls on the rows)."""
    w = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    b, n = w.shape
    m = n if m is None else m
    positions = (rng.random(b)[:, None] + np.arange(m)) / m
    cum = np.cumsum(w, axis=1)
    cum[:, -1] = 1.0
    idx = np.empty((b, m), dtype=np.intp)
    for i in range(b):
        idx[i] = np.searchsorted(cum[i], positions[i], side="right")
    np.minimum(idx, n - 1, out=idx)
    return idx[0] if np.ndim(weights) == 1 else idx


def anneal(
    rng: np.random.Generator,
    particles: np.ndarray,
    sigmas: np.ndarray,
    layers: int,
    decay: float,
    survival: float,
    score: Callable[[np.ndarray], np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    first_noise: bool = True,
    estimate_survival: float = 0.05,
    constrain: Callable[[np.ndarray], np.ndarray] | None = None,
    normal: Callable[[tuple], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Run ``layers`` annealing layers on ``(m, d)`` partition particles.

    ``sigmas``: ``(d,)`` standard deviations of the first layer's diffusion (eq. 6); layer l
    uses ``sigmas * decay**l``. ``score``: ``(m, d) -> (m,)`` log-likelihoods. Limits are
    enforced after every diffusion (the box, then ``constrain``, which may move particles
    in place onto coupled limits). Returns the resampled particles ``(m, d)``, the
    estimate ``(d,)`` (the last layer's particles weighted with the annealing exponent
    that keeps ``estimate_survival`` of them effective) and the estimate's best
    log-likelihood among the particles. ``normal``: ``shape -> array`` of standard normal
    numbers for the diffusion (e.g. :meth:`NormalPool.take`; default ``rng.standard_normal``).
    """
    sig, lo, hi = (np.asarray(v, dtype=np.float64)[None] for v in (sigmas, lower, upper))
    P, est, best = anneal_batch(rng, np.asarray(particles)[None], sig, layers, decay, survival,
                                lambda p: np.asarray(score(p[0]))[None], lo, hi, first_noise,
                                estimate_survival, [constrain], normal)  # fmt: skip
    return P[0], est[0], float(best[0])


def anneal_batch(
    rng: np.random.Generator,
    particles: np.ndarray,
    sigmas: np.ndarray,
    layers: int,
    decay: float,
    survival: float,
    score: Callable[[np.ndarray], np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    first_noise: bool = True,
    estimate_survival: float = 0.05,
    constrain: list | None = None,
    normal: Callable[[tuple], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`anneal` of ``b`` partitions side by side, each with its own particles, noise,
    limits and annealing exponents: ``particles`` ``(b, m, d)``; ``sigmas``, ``lower``,
    ``upper`` ``(b, d)``; ``score``: ``(b, m, d) -> (b, m)`` (one call per layer scores every
    partition); ``constrain``: ``b`` callables or None. Returns ``(b, m, d)`` particles,
    ``(b, d)`` estimates and ``(b,)`` best log-likelihoods. With ``b = 1`` it draws the
    same random numbers as :func:`anneal`."""
    x = np.array(particles, dtype=np.float64, copy=True)
    b, m, d = x.shape
    sig = np.broadcast_to(np.asarray(sigmas, dtype=np.float64), (b, d))[:, None, :]
    lo = np.broadcast_to(np.asarray(lower, dtype=np.float64), (b, d))[:, None, :]
    hi = np.broadcast_to(np.asarray(upper, dtype=np.float64), (b, d))[:, None, :]
    normal = rng.standard_normal if normal is None else normal
    cons = list(constrain) if constrain is not None else [None] * b
    if len(cons) != b:
        raise ValueError(f"constrain must list {b} callables or None, got {len(cons)}")

    def limit(v: np.ndarray) -> None:
        for i, c in enumerate(cons):
            if c is not None:
                c(v[i])  # in place on partition i's particles

    limit(x)
    est = x.mean(axis=1)
    best = np.full(b, -np.inf)
    for layer in range(layers):
        if layer > 0 or first_noise:
            # eq. (6): a Gaussian random walk, the first layer with the frame's sigmas, shrinking after
            x += normal((b, m, d)) * (sig * decay**layer)
            np.maximum(x, lo, out=x)  # np.clip, without its per-call overhead (28 calls a frame)
            np.minimum(x, hi, out=x)
            limit(x)
        ll = np.asarray(score(x), dtype=np.float64).reshape(b, m)
        if layer == layers - 1:
            # the estimate: a sharper weighting of the last layer (its best few percent),
            # which keeps joint limits and skewed tempered weights from biasing a mean
            betas = survival_beta(np.concatenate([ll, ll]), [survival] * b + [estimate_survival] * b)
            w_est = normalised_weights(betas[b:, None] * ll)
            est = np.einsum("bm,bmd->bd", w_est, x)
            for i, c in enumerate(cons):
                if c is not None:  # a mean of admissible particles may sit off a coupled limit
                    est[i] = c(est[i][None].copy())[0]
        else:
            betas = survival_beta(ll, survival)
        w = normalised_weights(betas[:b, None] * ll)
        best = ll.max(axis=1)
        # row i's draws, as flat indices into the (b m, d) particles: one take (~6x faster
        # than indexing with a (b, 1) and a (b, m) array)
        rows = systematic_resample(rng, w) + (np.arange(b) * m)[:, None]
        x = x.reshape(b * m, d).take(rows.ravel(), axis=0).reshape(b, m, d)
    return x, est, best
