"""Test helper: gains of the defaults before they were stiffened, for tests whose point is not
the defaults (engine agreement, stops, the posture) on arms pushed onto their limits."""

import numpy as np

import taskspace_fsmc as tf


def moderate_gains(estimate, q0, dt=1e-3):
    """The gains of the defaults before they were stiffened (lam 20 1/s, A = 20 1/s (D +
    0.25 diag(mean d)), K = 10 m/s^2 d / rho + 0.2 |G| + 5 N): the engines' agreement is the
    point here, and today's stiffer defaults diverge on this deliberately saturated arm (an
    open point of the limits issue)."""
    terms = estimate.evaluate(np.asarray(q0, dtype=float), np.zeros(estimate.nv))
    D = terms.D_x
    d = np.abs(np.diag(D))

    def fastest(K):
        return float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(D, np.diag(K))))))

    rho = max(1.0, fastest(d))
    A = 20.0 * (D + 0.25 * np.diag(np.full(len(d), np.mean(d))))
    K = 10.0 * d / rho + 0.2 * np.abs(terms.H_x) + 5.0
    gamma = max(0.05, 4.0 * dt * fastest(K))
    return tf.FSMCGains(lam=np.full(len(d), 20.0), K=K, A=A, gamma1=gamma, gamma2=gamma)
