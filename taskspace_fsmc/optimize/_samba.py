"""SAMBA: the self-adaptive modified bat algorithm (paper Section 6, Khooban and Niknam 2015).

Read with ``taskspace_fsmc/paper/notes.md`` (Section 6); each equation is implemented as follows.

One iteration t = 1, 2, ...:

1. Roulette wheel, eq. (50)-(52) and Fig. 1: bat i draws ``u_i`` and takes modification 1
   if ``u_i <= Pr_1``, else modification 2 (Fig. 1's "i <= Prb_1" is a typo for rand_i).
2. Bat move for every bat: flight (43) or local walk (44), bounds, acceptance (45) and
   loudness/pulse update (46), as in :func:`taskspace_fsmc.optimize.bat` but for two readings
   below (``walk`` and ``velocity``). A bat that took modification 2 uses the adapted alpha
   of eq. (49) in its loudness update.

   - The walk (44), ``gbest + eps * A_mean * s * E`` (``eps`` uniform in [-1, 1] per
     coordinate, ``s = walk_scale``): the notes ask for a step that means the same on any box
     (Griewank's [-600, 600]), which BA gets from the bound widths, ``E = high - low``
     (``walk="width"``). Then the step only shrinks with ``A_mean``, which falls about as
     1/t (a bat accepts with probability A_i, and only accepting lowers A_i), so the walk
     refines slowly. ``walk="spread"`` (default) takes ``E`` = the population's standard
     deviation per coordinate: as scale-free as the widths (it starts at about
     width / sqrt(12)), and it contracts geometrically with the swarm, so the walk keeps
     pace with the search. ``walk="distance"`` takes each bat's ``|x_i - gbest|``. The
     default ``walk_scale`` is 0.1 for "width" (BA's) and 3 for the others (chosen on the
     benchmark among 1, 3, 4, 5, 8 and 10: 1 converged too early in 30-D, 5 and more
     refined more slowly).
     A coordinate in which every bat agrees gets no walk (the swarm has converged there).
   - The velocity (43): Yang's code adds ``f_i (gbest - x_i)`` to ``v_i`` in every
     iteration, moved or not (``velocity="always"``, BA's). A bat that keeps being rejected
     then piles up velocity and its flights land far outside the swarm (reflected or
     resampled: random search). ``velocity="accepted"`` (default) reads (43)-(45) as one
     move of the bat's state ``(x_i, v_i)``: the candidate carries the new velocity and the
     bat takes it only when the move is accepted (flight or walk); a rejected bat keeps both
     (modification 1's children carry no velocity: accepting one leaves v_i as it is).
3. Modification 1, eqs. (47)-(48), for the bats that took it: a DE/rand/1 mutant
   ``x_test = x_m1 + phi1 (x_m2 - x_m3)`` (m1, m2, m3, i distinct; phi1 one scalar in
   [0, 1] per bat) and two crossover children built coordinate by coordinate, each choice
   by a fresh comparison of two uniform numbers: ``test1_j = x_ij if phi2 < phi3 else
   gbest_j`` and ``test2_j = x_test,j if phi3 < phi4 else gbest_j``. Children are brought into
   the box like every other point; both are evaluated (two evaluations per bat, all children
   of the iteration in one batch); the better child is the bat's candidate and goes through
   the acceptance test (45)-(46) (``mod1_selection="acceptance"``, default, as the notes
   reads it). ``mod1_selection="greedy"`` selects as DE does: the child replaces the bat
   whenever ``f(child) <= f(x_i)``, with no loudness draw, and the replacement lowers A_i and
   sets r_i by (46) like an accepted move. It is an option only: with the children's
   crossover toward gbest it pulls the swarm onto gbest, and on the benchmark it lost to
   the default on 20 of 20 cases.
4. Modification 2, eq. (49): ``alpha_new = (1 / (2 t))^(1/t) alpha_old``. Multiplied in
   every iteration alpha collapses (about 0.009 by t = 10), so one of two readings:

   - ``alpha_schedule="initial"`` (default): the factor applies to the initial alpha,
     ``alpha_t = alpha_0 c_t`` with ``c_t = (1/(2t))^(1/t)`` (from 0.5 alpha_0 toward
     alpha_0), used in ``A_i <- alpha_t A_i`` when a bat that took modification 2 accepts
     a move.
   - ``alpha_schedule="acceptance"``: ``c_t`` itself takes the place of alpha when such a
     bat accepts a move: ``A_i <- c_t A_i``. Loudness falls fast early and hardly at all
     late, so acceptance stays alive longer but the local walk (44), whose step is the
     mean loudness, refines more slowly. On the benchmark (benchmarks/optimizers.py,
     10,000 evaluations, 10 seeds) "initial" had the lower median on 15 of 20 cases with
     the width-scaled walk but 8 of 20 (2 ties) with the spread-scaled one; it stays the
     default because it beats more peers (niapy's HybridBatAlgorithm on 9 cases against
     7; both beat our bat on 19).

   Bats that took modification 1 use ``alpha_0``.
5. Self-adaptation, eqs. (50)-(52): the population is ranked best first (ties by index);
   rank j gets ``WT_j = log(N - j + 1) / sum_{i=1..N} log(i)`` (the worst gets 0);
   ``Pr_theta += mean of WT over the bats that took theta`` (nothing added if none did);
   then both are normalised to sum 1 and floored at ``prob_floor`` (clipped into
   ``[floor, 1 - floor]``) so neither modification dies out.

The global best is updated from every evaluation. Budgets count evaluations, never
iterations: an iteration costs ``N + 2 n_1`` evaluations (n_1: bats on modification 1).

6. The polish (not in the paper; ``polish=0`` turns it off): the swarm runs on 80 % of the
   budget, then L-BFGS-B refines the best point on finite-difference gradients with what is
   left (:mod:`taskspace_fsmc.optimize._polish`; each gradient is one batch, so it runs in
   parallel like the swarm), and evaluations the polish does not need go back to the
   swarm. SciPy's ``differential_evolution`` ends the same way (``polish=True``). The
   reason is measured: the acceptance test (45) lets a bat take an improvement only with
   probability A_i, so the swarm contracts slowly, and without the polish SAMBA beat
   niapy's HybridBatAlgorithm on only 9 of the benchmark's 20 cases (it lost every sphere
   and Rosenbrock case); with it, 16 wins, 3 ties at the floating-point floor and one loss
   (benchmarks/results-10k.txt). It works in box units, ``u = (x - low) / width``, because
   L-BFGS-B starts from an identity Hessian: the first steps then mean the same in every
   coordinate, as the swarm's walk does. The polish draws no random numbers, so ``polish=0``
   reproduces the swarm-only runs bit for bit.

7. ``variant`` (issue 19). ``variant="paper"`` is SAMBA as described above, with the
   defaults ``walk="spread", polish=0.2, restarts=False, polish_memory=10``; its results
   are pinned bit for bit (tests/test_samba_variants.py). ``variant="default"`` keeps every
   mechanism of 1.-5. (frequency, loudness and pulse rate, both modifications, the
   self-adaptation) and changes three things, each measured on COCO's bbob suite
   (benchmarks/bbob.py, docs/optimizers.md) before it was kept:

   - ``walk="covariance"``: the walk (44) is ``gbest + A_mean s L eps`` with ``L L^T`` the
     population's covariance (:meth:`_Swarm.walk_matrix`). Per coordinate it has the spread
     of the "spread" walk; across coordinates it follows the swarm's own correlations, so
     it is invariant to rotations and follows ill-conditioned valleys (bbob f7 step
     ellipsoid, f13 sharp ridge, rotated Rastrigin f15 and Weierstrass f16).
   - ``restarts=True``: IPOP-style restarts, as for CMA-ES. A round is a swarm of N_k bats
     on the round's budget minus the ``polish`` share of it; it ends early when the swarm
     stalls (its best unchanged for ``10 + 30 dim / N_k`` iterations); then L-BFGS-B
     polishes the round's best point until it converges (or the budget ends), and what is
     left starts a new round with ``N_{k+1} = 2 N_k`` bats, uniform in the box, fresh
     loudness, pulse rates and Pr. A new swarm is pulled toward its own best, not the
     run's (:class:`_OwnBest`), so it searches other basins; the run's best is kept.
   - ``polish_memory = max(10, 4 dim)``: L-BFGS-B's memory (SciPy's default 10). On the
     ill-conditioned bbob functions the polish with 10 pairs ran out of budget far from
     the optimum (rotated ellipsoid f10, 10-D: median 0.79 with 10 pairs, 2.6e-5 with 40).
   - A round's polish refines (``ROUND_POLISH_REFINE = 3``): when L-BFGS-B's central phase
     stalls, up to three more central phases with steps 100 times smaller each, until one
     does not improve (:mod:`._polish`, 3.). Phase 2's step is too wide to resolve an
     ill-conditioned minimum (bbob 20-D, 3 instances, 1 seed: discus f11 median 6.2e-05 ->
     9.3e-09, different powers f14 4.6e-06 -> 4.4e-07, bent cigar f12 1.3e-06 -> 2.8e-11;
     the ill-conditioned group's geometric mean 5.8e-05 -> 2.2e-06 in 20-D and 2.7e-05 ->
     7.7e-06 in 10-D; 15 functions better, 29 equal, 4 worse of 48 in 10-D and 20-D).
   - ``whiten=True``: between a round polish's forward phase and its central phases, when
     the round's point is the run's best, an end-game in coordinates whitened by a
     finite-difference Hessian (:mod:`._whitened`): a few L-BFGS-B iterations per fresh
     Hessian, each Hessian one batch. L-BFGS-B in box units converges only linearly on the
     T_osz-distorted ellipsoids and stopped at 1e-6..1e-7 (bbob 10-D, 15 runs, medians:
     rotated ellipsoid f10 1.8e-06 -> 0, discus f11 1.9e-07 -> 0, different powers f14
     1.7e-07 -> 2.8e-11, sharp ridge f13 1.4 -> 7.6e-04; 20-D f10 1.5e-05 -> 5.7e-12; a few
     multimodal medians slightly worse: docs/optimizers.md).
   - ``es=True``: when the whitened end-game stops on a plateau (a flat Hessian stencil:
     nothing to whiten by, and L-BFGS-B's gradients are zero), a derivative-free, rank-based
     evolution strategy (:mod:`._es`, a (mu/mu_w, lambda)-ES with step-size and covariance
     adaptation, one batch per generation) goes on from the best point, restarting there
     with twice the population each time it stops on its own (:func:`_round_es`). The
     swarm's restarts had not left the plateaus of bbob's step ellipsoid f7 (15 runs,
     medians: 5-D 0.027 -> 4.3e-13, 10-D 1.78 -> 2.3e-7; 20-D, 3 runs, 11.6 -> 2.1); no
     other bbob function stops on a plateau. After the end-game's crawl stop (f6's kinks)
     it was measured and dropped (docs/optimizers.md). Its first population is 3 times
     CMA-ES's (2 before: 10-D f7 7 -> 8 of 15 runs at 1e-8, median 2.3e-7 -> 4.7e-9, 35
     against 23 of 60 runs on seeds 0-19).
     The strategy also runs where the forward phase of a round's polish is stuck at a
     kink (:class:`~._es.KinkWatch`: its first 10 L-BFGS-B iterations took 3 or more
     batches each on average, or it failed before them; :func:`_kink_es`), before the
     whitened end-game: bbob's attractive sector f6 (15 runs, medians: 5-D 3.1e-8 ->
     4.6e-13, 10-D 2.9e-6 -> 1.1e-12; 20-D 0.027 -> 4.3e-10); the watch fires on
     Weierstrass f16 and Katsuura f23 now and then too (both better), on no smooth bbob
     function.
   - ``es_rounds`` (on in the default variant, measured: docs/optimizers.md): where the rugged
     test at a round's start fires (two central-difference gradients of steps 1 and 100
     disagree, :func:`._ipop.is_rugged`), the round's local phase starts with a
     (mu/mu_w, lambda)-ES (:mod:`._es`) from the swarm's best, step 0.1 of the box,
     lambda = 5 (4 + 3 ln dim) 2^k in round k (it doubles with the rounds, as CMA-ES's
     IPOP population does), then the round polish. On rugged functions the polish
     crawls through micro-basins; a large population's recombination averages the
     ruggedness out (bbob multimodal group 10-D 1.8 -> 0.041, 20-D 5.0 -> 0.47). The
     test (``2 (2 dim + 1)`` evaluations) runs only where the round has enough left for
     it and ten of the strategy's generations (:func:`._ipop.worth_testing`), so a short
     budget (reproduce's Step 3: 400 rollouts) is not spent on it.
   - ``separable`` (on in the default variant): at the first round's local phase, a
     separability test at the run's best (mixed differences of pairs of coordinates,
     :func:`._separable.is_separable`: 4 evaluations where the first pair is coupled, as
     on every rotated function) and, where every pair passes, a coordinate-wise global
     search (:func:`._separable.coordinate_search`: each coordinate's line sampled on a
     grid, its lowest local minima refined), whose point the round polish takes on. A
     separable function's minimum is its coordinates' own minima; the rotation-invariant
     walk, polish and strategies cannot use that (bbob separable Rastrigin f3 and
     Bueche-Rastrigin f4, 10-D medians 7.96 and 13.9 before, docs/optimizers.md). It
     runs only where the round can pay for the test, the search and ten central
     gradients after it (:data:`SEPARABLE_POLISH_GRADIENTS`).

Defaults that differ from :func:`~taskspace_fsmc.optimize.bat` (all chosen on the benchmark,
all within the literature's ranges): ``pulse_rate`` r0 = 0.1 (Yang 2010: "r_i^0 can be
around zero"; with r0 = 0.5 half the bats fly, and flights rarely improve once the swarm has
contracted), ``alpha`` = 0.95 (Yang uses 0.9, niapy 0.97; 0.95 did better than 0.9 in 30-D and than
0.97 overall) and ``population = max(40, 2 dim)`` (of 20, 30, 40 and 60 bats, 40 did best in
10-D; of 20, 40, 50, 60 and 90, 60 did best in 30-D).
The defaults before the spread-scaled walk are ``walk="width", velocity="always",
pulse_rate=0.5, alpha=0.9, population=40`` (bit-identical to the runs of commit 6f865ad).
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, Literal

import numpy as np
from scipy.optimize import Bounds

from taskspace_fsmc.errors import BudgetWarning, InvalidParameterError, ShapeError
from taskspace_fsmc.optimize._bat import (
    BatParameters,
    Callback,
    History,
    _Swarm,
    loudness_update,
    prepare,
    pulse_rate,
    run_loop,
)
from taskspace_fsmc.optimize._es import KinkWatch, polish_es
from taskspace_fsmc.optimize._ipop import es_round, is_rugged, worth_testing
from taskspace_fsmc.optimize._polish import polish_lbfgsb
from taskspace_fsmc.optimize._problem import (
    Evaluator,
    Executor,
    OptimizeResult,
    Tolerance,
    as_bounds,
    check_int,
    check_real,
    reflect_with_draws,
)
from taskspace_fsmc.optimize._separable import (
    coordinate_search,
    coordinate_search_cost,
    is_separable,
    separability_test_cost,
)
from taskspace_fsmc.optimize._whitened import whitened_cycles

__all__ = [
    "ALPHA_SCHEDULES",
    "MOD1_SELECTIONS",
    "VARIANTS",
    "VELOCITIES",
    "WALKS",
    "alpha_factor",
    "default_population",
    "rank_weights",
    "samba",
    "update_modification_probabilities",
]

ALPHA_SCHEDULES = ("initial", "acceptance")
WALKS = ("spread", "width", "distance", "covariance")
VELOCITIES = ("accepted", "always")
#: walk_scale when None: 0.1 of the bound widths (BA's default), 3 swarm spreads otherwise.
DEFAULT_WALK_SCALE = {"width": 0.1, "spread": 3.0, "distance": 3.0, "covariance": 3.0}
MOD1_SELECTIONS = ("acceptance", "greedy")
#: refinement phases of a restart round's polish (module docstring, 7.; _polish's refine)
ROUND_POLISH_REFINE = 3
#: ``es=True``, after the whitened end-game's plateau stop (after its crawl stop too was
#: measured and dropped, docs/optimizers.md): the strategy's first population against
#: CMA-ES's default ``4 + 3 ln(dim)``, and its step in box units (each restart's too)
ES_PLATEAU_POP_FACTOR = 3
ES_PLATEAU_SIGMA = 0.1
#: ``es=True``, after a forward phase stuck at a kink (:class:`~._es.KinkWatch`): the
#: strategy's step in box units (0.003, 0.01 and 0.03 alike on bbob f6 10-D from the
#: swarm's best)
ES_KINK_SIGMA = 0.01
#: restarts of that strategy (each from the best point, with twice the population): one
#: (bbob 10-D Katsuura f23, 15 runs, median 0.52 -> 0.40; 0.46 -> 0.28 and 0.53 -> 0.44
#: on seeds 5-9 and 10-14); 2, 3 and 5: 0.52, 0.68 and 1.4
ES_KINK_RESTARTS = 1
#: ``separable=True``: the first round's coordinate search runs only where the polish can
#: still pay for this many central-difference gradients after it
SEPARABLE_POLISH_GRADIENTS = 10
VARIANTS = ("default", "paper")
#: what ``variant`` sets for the options left at None (see samba's docstring)
VARIANT_DEFAULTS: dict[str, dict[str, Any]] = {
    "paper": {"walk": "spread", "polish": 0.2, "restarts": False,
              "polish_memory": lambda dim: 10, "whiten": False, "es": False,
              "es_rounds": False, "separable": False},
    "default": {"walk": "covariance", "polish": 0.6, "restarts": True,
                "polish_memory": lambda dim: max(10, 4 * dim), "whiten": True, "es": True,
                "es_rounds": True, "separable": True},
}


def default_population(dim: int) -> int:
    """SAMBA's default number of bats: ``max(40, 2 dim)`` (chosen on the benchmark)."""
    return max(40, 2 * check_int("dim", dim, 1))


