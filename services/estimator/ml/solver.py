"""ml's refine: a Levenberg-Marquardt minimiser of the Huber cost for a small parameter vector (5) and many residuals.

Replaces scipy's least_squares(trf, loss="huber"), whose per-iteration work (an SVD of the M x 5 Jacobian, the loss's
rescaling of J, Python overhead) cost more than the model's own residuals and Jacobian (issue 14's profile). Here
each iteration is one evaluation and a 5 x 5 solve: the Huber weights w_i (1 inside f_scale, f_scale / |e_i|
outside) give the IRLS normal equations (J' W J + lam diag(J' W J)) step = -J' W e, a step is kept only when it
lowers the cost (lam / 10, else lam x 10 and retry). The cost is scipy's, so costs compare as before:
0.5 sum rho(e), rho(e) = e^2 inside f_scale and 2 f_scale |e| - f_scale^2 outside. Pure; deterministic.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rssiloc.services.estimator.ml.problem import Array

FTOL = 1e-10  # relative cost change that ends the fit: tighter than scipy's 1e-8, as each iteration is cheap
XTOL = 1e-9  # relative step that ends the fit
LAM0 = 1e-4  # the first damping, relative to diag(J' W J): a start from the grid is usually in the basin


def huber_cost(e: Array, f_scale: float) -> float:
    """0.5 sum rho(e) (scipy's least_squares cost for loss="huber")."""
    a = np.abs(e)
    return 0.5 * float(np.sum(np.where(a <= f_scale, e * e, 2.0 * f_scale * a - f_scale * f_scale)))


def huber_lm(fun: Callable[[Array], tuple[Array, Array]], x0: Array, f_scale: float,
             max_nfev: int = 200, ftol: float = FTOL) -> tuple[Array, float, int]:
    """Minimise huber_cost(fun(x)[0]) from x0; fun gives residuals (R,) and Jacobian (R, P); ftol: the relative
    cost change that ends it. (x, cost, evaluations)."""
    x = np.asarray(x0, dtype=float).copy()
    e, j = fun(x)
    cost = huber_cost(e, f_scale)
    nfev, lam = 1, LAM0
    while nfev < max_nfev and np.isfinite(cost):
        a = np.abs(e)
        w = np.where(a <= f_scale, 1.0, f_scale / np.maximum(a, 1e-300))
        jw = j * w[:, None]
        h = j.T @ jw
        g = jw.T @ e
        d = np.maximum(np.diag(h), 1e-12)
        done = False
        while nfev < max_nfev:
            try:
                step = -np.linalg.solve(h + lam * np.diag(d), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            xn = x + step
            en, jn = fun(xn)
            nfev += 1
            cn = huber_cost(en, f_scale)
            if np.isfinite(cn) and cn <= cost:
                small_f = cost - cn <= ftol * cost
                small_x = float(np.linalg.norm(step)) <= XTOL * (XTOL + float(np.linalg.norm(x)))
                x, e, j, cost = xn, en, jn, cn
                lam = max(lam * 0.1, 1e-12)
                done = small_f or small_x
                break
            lam *= 10.0
            if lam > 1e12:  # no descent along any damped step: a minimum to working precision
                done = True
                break
        if done:
            break
    return x, cost, nfev
