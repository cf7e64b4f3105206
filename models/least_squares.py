"""Batched bounded nonlinear least squares: damped Newton (Levenberg-Marquardt).

Many small problems at once, one per pixel, with no Python loop per pixel: the loop runs
over iterations with per-pixel damping and convergence masks, and pixels that converge
leave the working set. `models.model_fit` fits reflectance models with it; the problem
is given as a callable that returns the weighted residuals, their Jacobian and the
second-order term of the Hessian at a batch of parameter vectors.

Offers
------
- `damped_newton`: minimise |r(x)|^2 per pixel within box bounds, with the exact Hessian
  (J^t J + S, falling back to Gauss-Newton where it is indefinite), Marquardt's diagonal
  scaling, an active set for the bounds and steps shortened to reach them.
- `box_least_squares`: the two-variable convex quadratic c^t G c - 2 h^t c minimised over
  a box, per pixel, in closed form (variable projection's amplitudes).
- `quadratic`: that quadratic's value.

References: K. Madsen, H. B. Nielsen and O. Tingleff, "Methods for non-linear least
squares problems", DTU 2004 (damping updates); D. P. Bertsekas, "Projected Newton
methods for optimization problems with simple constraints", SIAM J. Control Optim. 20(2),
1982 (the active set).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Residuals", "box_least_squares", "damped_newton", "quadratic"]

FloatArray = NDArray[np.float64]

Residuals = Callable[
    [FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray, FloatArray, FloatArray]
]
"""``residuals(x, v, w) -> (r, J, f, S)`` at parameters x (Q, P) for data v and weights w
(P, m): the weighted residual r (P, m), its Jacobian dr/dx up to sign, i.e. the weighted
model Jacobian (Q, P, m), the cost f = |r|^2 (P,) and the second-order term of the
Hessian S = -sum_i r_i d2(model_i)/dx2, weighted (Q, Q, P), so that the Hessian of f / 2
is J^t J + S."""

_FTOL = 1e-10  # relative cost change of a step below which a pixel has converged
_XTOL = 1e-10  # step (relative to 1 + |x|) below which it has converged
_LAMBDA_START = 1e-5
_LAMBDA_UP = 6.0
_LAMBDA_DOWN = 1.0 / 5.0
_LAMBDA_MAX = 1e14
_LAMBDA_SETTLED = 1e-2  # damping below which the step's predicted gain is trusted
_EXACT_FIT = 1e-28  # squared residual relative to |W v|^2 that is an exact fit
_DIAG_FLOOR = 1e-12  # Marquardt scaling floor, relative to the largest diagonal entry


def damped_newton(
    residuals: Residuals,
    v: FloatArray,
    w: FloatArray,
    x: FloatArray,
    low: FloatArray,
    high: FloatArray,
    fixed: NDArray[np.bool_],
    max_iterations: int,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Bounded, batched damped Newton (Levenberg-Marquardt) on r = W (v - model).

    Each step solves (J^t J + S + lambda D) dx = J^t r with the exact Hessian
    (analytic second derivatives); where that matrix is not positive definite the
    Gauss-Newton matrix J^t J + lambda D is used instead. Plain Gauss-Newton converges
    only linearly (and oscillates) along weakly determined valleys (the lobe widths of
    noisy pixels); Newton converges quadratically there. D is Marquardt's diagonal
    scaling; lambda is adapted per pixel; a parameter at a bound whose descent
    direction (or step) points outwards is frozen for the step, and a step that would
    leave the bounds is shortened to reach them.

    Parameters
    ----------
    residuals : Residuals
        The problem: ``residuals(x, v, w) -> (r, J, f, S)``.
    v, w : (P, m) ndarray
        The data of every pixel and its residual weights, passed to `residuals`.
    x : (Q, P) ndarray
        Starting parameters, inside the bounds.
    low, high : (Q,) ndarray
        Closed bounds of every parameter.
    fixed : (Q,) ndarray of bool
        Parameters that do not move (``low == high``).
    max_iterations : int
        Iteration limit.

    Returns
    -------
    x : (Q, P) ndarray
        The parameters reached.
    cost : (P,) ndarray
        The weighted cost |r|^2 there.
    converged : (P,) ndarray of bool
        Whether each pixel met a convergence criterion.

    Examples
    --------
    Fit ``v = x_0 + x_1 t`` to two pixels of three values each (a linear problem: one
    step):

    >>> t = np.array([0.0, 1.0, 2.0])
    >>> def line(x, v, w):
    ...     J = np.broadcast_to(np.stack([np.ones(3), t])[:, None, :], (2, x.shape[1], 3))
    ...     r = w * (v - x[0][:, None] - x[1][:, None] * t)
    ...     return r, J * w, np.einsum("pm,pm->p", r, r), np.zeros((2, 2, x.shape[1]))
    >>> v = np.array([[1.0, 3.0, 5.0], [0.0, 0.5, 1.0]])
    >>> x, cost, converged = damped_newton(
    ...     line, v, np.ones_like(v), np.zeros((2, 2)), np.array([-9.0, -9.0]),
    ...     np.array([9.0, 9.0]), np.zeros(2, dtype=bool), 50)
    >>> np.round(x, 6).tolist(), bool(converged.all())
    ([[1.0, 0.0], [2.0, 0.5]], True)
    """
    x = np.array(x, dtype=np.float64, copy=True)
    low, high = np.asarray(low)[:, None], np.asarray(high)[:, None]
    fixed = np.asarray(fixed, dtype=bool)[:, None]
    r, J, cost, S = residuals(x, v, w)
    wv = w * v
    v2 = np.einsum("pm,pm->p", wv, wv)
    exact = cost <= _EXACT_FIT * v2
    converged = exact.copy()
    active = np.flatnonzero(~exact)
    state = _State(
        x[:, active],
        r[active],
        J[:, active],
        cost[active],
        S[..., active],
        v[active],
        w[active],
        v2[active],
        np.full(active.size, _LAMBDA_START),
    )

    def retire(done: np.ndarray, converged_now: bool) -> None:
        nonlocal active
        finished = active[done]
        x[:, finished] = state.x[:, done]
        cost[finished] = state.f[done]
        converged[finished] = converged_now
        active = active[~done]
        state.keep(~done)

    for _ in range(max_iterations):
        if active.size == 0:
            break
        step, settled = _projected_step(state, fixed, low, high)
        if np.any(settled):
            step = step[:, ~settled]
            retire(settled, True)
            if active.size == 0:
                break
        x_new, full = _step_to_bounds(state.x, step, low, high)
        r_new, J_new, f_new, S_new = residuals(x_new, state.v, state.w)
        accept = f_new < state.f
        done = _finished(state, x_new, f_new, full)
        state.update(accept, x_new, r_new, J_new, f_new, S_new)
        if np.any(done):
            retire(done, True)
    x[:, active] = state.x
    cost[active] = state.f
    return x, cost, converged