def alpha_factor(t: int) -> float:
    """The factor of eq. (49) at iteration t >= 1: ``(1 / (2 t))^(1 / t)``."""
    return _alpha_factor(check_int("t", t, 1))


def _alpha_factor(t: int) -> float:
    """:func:`alpha_factor` without the check (the iteration's t is an int >= 1)."""
    return (1.0 / (2.0 * t)) ** (1.0 / t)


def rank_weights(n: int) -> np.ndarray:
    """Eq. (50): ``WT_j = log(N - j + 1) / sum_{i=1..N} log(i)`` for ranks j = 1..N (best first).

    The weights sum to 1; the worst rank gets 0.
    """
    n = check_int("n", n, 2)
    j = np.arange(1, n + 1)
    return np.log(n - j + 1.0) / float(np.sum(np.log(np.arange(1, n + 1))))


def update_modification_probabilities(
    probs: Sequence[float] | np.ndarray,
    choices: Sequence[int] | np.ndarray,
    costs: Sequence[float] | np.ndarray,
    floor: float = 0.05,
) -> np.ndarray:
    """Eqs. (50)-(52): new ``(Pr_1, Pr_2)`` after one iteration.

    Args:
        probs: Current ``(Pr_1, Pr_2)``.
        choices: Modification taken by each bat, 1 or 2, shape ``(N,)``.
        costs: Each bat's cost after the iteration, shape ``(N,)``; ranked best first,
            ties broken by index.
        floor: Lowest probability either may take, in [0, 0.5].

    Returns:
        ``(Pr_1, Pr_2)``, summing to 1, each in ``[floor, 1 - floor]``.
    """
    p = np.array(probs, dtype=float)
    choices = np.asarray(choices)
    costs = np.asarray(costs, dtype=float)
    if p.shape != (2,):
        raise ShapeError(f"probs must have shape (2,), got {p.shape}")
    if choices.ndim != 1 or choices.shape != costs.shape:
        raise ShapeError(
            f"choices and costs must be 1-D of one shape, got {choices.shape} and {costs.shape}"
        )
    if not np.all(np.isin(choices, (1, 2))):
        raise InvalidParameterError(f"choices must be 1 or 2, got {np.unique(choices)}")
    floor = check_real("floor", floor, 0.0, 0.5)
    return _update_probabilities(p, choices == 1, costs, floor, rank_weights(choices.size))


