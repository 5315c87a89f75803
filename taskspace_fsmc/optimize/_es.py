"""A derivative-free end-game: a rank-based evolution strategy in whitened coordinates.

Why: the whitened end-game of :mod:`._whitened` is Newton-like and needs a quadratic model;
at the kinks of bbob's attractive sector f6 and on the sharp ridge f13 its cycles crawl,
and on a plateau (the step ellipsoid f7) it stops at once. An evolution strategy ranks its
offspring instead of differentiating, so kinks and plateaus do not stop it.

The strategy is a (mu/mu_w, lambda)-ES with cumulative step-size adaptation and a
covariance matrix adapted by rank-one and rank-mu updates (the equations of Hansen's CMA-ES
tutorial, 2016, written here in a few NumPy lines), in the coordinates ``y`` of
``x = x_s + L y``: ``L`` is the whitening of the end-game before it (``L L^T ~ |H|^-1``),
so the strategy starts with the finite-difference Hessian's shape and its covariance in
``y`` starts as the identity. Each generation is one batch of ``lambda`` points through the
polish's evaluator (clipped into the box; a clipped point's value stands for its sample).

Stops: when the budget cannot pay for a generation, when the callback asks for it, when
the strategy's best has not improved for ``10 + 30 dim / lambda`` generations (CMA-ES's
horizon for its flat-fitness and tolerance tests), or when its steps are below the
resolution of ``x``. A generation whose best quarter has one value (a plateau) widens the
step by ``exp(0.2 + c_sigma / d_sigma)``, as CMA-ES does.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.linalg.lapack import dsyevd

from taskspace_fsmc.optimize._problem import Evaluator, into_box

__all__ = ["KINK_BATCHES", "KINK_WINDOW", "KinkWatch", "polish_es"]

#: the strategy's best must improve by more than this times max(1, |f|) to count
MIN_GAIN = 1e-13
#: the largest step, in units of ``L`` (its columns span the box or a whitened region)
MAX_STEP = 1e3
#: generations without improvement that end the strategy, in units of 10 + 30 dim / lambda
PATIENCE = 1
#: :class:`KinkWatch`: the forward phase's first iterations it judges, and the batches per
#: iteration (on average) from which their line searches count as failing at a kink
KINK_WINDOW = 10
KINK_BATCHES = 3.0
#: a later window of the forward phase counts as stuck at a kink only when it also gained
#: at least this share of what the phase had gained before it (bbob 20-D f6: 0.09-0.67;
#: the smooth bent cigar f12 and sharp ridge f13 near their minima: below 0.002)
KINK_GAIN = 0.01


def polish_es(ev: Evaluator, x0: np.ndarray, L: np.ndarray, sigma: float,
              rng: np.random.Generator, on_iteration: Callable[[], bool] | None = None,
              popsize: int | None = None) -> int:
    """Run the strategy from ``x0`` with shape ``L`` (``x = x0 + L y``) and step ``sigma``
    (in ``y``) on what ``ev`` has left; return the generations made. ``on_iteration()``
    runs after each generation; True stops."""
    n = x0.size
    lam = popsize if popsize is not None else 4 + int(3 * math.log(n))
    mu = lam // 2
    w = math.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mueff = 1.0 / float(w @ w)
    cs = (mueff + 2.0) / (n + mueff + 5.0)
    ds = 1.0 + 2.0 * max(0.0, math.sqrt((mueff - 1.0) / (n + 1.0)) - 1.0) + cs
    cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n)
    c1 = 2.0 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1.0 - c1, 2.0 * (mueff - 2.0 + 1.0 / mueff) / ((n + 2.0) ** 2 + mueff))
    chi = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
    ps_norm = math.sqrt(cs * (2.0 - cs) * mueff)
    pc_norm = math.sqrt(cc * (2.0 - cc) * mueff)
    flat_rank = min(lam - 1, int(math.ceil(0.1 + lam / 4.0)))
    patience = math.ceil(PATIENCE * (10 + math.ceil(30.0 * n / lam)))
    widen = math.exp(0.2 + cs / ds)

    x0 = np.asarray(x0, dtype=float)
    low, high = ev.low, ev.high
    m = np.zeros(n)
    C = np.eye(n)
    B, D = np.eye(n), np.ones(n)  # C = B diag(D^2) B^T
    LBD = L.copy()  # L B diag(D): a sample's step in x per unit normal
    BD = np.eye(n)
    ps, pc = np.zeros(n), np.zeros(n)
    # the covariance update's weights: pc (rank one), then the mu selected steps (rank mu)
    cw = np.concatenate([[c1], cmu * w])
    M = np.empty((mu + 1, n))
    best = math.inf
    since = 0
    g = 0
    resolution = 1e-15 * max(1.0, float(np.abs(x0).max())) / float(np.abs(L).max())
    while ev.remaining >= lam:
        Z = rng.standard_normal((lam, n))
        X = x0 + L @ m + sigma * (Z @ LBD.T)
        if not np.all(np.isfinite(X)):  # overflow (a huge box): such coordinates stay put
            X = np.where(np.isfinite(X), X, x0)
        X = into_box(X, low, high)
        f, _ = ev.evaluate(X)
        g += 1
        order = np.argsort(f, kind="stable")
        top = float(f[order[0]])
        gain = MIN_GAIN * max(1.0, abs(best)) if math.isfinite(best) else 0.0
        since = 0 if top < best - gain else since + 1
        best = min(best, top)
        if on_iteration is not None and on_iteration():
            break
        if not math.isfinite(top) or since >= patience:
            break
        z_sel = Z[order[:mu]]
        z_w = w @ z_sel
        y_w = BD @ z_w
        m += sigma * y_w
        ps = (1.0 - cs) * ps + ps_norm * (B @ z_w)
        norm_ps = math.sqrt(float(ps @ ps))
        hsig = norm_ps / math.sqrt(1.0 - (1.0 - cs) ** (2 * g)) / chi < 1.4 + 2.0 / (n + 1.0)
        pc = (1.0 - cc) * pc + (pc_norm * y_w if hsig else 0.0)
        M[0] = pc
        np.matmul(z_sel, BD.T, out=M[1:])  # the selected steps y
        C *= 1.0 - c1 - cmu + (0.0 if hsig else c1 * cc * (2.0 - cc))
        C += (M.T * cw) @ M
        sigma *= math.exp(min(1.0, (cs / ds) * (norm_ps / chi - 1.0)))
        if f[order[flat_rank]] == top:
            sigma *= widen  # a plateau: nothing to rank by, look further
        sigma = min(sigma, MAX_STEP / float(D[-1]))
        D2, B, info = dsyevd(C)
        if info != 0:
            break
        D = np.sqrt(np.maximum(D2, 1e-300))
        BD = B * D
        LBD = L @ BD
        if sigma * float(D[-1]) < resolution:
            break
    return g


class KinkWatch:
    """Whether the forward phase of the L-BFGS-B polish (:mod:`._polish`) is stuck at a
    kink: its line searches keep backtracking far from a minimum.

    Why: on a smooth function L-BFGS-B's line search takes 1-2 batches per iteration until
    the iterate nears the minimum. At the kinks of bbob's attractive sector f6 (a quadratic
    whose curvature jumps 1e4-fold across hyperplanes through the optimum) it takes 3-20,
    and the phase either crawls on (10-D: 5,000 of a round's 6,000 evaluations for
    0.3 -> 3e-6, 4-5 batches per iteration) or fails at once (21 batches, no iteration),
    after which the whitened end-game crawls too. Over the first :data:`KINK_WINDOW`
    iterations of the forward phase (10-D, one run per instance) f6 took 54 batches and
    the smooth bbob functions 12-25 (the sharp ridge f13 20-23); the rugged Weierstrass
    f16 (21-45), Schaffer f18 (19-35) and Katsuura f23 (40-97) reach 30 too. The strategy of
    :func:`polish_es` ranks instead of differentiating: from the swarm's best it solves f6
    (10-D, 15 runs, all below 1e-10).

    ``wrap(on_iteration)`` is the forward phase's callback: it calls ``on_iteration`` and
    ends the phase (True) when its first ``window`` iterations took at least ``batches``
    batches each on average. :meth:`fired` says whether that happened, or whether the
    phase ended before ``window`` iterations with that many batches per iteration plus one
    (21 batches and no iteration at f6's kinks; 3 or fewer when a smooth minimum is met).

    Every later window of ``window`` iterations is judged too, by the same batch count,
    when it gained at least :data:`KINK_GAIN` times what the phase had gained before it.
    Why: in 20-D the forward phase starts farther from f6's kink hyperplanes; its first 10
    iterations took 22-27 batches and the crawl came after (43-54 in the second or third
    window, each gaining 9-67 % of the phase's gain so far), so the first window alone
    missed 4 of 12 runs (seeds 0-3 of instances 1-3, es_rounds on: 0.002-0.08 against
    below 1e-9). A smooth function's line searches also take 3 or more batches per
    iteration once finite differences meet the noise near its minimum (20-D bent cigar
    f12 and sharp ridge f13: 34-69 batches), but there a window gains under 0.2 % of the
    phase's gain: the gain test keeps the watch from firing there.
    """

    def __init__(self, ev: Evaluator, window: int = KINK_WINDOW,
                 batches: float = KINK_BATCHES):
        self.ev = ev
        self.window = window
        self.limit = batches
        self.start = ev.nfev
        self.batch = ev.low.size + 1  # one forward-difference gradient
        self.iterations = 0
        self.kink = False
        self.mark = ev.nfev  # the current window's first evaluation
        self.f0 = self._best()  # the phase's first value, and the current window's
        self.fmark = self.f0
        self.gain = KINK_GAIN

    def _best(self) -> float:
        """The best value of the phase's evaluator (a restart round's own best)."""
        return float(getattr(self.ev, "own_cost", self.ev.best_cost))

    def batches(self) -> float:
        """Batches (forward-difference gradients) since the watch was made."""
        return (self.ev.nfev - self.start) / self.batch

    def wrap(self, on_iteration: Callable[[], bool]) -> Callable[[], bool]:
        """``on_iteration`` for the forward phase, ending it at a kink (see the class)."""
        def watched() -> bool:
            if on_iteration():
                return True
            self.iterations += 1
            if self.iterations % self.window == 0:
                f = self._best()
                crawl = (self.ev.nfev - self.mark) / self.batch >= self.limit * self.window
                moving = (self.iterations == self.window
                          or self.fmark - f >= self.gain * (self.f0 - self.fmark))
                if crawl and moving:
                    self.kink = True
                self.mark, self.fmark = self.ev.nfev, f
            return self.kink

        return watched

    def fired(self) -> bool:
        """Whether the phase watched is stuck at a kink (see the class)."""
        return self.kink or (self.iterations < self.window
                             and self.batches() >= self.limit * (self.iterations + 1))