def _projected_step(
    state: _State, fixed: NDArray[np.bool_], low: FloatArray, high: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The damped Newton step of every active pixel, and which pixels are settled.

    A parameter on a bound whose descent direction points outwards is frozen; so is one
    that the step would push outwards, and the step is solved again (projected Newton:
    clipping it instead would spoil the other parameters' steps, which assumed it moves).
    A pixel is settled when it is stationary, or when a lightly damped step cannot gain
    anything measurable: finished without another evaluation.
    """
    g = np.einsum("qpm,pm->qp", state.J, state.r)  # descent direction J^t r
    JTJ = _gram(state.J)
    frozen = fixed | ((state.x <= low) & (g < 0)) | ((state.x >= high) & (g > 0))
    g[frozen] = 0.0
    diag = np.diagonal(JTJ, axis1=0, axis2=1).T.copy()  # (Q, P)
    diag = np.maximum(diag, _DIAG_FLOOR * diag.max(axis=0) + 1e-300)
    hessian = JTJ + state.S
    step = _step(hessian, JTJ, diag, state.lam, frozen, g)
    outward = ((state.x <= low) & (step < 0)) | ((state.x >= high) & (step > 0))
    if np.any(outward):
        frozen |= outward
        g[frozen] = 0.0
        step = _step(hessian, JTJ, diag, state.lam, frozen, g)
    predicted = np.einsum("qp,qp->p", g, step)
    settled = ~np.any(g != 0.0, axis=0) | (
        (state.lam <= _LAMBDA_SETTLED) & (predicted <= _FTOL * state.f)
    )
    return step, settled


def _finished(
    state: _State, x_new: FloatArray, f_new: FloatArray, full: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """Pixels done after a step: the cost stalls or is exact, the step is tiny (and no
    bound cut it short), or the damping has run away."""
    moved = np.max(np.abs(x_new - state.x) / (1.0 + np.abs(state.x)), axis=0)
    return (
        (np.abs(state.f - f_new) <= _FTOL * state.f)
        | (f_new <= _EXACT_FIT * state.v2)
        | (full & (moved <= _XTOL))
        | (state.lam >= _LAMBDA_MAX)
    )


def _step(
    hessian: FloatArray,
    JTJ: FloatArray,
    diag: FloatArray,
    lam: FloatArray,
    frozen: np.ndarray,
    g: FloatArray,
) -> FloatArray:
    """The damped Newton step (Q, P); Gauss-Newton where the Hessian is indefinite."""
    step, definite = _solve_spd(_damped(hessian, diag, lam, frozen), g)
    if not np.all(definite):
        gauss_newton, _ = _solve_spd(_damped(JTJ, diag, lam, frozen), g)
        step = np.where(definite, step, gauss_newton)
    return step


@dataclass
class _State:
    """The working set of `damped_newton`, P active pixels.

    Attributes
    ----------
    x : (Q, P) ndarray
        Internal parameters.
    r : (P, m) ndarray
        Weighted residuals W (v - model).
    J : (Q, P, m) ndarray
        Weighted model Jacobian.
    f : (P,) ndarray
        Cost |r|^2.
    S : (Q, Q, P) ndarray
        Second-order term of the Hessian.
    v, w : (P, m) ndarray
        Pixel vectors and their residual weights.
    v2 : (P,) ndarray
        |W v|^2.
    lam : (P,) ndarray
        Levenberg-Marquardt damping.
    """

    x: FloatArray
    r: FloatArray
    J: FloatArray
    f: FloatArray
    S: FloatArray
    v: FloatArray
    w: FloatArray
    v2: FloatArray
    lam: FloatArray

    def keep(self, keep: np.ndarray) -> None:
        """Keep only the pixels where ``keep`` (P,) is True."""
        self.x, self.J, self.S = self.x[:, keep], self.J[:, keep], self.S[..., keep]
        self.r, self.f, self.lam = self.r[keep], self.f[keep], self.lam[keep]
        self.v, self.w, self.v2 = self.v[keep], self.w[keep], self.v2[keep]

    def update(
        self,
        accept: np.ndarray,
        x: FloatArray,
        r: FloatArray,
        J: FloatArray,
        f: FloatArray,
        S: FloatArray,
    ) -> None:
        """Take the trial point where it is accepted; adapt the damping."""
        self.x = np.where(accept, x, self.x)
        self.r = np.where(accept[:, None], r, self.r)
        self.J = np.where(accept[None, :, None], J, self.J)
        self.S = np.where(accept, S, self.S)
        self.f = np.where(accept, f, self.f)
        self.lam = np.where(
            accept, np.maximum(self.lam * _LAMBDA_DOWN, 1e-15), self.lam * _LAMBDA_UP
        )


def _step_to_bounds(
    x: FloatArray, step: FloatArray, low: FloatArray, high: FloatArray
) -> tuple[FloatArray, np.ndarray]:
    """x + t step (Q, P) with the largest t <= 1 that keeps every parameter in its bounds,
    and whether t = 1 (P,).

    Shortening the whole step keeps its direction (a descent direction); clipping the
    parameters that cross a bound one by one would not, and the correlated parameters'
    steps would then overshoot. The parameter that blocks the step lands exactly on its
    bound, where the next iteration's active set can freeze it.
    """
    room = np.where(step > 0, high - x, low - x)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(step != 0, room / step, np.inf)
    t = np.minimum(ratio.min(axis=0), 1.0)
    x_new = x + t * step
    blocking = (ratio <= t) & (t < 1.0)
    x_new = np.where(blocking, np.where(step > 0, high, low), x_new)
    return np.clip(x_new, low, high), t >= 1.0


def _damped(
    hessian: FloatArray, diag: FloatArray, lam: FloatArray, frozen: np.ndarray
) -> FloatArray:
    """hessian + lambda diag(D) (Q, Q, P), with the rows and columns of frozen
    parameters replaced by the identity's (their step is zero)."""
    system = np.where(frozen[None, :, :] | frozen[:, None, :], 0.0, hessian)
    for q in range(system.shape[0]):
        system[q, q] += np.where(frozen[q], 1.0, lam * diag[q])
    return system


def quadratic(
    c1: FloatArray,
    c2: FloatArray,
    G11: FloatArray,
    G12: FloatArray,
    G22: FloatArray,
    h1: FloatArray,
    h2: FloatArray,
) -> FloatArray:
    """c^t G c - 2 h^t c for c = (c1, c2): the squared residual less |W v|^2.

    Examples
    --------
    >>> quadratic(1.0, 0.25, 1.0, 0.0, 1.0, 2.0, 0.25)
    -3.0625
    """
    return c1 * (G11 * c1 + 2.0 * G12 * c2 - 2.0 * h1) + c2 * (G22 * c2 - 2.0 * h2)


def box_least_squares(
    G11: FloatArray,
    G12: FloatArray,
    G22: FloatArray,
    h1: FloatArray,
    h2: FloatArray,
    low: FloatArray,
    high: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Minimise c^t G c - 2 h^t c over the box [low, high] of (c1, c2), per pixel (P,).

    A convex two-variable quadratic: its interior minimum when that is feasible, else the
    best of the minima on the four edges of the box.

    Examples
    --------
    >>> G11, G12, G22 = np.array([1.0]), np.array([0.0]), np.array([1.0])
    >>> h1, h2 = np.array([2.0]), np.array([0.25])
    >>> box_least_squares(G11, G12, G22, h1, h2, np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    (array([1.]), array([0.25]))
    """
    lo1, lo2, hi1, hi2 = low[0], low[1], high[0], high[1]

    def cost(c1: FloatArray, c2: FloatArray) -> FloatArray:
        return quadratic(c1, c2, G11, G12, G22, h1, h2)

    det = G11 * G22 - G12 * G12
    regular = det > 1e-12 * G11 * G22
    safe_det = np.where(regular, det, 1.0)
    c1 = (G22 * h1 - G12 * h2) / safe_det
    c2 = (G11 * h2 - G12 * h1) / safe_det
    inside = regular & (c1 >= lo1) & (c1 <= hi1) & (c2 >= lo2) & (c2 <= hi2)
    best = np.where(inside, cost(c1, c2), np.inf)
    best_c1 = np.where(inside, c1, lo1)
    best_c2 = np.where(inside, c2, lo2)
    G11_safe, G22_safe = np.maximum(G11, 1e-300), np.maximum(G22, 1e-300)
    candidates = []
    for edge in (lo1, hi1):
        candidates.append((np.full_like(h1, edge), np.clip((h2 - G12 * edge) / G22_safe, lo2, hi2)))
    for edge in (lo2, hi2):
        candidates.append((np.clip((h1 - G12 * edge) / G11_safe, lo1, hi1), np.full_like(h1, edge)))
    for e1, e2 in candidates:
        candidate = cost(e1, e2)
        better = candidate < best
        best = np.where(better, candidate, best)
        best_c1 = np.where(better, e1, best_c1)
        best_c2 = np.where(better, e2, best_c2)
    return best_c1, best_c2


def _gram(J: FloatArray) -> FloatArray:
    """J^t J per pixel: J (Q, P, m) -> (Q, Q, P)."""
    Q = J.shape[0]
    out = np.empty((Q, Q, J.shape[1]))
    for q in range(Q):
        for s in range(q, Q):
            out[q, s] = out[s, q] = np.einsum("pm,pm->p", J[q], J[s])
    return out


def _solve_spd(system: FloatArray, rhs: FloatArray) -> tuple[FloatArray, np.ndarray]:
    """Solve small symmetric systems per pixel by Cholesky.

    system (Q, Q, P), rhs (Q, P) -> solution (Q, P) and a (P,) mask of the pixels whose
    matrix is positive definite (elsewhere the solution is not meaningful). Q is the
    number of parameters (3 or 4), so the loops are over matrix entries, vectorised over
    pixels.
    """
    Q = system.shape[0]
    L: list[list[FloatArray]] = [[] for _ in range(Q)]  # lower triangle, row by row
    definite = np.ones(system.shape[2], dtype=bool)
    for j in range(Q):
        pivot = system[j, j].copy()
        for k in range(j):
            pivot -= L[j][k] * L[j][k]
        definite &= pivot > 1e-13 * np.abs(system[j, j])
        L[j].append(np.sqrt(np.where(definite, pivot, 1.0)))
        for i in range(j + 1, Q):
            entry = system[i, j].copy()
            for k in range(j):
                entry -= L[i][k] * L[j][k]
            L[i].append(entry / L[j][j])
    y: list[FloatArray] = []
    for i in range(Q):
        value = rhs[i].copy()
        for k in range(i):
            value -= L[i][k] * y[k]
        y.append(value / L[i][i])
    x = np.empty_like(rhs)
    for i in reversed(range(Q)):
        value = y[i].copy()
        for k in range(i + 1, Q):
            value -= L[k][i] * x[k]
        x[i] = value / L[i][i]
    return x, definite