def _update_probabilities(p: np.ndarray, mod1: np.ndarray, costs: np.ndarray, floor: float,
                          weights: np.ndarray) -> np.ndarray:
    """:func:`update_modification_probabilities` without the checks, the choices as a mask
    (True: modification 1) and ``weights`` given (the swarm's loop calls it every iteration
    with arguments it built itself).

    The two probabilities are Python floats (IEEE doubles, the same operations as the array
    arithmetic, bit for bit); the means are np.mean's sum / count.
    """
    wt = np.empty(mod1.size)
    wt[costs.argsort(kind="stable")] = weights  # wt[i]: the weight of bat i's rank
    pr = [float(p[0]), float(p[1])]
    for k, chose in enumerate((mod1, ~mod1)):
        count = int(np.count_nonzero(chose))
        if count:
            pr[k] += float(np.add.reduce(wt[chose]) / count)  # np.mean's sum / count
    total = pr[0] + pr[1]
    pr = [min(max(v / total, floor), 1.0 - floor) for v in pr]
    total = pr[0] + pr[1]
    return np.array([pr[0] / total, pr[1] / total])


def samba(
    fun: Callable[..., Any],
    bounds: Bounds | Sequence[Sequence[float]],
    *,
    max_evals: int = 10_000,
    population: int | None = None,
    max_iter: int | None = None,
    seed: int | np.random.Generator | None = None,
    callback: Callback | None = None,
    vectorized: bool = False,
    executor: Executor | None = None,
    x0: Any = None,
    args: tuple[Any, ...] = (),
    f_min: float = 0.0,
    f_max: float = 2.0,
    loudness: float = 1.0,
    pulse_rate: float = 0.1,
    alpha: float = 0.95,
    gamma: float = 0.9,
    walk_scale: float | None = None,
    alpha_schedule: Literal["initial", "acceptance"] = "initial",
    prob_floor: float = 0.05,
    walk: Literal["spread", "width", "distance", "covariance"] | None = None,
    velocity: Literal["accepted", "always"] = "accepted",
    mod1_selection: Literal["acceptance", "greedy"] = "acceptance",
    polish: float | None = None,
    variant: Literal["default", "paper"] = "default",
    restarts: bool | None = None,
    polish_memory: int | None = None,
    whiten: bool | None = None,
    es: bool | None = None,
    es_rounds: bool | None = None,
    separable: bool | None = None,
    tol: float | None = None,
    tol_window: int = 20,
) -> OptimizeResult:
    """Minimise ``fun`` over a box with SAMBA (see the module docstring for every reading).

    Args:
        fun: Objective ``fun(x, *args) -> float`` for ``x`` of shape ``(dim,)``; with
            ``vectorized=True``, ``fun(X, *args) -> (n,)`` for ``X`` of shape ``(n, dim)``.
            NaN and infinite values are treated as ``+inf``.
        bounds: ``(low, high)`` pairs, one per dimension, or ``scipy.optimize.Bounds``;
            finite with ``low < high``.
        max_evals: Hard cap on evaluations, initial population included; the last batch is
            truncated to fit.
        population: Number of bats N (>= 4; modification 1 needs three other bats).
            None (default): ``max(40, 2 dim)``, see :func:`default_population`.
        max_iter: Optional cap on iterations (None: only the budget counts).
        seed: int, None or a ``numpy.random.Generator`` (used as is, not copied).
        callback: ``callback(intermediate_result)`` after every iteration; returning True
            stops the run.
        vectorized: Evaluate each batch with one call on an ``(n, dim)`` array.
        executor: An object with ``map(fn, iterable)`` (e.g. a concurrent.futures executor)
            to evaluate each batch; results do not depend on it.
        x0: Optional starting point (inside the bounds) that replaces the first bat.
        args: Extra positional arguments for ``fun``.
        f_min, f_max: Frequency range of eq. (43). Default 0 and 2 (Yang's code).
        loudness: Initial loudness A0 (> 0). Default 1 (Yang 2010).
        pulse_rate: Initial and limit pulse rate r0 in [0, 1]. Default 0.1 (bat's: 0.5).
        alpha: alpha_0 of eqs. (46) and (49) in (0, 1]. Default 0.95 (bat's: 0.9).
        gamma: Pulse-rate growth of eq. (46) (> 0). Default 0.9 (Yang 2010).
        walk_scale: Step ``s`` of the local walk (44), in units of its extent ``E`` (see
            ``walk``), before the factor ``A_mean``. None (default): 0.1 for
            ``walk="width"``, 3 for "spread" and "distance".
        alpha_schedule: Reading of eq. (49): ``"initial"`` (default) or ``"acceptance"``.
        prob_floor: Floor of the modification probabilities, in [0, 0.5]. Default 0.05.
        walk: Extent ``E`` of the walk (44) per coordinate: ``"spread"`` (the paper
            variant's, the population's standard deviation), ``"width"`` (the bound widths,
            BA's), ``"distance"`` (each bat's ``|x_i - gbest|``) or ``"covariance"`` (the
            default variant's: ``L eps`` with ``L L^T`` the population's covariance).
            None: the variant's.
        velocity: Reading of (43): ``"accepted"`` (default; a bat takes the new velocity
            only with an accepted move) or ``"always"`` (Yang's code and BA's).
        mod1_selection: Modification 1's selection: ``"acceptance"`` (default, the test
            (45)) or ``"greedy"`` (the better child replaces the bat when it is no worse).
        polish: Share of ``max_evals`` kept for a final L-BFGS-B polish of the best point
            (finite-difference gradients, one batch per gradient; see
            :mod:`taskspace_fsmc.optimize._polish`), in [0, 1). Default 0.2; 0 turns it
            off. The swarm runs on the rest of the budget, then the polish on what is left;
            if the polish converges early, the swarm goes on with its unused evaluations.
            A run stopped by the callback is not polished; after ``max_iter`` iterations
            the polish runs on its share only.
            The polish is skipped when its share cannot pay for three forward-difference
            gradients (``3 (dim + 1)`` evaluations) or would leave the swarm fewer
            evaluations than bats. None: the variant's (paper 0.2; default: see
            ``VARIANT_DEFAULTS``). With ``restarts=True`` the share is taken of each
            round's budget (module docstring, 7.).
        variant: ``"default"`` (the stronger SAMBA of issue 19) or ``"paper"`` (SAMBA as
            before it, bit for bit). It only fills the options left at None.
        restarts: IPOP-style restarts with a doubling swarm (module docstring, 7.). None:
            the variant's (default True, paper False).
        polish_memory: L-BFGS-B's number of stored pairs (``maxcor``). None: the
            variant's (default ``max(10, 4 dim)``, paper 10).
        whiten: With ``restarts=True``, a round's polish runs the whitened end-game of
            :mod:`taskspace_fsmc.optimize._whitened` after its forward phase (module
            docstring, 7.). None: the variant's (default True, paper False).
        es: With ``whiten=True``, a round's polish runs the evolution strategy of
            :mod:`taskspace_fsmc.optimize._es` where the whitened end-game stopped on a
            plateau (module docstring, 7.). It draws from ``seed``'s generator, so runs
            that reach it differ from ``es=False`` after it. None: the variant's (default
            True, paper False).
        es_rounds: With ``restarts=True``, a round whose point fails the rugged test runs
            the large-population evolution strategy of :mod:`._ipop` from the swarm before
            its polish (module docstring, 7.); False: off, the runs bit for bit those
            before it. None: the variant's (default True, paper False).
        separable: With ``restarts=True``, the first round's separability test and, where it
            passes, the coordinate-wise search of :mod:`._separable` before its polish
            (module docstring, 7.); False: off. None: the variant's (default True, paper
            False).
        tol: Optional relative tolerance for an early stop: the run ends (swarm, polish
            and restarts alike) after an iteration at which the best cost has improved by
            no more than ``tol * max(|f_old|, 1e-300)`` over the last ``tol_window``
            iterations (``f_old``: the best cost ``tol_window`` iterations before). The
            result then has ``success=True`` and a message starting "converged". None
            (default): only the budget, ``max_iter`` or the callback stop the run. A
            polish's L-BFGS-B iterations count as iterations here too.
        tol_window: The window of ``tol``, in iterations (>= 1). Default 20.

    Returns:
        :class:`OptimizeResult` with ``pr1_history`` and ``pr2_history`` (entry 0 is 0.5;
        entry t is the value after iteration t's update). ``nit`` counts SAMBA's
        iterations and then the polish's L-BFGS-B iterations (each adds one entry to every
        history, with the probabilities, loudness and pulse rate left as the swarm ended;
        evaluations after the last one get one more entry);
        ``polish_nfev`` says how many evaluations the polish used.

    Warns:
        BudgetWarning: ``max_evals`` is below the population (the initial population is
            cut short and the swarm never moves), or ``polish > 0`` but its share of the
            budget cannot pay for three gradients or would leave the swarm fewer
            evaluations than bats (the polish is skipped).

    Raises:
        InvalidParameterError: bad bounds, budget, population or algorithm parameter.
        ShapeError: bounds, ``x0`` or a vectorized objective's output of the wrong shape.
    """
    if variant not in VARIANTS:
        raise InvalidParameterError(f"variant must be one of {VARIANTS}, got {variant!r}")
    if alpha_schedule not in ALPHA_SCHEDULES:
        raise InvalidParameterError(
            f"alpha_schedule must be one of {ALPHA_SCHEDULES}, got {alpha_schedule!r}"
        )
    prob_floor = check_real("prob_floor", prob_floor, 0.0, 0.5)
    dim = len(as_bounds(bounds)[0])
    chosen = VARIANT_DEFAULTS[variant]
    walk = chosen["walk"] if walk is None else walk
    polish = chosen["polish"] if polish is None else polish
    restarts = _variant_flag("restarts", restarts, chosen)
    whiten = _variant_flag("whiten", whiten, chosen)
    es = _variant_flag("es", es, chosen)
    if polish_memory is None:
        polish_memory = chosen["polish_memory"](dim)
    polish_memory = check_int("polish_memory", polish_memory, 1)
    if velocity not in VELOCITIES:
        raise InvalidParameterError(f"velocity must be one of {VELOCITIES}, got {velocity!r}")
    if walk not in WALKS:
        raise InvalidParameterError(f"walk must be one of {WALKS}, got {walk!r}")
    if mod1_selection not in MOD1_SELECTIONS:
        raise InvalidParameterError(
            f"mod1_selection must be one of {MOD1_SELECTIONS}, got {mod1_selection!r}"
        )
    polish = check_real("polish", polish, 0.0, 1.0, high_open=True)
    if walk_scale is None:
        walk_scale = DEFAULT_WALK_SCALE[walk]
    if population is None:
        population = default_population(dim)
    params = BatParameters(f_min, f_max, loudness, pulse_rate, alpha, gamma, walk_scale)
    ev, rng, x0 = prepare(fun, bounds, max_evals=max_evals, population=population,
                          max_iter=max_iter, seed=seed, callback=callback, vectorized=vectorized,
                          executor=executor, x0=x0, args=args)
    stop = None if tol is None else Tolerance(tol, tol_window, callback)
    callback = callback if stop is None else stop
    warn_small_budget(max_evals, population, dim, polish)
    es_rounds = _variant_flag("es_rounds", es_rounds, chosen)
    separable = _variant_flag("separable", separable, chosen)
    result = _samba(ev, rng, params, population, x0, max_iter, callback, dim=dim,
                    alpha_schedule=alpha_schedule, prob_floor=prob_floor, walk=walk,
                    velocity=velocity, mod1_selection=mod1_selection, polish=polish,
                    restarts=restarts, polish_memory=polish_memory, max_evals=max_evals,
                    whiten=whiten, es=es, es_rounds=es_rounds, separable=separable)
    return result if stop is None else stop.finish(result)


def _variant_flag(name: str, value: Any, chosen: dict[str, Any]) -> bool:
    """An on/off option of :func:`samba`: the variant's (``chosen``) when None, else it
    must be True or False."""
    value = chosen[name] if value is None else value
    if not isinstance(value, bool):
        raise InvalidParameterError(f"{name} must be True or False, got {value!r}")
    return value


def warn_small_budget(max_evals: int, population: int, dim: int, polish: float) -> None:
    """Warn (BudgetWarning) when the budget is below the population or cannot pay for the
    polish (the tests of :func:`samba`'s first round)."""
    if max_evals < population:
        warnings.warn(f"the budget of {max_evals} evaluations is below the population of "
                      f"{population} bats: the initial population is cut short and the swarm "
                      f"never moves; give max_evals >= {population}", BudgetWarning,
                      stacklevel=3)
        return
    reserve = int(round(polish * max_evals))
    if polish > 0 and (reserve < 3 * (dim + 1) or max_evals - reserve < population):
        need = max(math.ceil(3 * (dim + 1) / polish), math.ceil(population / (1 - polish)))
        warnings.warn(f"the budget of {max_evals} evaluations is too small for the polish "
                      f"(its share {reserve} must pay for 3 gradients, {3 * (dim + 1)} "
                      f"evaluations, and leave the swarm >= {population}): the polish is "
                      f"skipped; give max_evals >= {need} or polish=0", BudgetWarning,
                      stacklevel=3)


def _samba(ev: Evaluator, rng: np.random.Generator, params: BatParameters, population: int,
           x0: np.ndarray | None, max_iter: int | None, callback: Callback | None, *,
           dim: int, alpha_schedule: str, prob_floor: float, walk: str, velocity: str,
           mod1_selection: str, polish: float, restarts: bool, polish_memory: int,
           max_evals: int, whiten: bool = False, es: bool = False,
           es_rounds: bool = False, separable: bool = False) -> OptimizeResult:
    """SAMBA's run once its options are checked (see :func:`samba`)."""
    if restarts:
        return _samba_restarts(ev, rng, params, population, x0, max_iter, callback,
                               alpha_schedule=alpha_schedule, prob_floor=prob_floor, walk=walk,
                               velocity=velocity, greedy=mod1_selection == "greedy",
                               polish=polish, memory=polish_memory, whiten=whiten, es=es,
                               es_rounds=es_rounds, separable=separable)
    reserve = int(round(polish * max_evals))
    if reserve < 3 * (dim + 1) or max_evals - reserve < population:
        reserve = 0  # too small to pay for a few gradients, or to leave a whole swarm
    ev.max_evals = max_evals - reserve  # the swarm's share; the polish gets the rest
    sw = _Swarm(ev, rng, population, params, x0)
    sw.walk = walk
    sw.velocity = velocity
    probs = np.array([0.5, 0.5])
    hist = History()
    hist.record(sw, probs)
    n = population
    weights = rank_weights(n)

    def step() -> np.ndarray:
        nonlocal probs
        mod1, alphas = _roulette(sw, probs, alpha_schedule)
        sw.bat_move(alphas)
        idx = np.flatnonzero(mod1)
        if idx.size and ev.remaining > 0:
            _modification_1(sw, idx, _partners(rng, idx, n), alphas, mod1_selection == "greedy")
        probs = _update_probabilities(probs, mod1, sw.cost, prob_floor, weights)
        return probs

    result = run_loop(sw, hist, step, max_iter, callback)
    if not result.success or reserve == 0:
        return result
    # the polish gets its share (after max_iter) or everything left (after the budget)
    ev.max_evals = max_evals if max_iter is None else min(max_evals, ev.nfev + reserve)
    n_swarm = ev.nfev
    stopped, iterations = _polish(sw, hist, probs, callback, polish_memory)
    n_polish = ev.nfev - n_swarm
    summary = f"swarm {n_swarm}, L-BFGS-B polish {n_polish} evaluations in {iterations} iterations"
    if stopped:
        return replace(hist.result(sw, f"stopped by the callback (it returned True); {summary}",
                                   False), polish_nfev=n_polish)
    if max_iter is None and ev.remaining > 0:
        # the polish converged early: its unused evaluations go back to the swarm
        result = run_loop(sw, hist, step, None, callback)
        summary += f", then swarm {ev.nfev - n_swarm - n_polish}"
    return replace(hist.result(sw, f"{result.message} ({summary})", result.success),
                   polish_nfev=n_polish)


def _roulette(sw: _Swarm, probs: np.ndarray, alpha_schedule: str) -> tuple[np.ndarray, np.ndarray]:
    """Step 1 of an iteration: which bats take modification 1 (eqs. 50-52: ``u_i <= Pr_1``)
    and every bat's alpha for the loudness update (eq. 49 for modification 2)."""
    mod1 = sw.rng.random(sw.n) <= probs[0]
    c_t = _alpha_factor(sw.t)
    alpha_mod2 = sw.alpha * c_t if alpha_schedule == "initial" else c_t
    alphas = np.full(sw.n, alpha_mod2)
    alphas[mod1] = sw.alpha
    return mod1, alphas


def _polish(sw: _Swarm, hist: History, probs: np.ndarray,
            callback: Callback | None, memory: int = 10) -> tuple[bool, int]:
    """The L-BFGS-B polish, one history entry per iteration; (stopped by callback, iterations)."""
    stopped = False
    recorded_at = sw.ev.nfev

    def on_iteration() -> bool:
        nonlocal stopped, recorded_at
        sw.t += 1
        hist.record(sw, probs)
        recorded_at = sw.ev.nfev
        if callback is not None and callback(hist.result(sw, "in progress", True)) is True:
            stopped = True
        return stopped

    iterations = polish_lbfgsb(sw.ev, sw.ev.best_x.copy(), on_iteration, maxcor=memory)
    if not stopped and sw.ev.nfev > recorded_at:
        on_iteration()  # the evaluations after the last L-BFGS-B iteration get an entry too
    return stopped, iterations


def _partners(rng: np.random.Generator, idx: np.ndarray, n: int) -> np.ndarray:
    """m1, m2, m3 of eq. (47) for bats ``idx``, shape ``(k, 3)``: three distinct bats other
    than i, uniform over the ordered triples.

    The draws are those of ``rng.choice(n - 1, size=3, replace=False)`` per bat (positions
    among the others), taken for all bats with one ``rng.integers`` call: NumPy's choice
    runs Floyd's algorithm (draws in [0, n-4], [0, n-3], [0, n-2]; a value already taken is
    replaced by the upper end) and then shuffles the three (draws in [0, 2], then [0, 1]),
    each draw a bounded integer as ``integers`` makes it. So the stream, and the pinned
    paper variant, are bit for bit those of the per-bat loop
    (tests/test_samba_variants.py checks the equality), without its Python step per bat.
    """
    k, pop = idx.size, n - 1
    highs, offsets = _partner_tables(n)
    r = rng.integers(0, highs[:k])  # row by row, in the order of the per-bat calls
    floyd = r[:, :3].copy()  # first, second, third
    second, third = floyd[:, 1], floyd[:, 2]
    np.copyto(second, pop - 2, where=second == floyd[:, 0])
    np.copyto(third, pop - 1, where=(third == floyd[:, 0]) | (third == second))
    # the shuffle's two swaps, looked up as one permutation per bat
    order = _SHUFFLES[r[:, 3], r[:, 4]]
    order += offsets[:k]
    p = floyd.take(order)
    return p + (p >= idx[:, None])  # position among the others -> bat, skipping bat i


@functools.lru_cache(maxsize=16)
def _partner_tables(n: int) -> tuple[np.ndarray, np.ndarray]:
    """For :func:`_partners` with ``n`` bats (built once per swarm size, read only): each
    bat's row of upper ends for ``rng.integers``, and ``3 i`` per row (the flat offset of
    bat i's triple)."""
    pop = n - 1
    highs = np.empty((n, 5), dtype=np.int64)
    highs[...] = (pop - 2, pop - 1, pop, 3, 2)
    highs.flags.writeable = False
    offsets = 3 * np.arange(n)[:, None]
    offsets.flags.writeable = False
    return highs, offsets


def _shuffles() -> np.ndarray:
    """``[j3, j4]``: where the shuffle of :func:`_partners` takes each of its three entries
    from, after it swapped entry 2 with entry j3, then entry 1 with entry j4."""
    table = np.empty((3, 2, 3), dtype=np.intp)
    for j3 in range(3):
        for j4 in range(2):
            p = [0, 1, 2]
            p[2], p[j3] = p[j3], p[2]
            p[1], p[j4] = p[j4], p[1]
            table[j3, j4] = p
    return table


_SHUFFLES = _shuffles()


def _modification_1(sw: _Swarm, idx: np.ndarray, m: np.ndarray, alphas: np.ndarray,
                    greedy: bool = False) -> None:
    """Eqs. (47)-(48) for bats ``idx`` with partners ``m`` (shape ``(k, 3)``): one batch of
    2 children per bat, then selection.

    ``greedy=False``: the better child goes through the acceptance test (45)-(46).
    ``greedy=True``: it replaces the bat whenever ``f(child) <= f(x_i)`` (no loudness draw),
    and the replacement updates A_i and r_i by (46) like an accepted move.
    """
    rng, gbest, X = sw.rng, sw.ev.best_x, sw.X
    k, dim = idx.size, sw.dim
    # phi1, then phi2, phi3, phi4, reflect_into_bounds' draws and (not greedy) the
    # acceptance test's: one draw gives the stream of the six calls
    kd = k * dim
    u = rng.random(k + 5 * kd + (0 if greedy else k))
    phi1 = u[:k]
    phi2, phi3, phi4 = u[k:k + 3 * kd].reshape(3, k, dim)
    x_test = X.take(m[:, 1], axis=0)
    x_test -= X.take(m[:, 2], axis=0)
    x_test *= phi1[:, None]
    x_test += X.take(m[:, 0], axis=0)  # x_m1 + phi1 (x_m2 - x_m3)
    # rows 2i, 2i+1: bat i's two children (a budget cut keeps pairs whole); a coordinate
    # is gbest's unless its crossover takes x_i's (test1) or x_test's (test2)
    pairs = np.empty((k, 2, dim))
    pairs[...] = gbest
    np.copyto(pairs[:, 0], X.take(idx, axis=0), where=phi2 < phi3)
    np.copyto(pairs[:, 1], x_test, where=phi3 < phi4)
    children = reflect_with_draws(pairs.reshape(2 * k, dim), *sw.bound_rows(2 * k),
                                  u[k + 3 * kd:k + 5 * kd].reshape(2 * k, dim))
    cost, n_done = sw.ev.evaluate(children)
    c1, c2 = cost[0::2], cost[1::2]
    take2 = c2 < c1
    e1 = None  # every pair evaluated (the usual case): no mask to apply
    if n_done < 2 * k:
        e1 = 2 * np.arange(k) < n_done
        take2 &= 2 * np.arange(k) + 1 < n_done
    cand = children[0::2].copy()
    np.copyto(cand, children[1::2], where=take2[:, None])
    cand_cost = np.where(take2, c2, c1)
    if not greedy:
        sw.accept(idx, cand, cand_cost, e1, alphas[idx], u[k + 5 * kd:])
        return
    ok = cand_cost <= sw.cost[idx]
    if e1 is not None:
        ok &= e1
    acc = idx[ok]
    sw.X[acc] = cand[ok]
    sw.cost[acc] = cand_cost[ok]
    sw.A[acc] = loudness_update(sw.A[acc], alphas[idx][ok])
    sw.r[acc] = pulse_rate(sw.r0, sw.gamma, sw.t)


class _OwnBest:
    """The evaluator as a restarted swarm sees it: the run's budget, its own best point.

    A swarm pulls every bat toward ``ev.best_x`` (eqs. 43, 44, 48). After a restart the new
    swarm must search on its own instead of collapsing onto the basin the run already
    found, so ``best_x`` is the best point this swarm (and its polish) evaluated, while
    evaluations, the budget and ``best_cost`` (the history's) stay the run's.
    """

    def __init__(self, ev: Evaluator):
        self.ev = ev
        self.low, self.high = ev.low, ev.high
        self.best_x = (ev.low + ev.high) / 2.0
        self.own_cost = math.inf
        self.has_own = False

    @property
    def nfev(self) -> int:
        return self.ev.nfev

    @property
    def remaining(self) -> int:
        return self.ev.remaining

    @property
    def best_cost(self) -> float:
        return self.ev.best_cost

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, int]:
        cost, n = self.ev.evaluate(X)
        if n:
            i = int(cost[:n].argmin())
            if cost[i] < self.own_cost or not self.has_own:
                self.has_own = True
                self.own_cost = float(cost[i])
                self.best_x = np.asarray(X[i], dtype=float).copy()
        return cost, n


def _samba_restarts(ev: Evaluator, rng: np.random.Generator, params: BatParameters,
                    population: int, x0: np.ndarray | None, max_iter: int | None,
                    callback: Callback | None, *, alpha_schedule: str, prob_floor: float,
                    walk: str, velocity: str, greedy: bool, polish: float,
                    memory: int, whiten: bool = False, es: bool = False,
                    es_rounds: bool = False, separable: bool = False) -> OptimizeResult:
    """SAMBA with IPOP-style restarts: swarm, polish, then a new swarm of twice the bats.

    Each round k: a fresh swarm of ``N_k = 2^k N`` bats (positions uniform in the box,
    loudness, pulse rate and Pr reset; the first one gets ``x0``) runs the paper's
    iteration on the round's budget minus a ``polish`` share of it, and stops early when
    it stalls (:func:`_stalled`); then L-BFGS-B polishes the swarm's own best point with
    everything left and stops when it converges (see :mod:`._polish`). Whatever is left
    starts round k + 1. The run's best is kept across rounds.
    """
    max_evals = ev.max_evals
    dim = ev.low.size
    hist = History()
    nit = 0
    n_polish = 0
    rounds = 0
    n = population
    result_sw: Any = None
    stopped = False
    message = "maximum number of function evaluations reached"
    while ev.remaining > 0 and not stopped:
        start = ev.remaining
        reserve = int(round(polish * start))
        if reserve < 3 * (dim + 1) or start - reserve < n:
            reserve = 0
        ev.max_evals = max_evals - reserve
        view = ev if rounds == 0 else _OwnBest(ev)
        sw = _Swarm(view, rng, n, params, x0 if rounds == 0 else None)  # type: ignore[arg-type]
        sw.walk, sw.velocity = walk, velocity
        result_sw = sw
        rounds += 1
        probs = np.array([0.5, 0.5])
        if rounds > 1:
            nit += 1  # a new swarm's initial population counts as an iteration
        hist.record(sw, probs)
        weights = rank_weights(n)
        own_best = [float(sw.cost.min())]
        while ev.remaining > 0:
            if max_iter is not None and nit >= max_iter:
                message = "maximum number of iterations reached"
                break
            sw.t += 1
            nit += 1
            mod1, alphas = _roulette(sw, probs, alpha_schedule)
            sw.bat_move(alphas)
            idx = np.flatnonzero(mod1)
            if idx.size and ev.remaining > 0:
                _modification_1(sw, idx, _partners(rng, idx, n), alphas, greedy)
            probs = _update_probabilities(probs, mod1, sw.cost, prob_floor, weights)
            hist.record(sw, probs)
            if callback is not None and callback(_result(ev, hist, nit, "in progress", True)):
                stopped = True
                break
            own_best.append(float(sw.cost.min()))
            if _stalled(sw, own_best):
                break
        if stopped:
            message = "stopped by the callback (it returned True)"
            break
        ev.max_evals = max_evals if max_iter is None else min(max_evals, ev.nfev + reserve)
        if polish > 0 and ev.remaining >= 3 * (dim + 1):
            before = ev.nfev
            progress = _RoundProgress(sw, ev, hist, probs, callback, nit)
            # a coordinate search's point (module _separable) goes straight to the polish;
            # otherwise the large-population strategy may go first (module _ipop)
            searched = separable and rounds == 1 and _separable_search(ev, progress)
            if not progress.stopped:
                if es_rounds and not searched:
                    _round_es_phase(sw, ev, progress, rounds - 1, memory, whiten, es)
                else:
                    _round_polish(sw, ev, progress, memory, whiten, es)
            stopped, nit = progress.stopped, progress.nit
            n_polish += ev.nfev - before
            if stopped:
                message = "stopped by the callback (it returned True)"
                break
        if max_iter is not None:
            break
        n = 2 * n
    if hist.rows["best"][-1] != ev.best_cost:  # evaluations after the last entry
        nit += 1
        hist.record(result_sw, np.array([hist.rows["pr1"][-1], hist.rows["pr2"][-1]]))
    summary = (f"{rounds} swarm round(s) of {population} to {result_sw.n} bats, "
               f"L-BFGS-B polish {n_polish} evaluations")
    return replace(_result(ev, hist, nit, f"{message} ({summary})", not stopped),
                   polish_nfev=n_polish)


class _RoundProgress:
    """A round's local phase as the run sees it: each of its iterations counts in ``nit``,
    gets a history entry and asks the callback whether to stop (``stopped``); the instance
    is the ``on_iteration`` of the polish and the strategies."""

    def __init__(self, sw: _Swarm, ev: Evaluator, hist: History, probs: np.ndarray,
                 callback: Callback | None, nit: int):
        self.sw, self.ev, self.hist, self.probs, self.callback = sw, ev, hist, probs, callback
        self.nit = nit
        self.stopped = False

    def __call__(self) -> bool:
        self.nit += 1
        self.hist.record(self.sw, self.probs)
        if self.callback is not None and self.callback(
                _result(self.ev, self.hist, self.nit, "in progress", True)) is True:
            self.stopped = True
        return self.stopped


def _round_polish(sw: _Swarm, ev: Evaluator, progress: _RoundProgress, memory: int,
                  whiten: bool = False, es: bool = False) -> None:
    """Polish a round's best point (the swarm's own).

    ``whiten``: the forward phase, then, if the point is the run's best, the whitened
    end-game (:mod:`._whitened`; a round that ended in a worse basin does not pay for its
    Hessians), then the central and refinement phases from the best point."""
    def stopped() -> bool:
        return progress.stopped

    x0 = sw.ev.best_x.copy()
    if not whiten:
        polish_lbfgsb(sw.ev, x0, progress, maxcor=memory,  # type: ignore[arg-type]
                      refine=ROUND_POLISH_REFINE)
        return
    watch = KinkWatch(sw.ev)  # type: ignore[arg-type]
    polish_lbfgsb(sw.ev, x0, watch.wrap(progress) if es else progress,  # type: ignore[arg-type]
                  maxcor=memory, central=False)
    if es and not stopped() and watch.fired() and _holds_run_best(sw.ev, ev):
        _kink_es(sw, ev, progress, stopped)
    if not stopped() and _holds_run_best(sw.ev, ev):
        end = whitened_cycles(sw.ev, sw.ev.best_x.copy(), progress,  # type: ignore[arg-type]
                              maxcor=memory)
        if es and not stopped() and end.reason == "plateau":
            _round_es(sw, ev, progress, stopped)
    if not stopped():
        polish_lbfgsb(sw.ev, sw.ev.best_x.copy(), progress,  # type: ignore[arg-type]
                      maxcor=memory, refine=ROUND_POLISH_REFINE, forward=False)


def _round_es_phase(sw: _Swarm, ev: Evaluator, progress: _RoundProgress, k: int,
                    memory: int, whiten: bool, es: bool) -> None:
    """Round k's local phase with ``es_rounds``: where the rugged test fires
    (:func:`._ipop.is_rugged`), the large-population strategy from the swarm
    (:func:`._ipop.es_round`) and then the round polish; elsewhere the polish alone."""
    if worth_testing(sw.ev.remaining, k, sw.dim) and is_rugged(sw.ev, sw.X, sw.cost):
        es_round(sw.ev, sw.X, sw.cost, k, sw.rng, progress)
        if progress.stopped or ev.remaining < 3 * (ev.low.size + 1):
            return
    _round_polish(sw, ev, progress, memory, whiten, es)


def _separable_search(ev: Evaluator, progress: _RoundProgress) -> bool:
    """The first round's separability test at the run's best and, where it passes, the
    coordinate-wise search (:mod:`._separable`); whether the search ran. Only where the
    budget pays for the test, the search and :data:`SEPARABLE_POLISH_GRADIENTS` central
    gradients of the polish after it, so a short run (reproduce's Step 3) is not spent on
    it."""
    dim = ev.low.size
    need = (separability_test_cost(dim) + coordinate_search_cost(dim)
            + SEPARABLE_POLISH_GRADIENTS * (2 * dim + 1))
    if ev.remaining < need:
        return False
    if not is_separable(ev, ev.best_x.copy()):
        return False
    return coordinate_search(ev, ev.best_x.copy(), progress) is not None


def _round_es(sw: _Swarm, ev: Evaluator, on_iteration: Callable[[], bool],
              stopped: Callable[[], bool]) -> None:
    """The evolution strategy of :mod:`._es` where the whitened end-game stopped on a
    plateau (nothing to whiten by; module docstring, 7.): in box units with step
    :data:`ES_PLATEAU_SIGMA` and :data:`ES_PLATEAU_POP_FACTOR` times CMA-ES's population,
    restarted (:func:`_es_restarts`) until the budget ends: the swarm's restarts had not
    left the plateaus of bbob's step ellipsoid f7."""
    lam = ES_PLATEAU_POP_FACTOR * (4 + int(3 * math.log(sw.dim)))
    _es_restarts(sw, ev, on_iteration, stopped, ES_PLATEAU_SIGMA, lam, runs=None)


def _kink_es(sw: _Swarm, ev: Evaluator, on_iteration: Callable[[], bool],
             stopped: Callable[[], bool]) -> None:
    """The evolution strategy of :mod:`._es` where the forward phase stuck at a kink
    (:class:`~._es.KinkWatch`): in box units with step :data:`ES_KINK_SIGMA` and CMA-ES's
    population, then :data:`ES_KINK_RESTARTS` restarts (:func:`_es_restarts`); the
    whitened end-game and the central phases go on from its best point (bbob's attractive
    sector f6, 15 runs, medians: 5-D 3.1e-8 -> 4.6e-13, 10-D 2.9e-6 -> 1.1e-12; 20-D, 3
    runs, 0.027 -> 4.3e-10; the restart is for Katsuura f23 and Weierstrass f16, where the
    watch fires too: docs/optimizers.md)."""
    lam = 4 + int(3 * math.log(sw.dim))
    _es_restarts(sw, ev, on_iteration, stopped, ES_KINK_SIGMA, lam, runs=ES_KINK_RESTARTS + 1)


def _es_restarts(sw: _Swarm, ev: Evaluator, on_iteration: Callable[[], bool],
                 stopped: Callable[[], bool], sigma: float, lam: int,
                 runs: int | None) -> None:
    """:func:`._es.polish_es` from the best point with population ``lam`` until it stops
    on its own, then again from the best point with twice the population (IPOP-style,
    locally), for ``runs`` runs (None: no limit); the callback ends it, and so does a
    budget below two generations of the next population."""
    L = np.diag(ev.high - ev.low)
    done = 0
    while True:
        polish_es(sw.ev, sw.ev.best_x.copy(), L, sigma, sw.rng,  # type: ignore[arg-type]
                  on_iteration, popsize=lam)
        done += 1
        lam *= 2
        if stopped() or (runs is not None and done >= runs) or sw.ev.remaining < 2 * lam:
            return


def _holds_run_best(view: Evaluator | _OwnBest, ev: Evaluator) -> bool:
    """Whether a round's own best point is the run's best (the first round's always is)."""
    return view is ev or (isinstance(view, _OwnBest) and view.own_cost <= ev.best_cost)


def _stalled(sw: _Swarm, own_best: list[float]) -> bool:
    """A swarm stalls when its best has not improved in ``10 + 30 dim / N`` iterations."""
    patience = 10 + math.ceil(30 * sw.dim / sw.n)
    if len(own_best) <= patience:
        return False
    return own_best[-1] >= own_best[-1 - patience]


def _result(ev: Evaluator, hist: History, nit: int, message: str,
            success: bool) -> OptimizeResult:
    return OptimizeResult(
        x=ev.best_x.copy(), fun=ev.best_raw, nfev=ev.nfev, nit=nit, message=message,
        success=success,
        best_history=np.array(hist.rows["best"]),
        loudness_history=np.array(hist.rows["A"]),
        pulse_rate_history=np.array(hist.rows["r"]),
        pr1_history=np.array(hist.rows["pr1"]),
        pr2_history=np.array(hist.rows["pr2"]),
    )
