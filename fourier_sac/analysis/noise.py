"""Reward-noise sensitivity of the projected fixed points (Appendix C, "Noise in rewards").

The projected fixed point is affine in the reward: ``M(G) omega = Phi^T N (r - discount P_pi
Omega)`` and the entropy term does not depend on ``r``, so a reward perturbation ``eps``
(``(S, A)``) moves the fixed point by

    Delta omega = J eps,    J = M(G)^{-1} Phi^T N,

whatever the temperature. For zero-mean noise with covariance ``Sigma`` the expected squared
error of any linear readout ``E`` of the coefficients is ``tr(E J Sigma J^T E^T)``: exact,
no sampling needed.

**Noise model.** ``eps`` is Gaussian, independent across states, and correlated along the
action axis with the stationary Ornstein-Uhlenbeck covariance
``exp(-|x_a - x_b| / length)`` on the grid coordinates (the wrapped distance on a periodic
grid), optionally plus ``white * I`` (:func:`ou_covariance`). Over state-actions ``Sigma`` is
block diagonal with this ``A x A`` block in every state. The paper's claim is that the
band-limited target keeps such self-correlated noise out of the low-frequency coefficients.

**Gains** (:class:`NoiseGain`), for the covariance as given (per unit noise variance when
``white = 0``, since the OU block has unit diagonal; gains are linear in ``Sigma``):

* ``omega_low = E sum_s |Delta omega^L_s|^2`` and ``omega_high = E sum_s |Delta omega^H_s|^2``
  (plain sums over states and coefficients, the ``|.|^2`` of the paper's eqs.
  errorinwl_bl / errorinwl_classic);
* ``q = E sum_{s,a} nbar(s, a) Delta q(s, a)^2``, the squared ``N``-norm of the critic
  error with the density normalised, ``nbar = n / sum(n)``;
* ``value = E sum_s d(s) Delta v(s)^2`` for the value the actor sees,
  ``v(s) = E_{a ~ pi}[q(s, a)]``, with ``d(s) = sum_a nbar(s, a)``.

**Structured route** (no ``SA x SA`` matrix). Eliminating ``omega`` as in
:mod:`fourier_sac.fixed_point` gives, with ``D_s = V_s^{-1} phi^T diag(n_s)``,
``w_s = n_s * (phi V_s^{-1} m_s)`` and ``R = (I - discount P_G)^{-1}`` (``P_G`` the
next-state map of projected value iteration, ``ProjectedSystem.chain``)::

    Delta omega_s = D_s eps_s + discount D_s P_s v,   v = R z,   z_t = w_t . eps_t,

so for a readout row ``e`` of state ``s`` (``ed = e D_s``, ``B = D P`` from one pass over
the transitions, ``sigma_t = w_t^T Sigma_t w_t``)::

    E (e . Delta omega_s)^2 = ed Sigma_s ed^T + 2 discount (ed Sigma_s w_s) (ed P_s R e_s)
                              + discount^2 sum_t sigma_t (ed P_s R e_t)^2.

The quantities ``ed P_s R e_s`` and ``Z[row, t] = sum_s (ed P_s R e_t)^2`` do not depend on
``Sigma``: they cost ``S`` solves with ``I - discount P_G`` (the columns of ``R`` in
blocks, by one dense LU for small ``S``, BiCGSTAB column by column above, on several
threads if asked)
and are reused across covariances, so a sweep over correlation lengths costs one
such pass per target. The **dense route** forms ``J = M^{-1} Phi^T N`` from
:func:`~fourier_sac.fixed_point.projected_blocks` (small problems), an independent check.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .._lazy import pandas as pd
from .._limits import NOISE_CHUNK_ELEMENTS, NOISE_DENSE_SA_MAX, NOISE_SOLVE_COLUMNS
from .._linalg import SingularSystemError
from .._repr import number, one_line
from .._validation import (
    as_rng,
    check_action_shape,
    check_covariance,
    check_grid,
    check_int,
    check_real,
    check_temperature,
)
from ..basis import FourierBasis
from ..bellman import soft_value_iteration
from ..errors import ValidationError
from ..fixed_point import ProjectedSystem, solve_fixed_point
from ..mdp import TabularMDP, action_grid
from ..policies import normalized_entropy
from ..targets import Target

__all__ = [
    "ou_covariance",
    "noise_gain",
    "noise_monte_carlo",
    "noise_sweep",
    "noise_temperature_sweep",
    "NoiseGain",
    "NoiseMonteCarlo",
    "GAIN_FIELDS",
]

#: The four gains, in the order of :class:`NoiseGain`'s fields.
GAIN_FIELDS = ("omega_low", "omega_high", "q", "value")


# ----------------------------------------------------------------------- checks
def _check_length(length) -> float:
    """A correlation length: > 0, ``inf`` allowed (noise constant along the actions)."""
    return check_real(length, "length", low=0.0, low_open=True, finite=False)


def _check_white(white) -> float:
    """A white-noise variance: finite and >= 0."""
    return check_real(white, "white", low=0.0)


# ------------------------------------------------------------------ covariance
def ou_covariance(n_actions: int, length: float, *, grid: str = "periodic",
                  white: float = 0.0) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck covariance along the action grid, plus white noise.

    ``C[a, b] = exp(-d(x_a, x_b) / length) + white * [a == b]`` with ``x`` the coordinates of
    :func:`~fourier_sac.mdp.action_grid` in ``[-1, 1]`` and ``d`` the distance on the
    grid's geometry: ``|x_a - x_b|`` on an interval, the wrapped distance
    ``min(|x_a - x_b|, 2 - |x_a - x_b|)`` on the periodic grid (a circle of length 2), on
    which the exponential kernel stays positive definite. The OU part has unit variance, so
    the marginal variance is ``1 + white``. ``length = inf`` gives noise that is constant
    along the actions; ``length -> 0`` gives white noise.

    The covariance is that of one state; noise is independent across states, so over
    state-actions it is block diagonal with this block in every state.

    On a product grid (``n_actions`` a tuple) ``d`` is the sum of the per-axis distances,
    so the kernel is the tensor product of the 1-D kernels (positive definite).

    Parameters
    ----------
    n_actions : int or tuple of int
        Grid size ``A``, or the action shape ``(A_1, ..., A_d)``.
    length : float, > 0
        Correlation length, in the action units of the grid (``[-1, 1]``).
    grid : {"periodic", "interval"}
    white : float, >= 0
        Variance of added white noise.

    Returns
    -------
    (A, A) ndarray

    Raises
    ------
    ValueError
        If ``length <= 0`` or ``white < 0`` (the message names the argument).

    Examples
    --------
    >>> ou_covariance(4, 0.5).round(4)
    array([[1.    , 0.3679, 0.1353, 0.3679],
           [0.3679, 1.    , 0.3679, 0.1353],
           [0.1353, 0.3679, 1.    , 0.3679],
           [0.3679, 0.1353, 0.3679, 1.    ]])
    >>> ou_covariance(3, 1.0, grid="interval", white=0.5)[0]
    array([1.5       , 0.51341712, 0.26359714])
    """
    length = _check_length(length)
    white = _check_white(white)
    check_grid(grid)
    shape = check_action_shape(n_actions, "n_actions")
    x = action_grid(shape, grid).reshape(int(np.prod(shape)), len(shape))
    d = np.abs(x[:, None, :] - x[None, :, :])
    if grid == "periodic":
        d = np.minimum(d, 2.0 - d)
    # the sum of the per-axis distances: exp(-sum_i d_i / length) is the tensor product of
    # the 1-D kernels, positive definite on every product grid
    C = np.exp(-d.sum(axis=-1) / length)
    C[np.diag_indices(C.shape[0])] += white
    return C


def _noise_covariance(mdp: TabularMDP, length, white, covariance) -> np.ndarray:
    if covariance is not None:
        return check_covariance(covariance, mdp.n_states, mdp.n_actions)
    return ou_covariance(mdp.action_shape, length, grid=mdp.grid, white=white)


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class NoiseGain:
    """Exact expected squared errors of a fixed point under reward noise.

    Attributes
    ----------
    omega_low, omega_high : float
        ``E sum_s |Delta omega^L_s|^2``, ``E sum_s |Delta omega^H_s|^2``.
    q : float
        ``E sum_{s,a} nbar(s, a) Delta q(s, a)^2`` (``nbar`` the normalised density).
    value : float
        ``E sum_s d(s) Delta v(s)^2``, ``v(s) = E_{a~pi} q(s, a)``, ``d`` the state
        marginal of ``nbar``.
    target : str
    length : float
        OU correlation length (NaN when an explicit covariance was given).
    white : float
    method : str
        ``"structured"`` or ``"dense"``.
    """

    omega_low: float
    omega_high: float
    q: float
    value: float
    target: str
    length: float
    white: float
    method: str

    def __repr__(self) -> str:
        return one_line(self, target=self.target, omega_low=self.omega_low,
                        omega_high=self.omega_high, q=self.q, value=self.value,
                        length=self.length, white=self.white, method=self.method)

    def as_dict(self) -> dict:
        """The four gains by name."""
        return {f: getattr(self, f) for f in GAIN_FIELDS}


@dataclass(frozen=True)
class NoiseMonteCarlo:
    """Monte-Carlo estimate of the gains of :class:`NoiseGain` with standard errors.

    Attributes
    ----------
    omega_low, omega_high, q, value : float
        Sample means of the per-draw squared errors (same definitions as NoiseGain).
    omega_low_se, omega_high_se, q_se, value_se : float
        Their standard errors (sample std / sqrt(n_samples)).
    n_samples : int
    target : str
    """

    omega_low: float
    omega_high: float
    q: float
    value: float
    omega_low_se: float
    omega_high_se: float
    q_se: float
    value_se: float
    n_samples: int
    target: str

    def __repr__(self) -> str:
        est = [f"{f}={number(getattr(self, f))}+-{number(getattr(self, f + '_se'))}"
               for f in GAIN_FIELDS]
        return one_line(self, f"target={self.target!r}", f"n_samples={self.n_samples}", *est)

    def zscores(self, gain: NoiseGain) -> dict:
        """``(estimate - exact) / se`` for each gain."""
        out = {}
        for f in GAIN_FIELDS:
            se = getattr(self, f + "_se")
            diff = getattr(self, f) - getattr(gain, f)
            out[f] = diff / se if se > 0 else (0.0 if diff == 0 else np.inf)
        return out


# ---------------------------------------------------------- the linear map
class _NoiseMap:
    """The reward-to-coefficient map ``eps -> Delta omega`` of one projected system.

    Readout rows per state (``R_out = 2K + 1``): the ``K`` coefficients (low then high),
    ``K`` rows ``L_s^T / sqrt(sum n)`` with ``V_s = L_s L_s^T`` (so their squared norm is
    ``sum_a nbar Delta q^2``), and ``sqrt(d_s) pi_s phi`` (the value).
    """

    def __init__(self, system: ProjectedSystem):
        self.system = sys = system
        mdp, basis = sys.mdp, sys.basis
        self.mdp = mdp
        S, A, n_features = mdp.n_states, mdp.n_actions, basis.n_columns
        self.shape = (S, A, n_features)
        phi, n = basis.matrix, sys.n
        self.phi, self.n, self.gamma = phi, n, mdp.discount
        total = float(n.sum())
        self.nbar = n / total
        self.d = self.nbar.sum(axis=1)
        pi = sys.policy
        self.mu = pi @ phi  # (S, K): v(s) = mu_s . omega_s
        self.w = n * (sys.gram_solved @ phi.T)  # (S, A)
        self._lu = None

    # ---------------------------------------------------------------- solves
    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        """``(I - discount P_G)^{-1} rhs`` by the system's solver, under the toolkit's one
        factorisation policy (a block of columns: one dense LU for small ``S``, Krylov one
        column at a time above)."""
        return self.system.solver.solve(rhs)

    # -------------------------------------------------------------- the map
    def apply(self, eps: np.ndarray) -> np.ndarray:
        """``Delta omega = M^{-1} Phi^T N eps`` for reward perturbations ``eps`` (m, S, A)
        -> (m, S, K), by the system's ``apply_m_inv``."""
        c = self.system._project(np.moveaxis(eps, 0, -1))  # (S, K, m)
        return np.moveaxis(self.system.apply_m_inv(c), -1, 0)

    def errors(self, domega: np.ndarray) -> np.ndarray:
        """Per-draw squared errors (m, 4) of ``Delta omega`` (m, S, K), GAIN_FIELDS order."""
        L = self.system.basis.n_low
        dq = domega @ self.phi.T  # (m, S, A)
        dv = np.einsum("sk,msk->ms", self.mu, domega)
        return np.stack([(domega[..., :L] ** 2).sum(axis=(1, 2)),
                         (domega[..., L:] ** 2).sum(axis=(1, 2)),
                         (self.nbar * dq**2).sum(axis=(1, 2)),
                         (self.d * dv**2).sum(axis=1)], axis=1)

    # ---------------------------------------------------------- exact gains
    def _readouts(self) -> np.ndarray:
        """``ed = E_s D_s`` for all readout rows, (S, R_out, A)."""
        sys, phi, n = self.system, self.phi, self.n
        S, A, n_features = self.shape
        chol = sys.gram_factor()[0]  # (K, K, S), V_s = L_s L_s^T
        rhs = phi.T[:, None, :] * n[None, :, :]  # (K, S, A): phi^T diag(n_s)
        # forward substitution: Y = L_s^{-1} phi^T diag(n_s); then D_s = L_s^{-T} Y
        Y = np.empty_like(rhs)
        for i in range(n_features):
            Y[i] = (rhs[i] - np.einsum("js,jsa->sa", chol[i, :i], Y[:i])) / chol[i, i][:, None]
        D = np.empty_like(rhs)
        for i in range(n_features - 1, -1, -1):
            D[i] = (Y[i] - np.einsum("js,jsa->sa", chol[i + 1:, i], D[i + 1:])) \
                / chol[i, i][:, None]
        D = np.transpose(D, (1, 0, 2))  # (S, K, A)
        Yq = np.transpose(Y, (1, 0, 2)) / np.sqrt(n.sum())  # L_s^T D_s = L_s^{-1} phi^T N_s
        val = np.sqrt(self.d)[:, None, None] * np.einsum("sk,ska->sa", self.mu, D)[:, None, :]
        return np.concatenate([D, Yq, val], axis=1)

    def prepare(self, threads: int = 1) -> None:
        """Compute the covariance-independent pieces ``ed``, ``y`` and ``Z`` (S solves),
        on ``threads`` threads (blocks of columns are independent; numpy and scipy's
        sparse products release the GIL)."""
        if hasattr(self, "ed"):
            return
        S = self.shape[0]
        ed = self._readouts()
        R_out = ed.shape[1]
        # B[(r, s), t] = sum_a ed[s, r, a] p(t | s, a), stacked r-major: (R_out * S, S)
        B = self.mdp.state_matrix(np.transpose(ed, (1, 0, 2)))
        y = np.empty((R_out, S))
        Z = np.empty((R_out, S))
        # columns of (I - discount P_G)^{-1} are solved for in blocks of NOISE_SOLVE_COLUMNS
        # (Krylov solves or one factorisation serve the block), the products B R in
        # sub-blocks of at most NOISE_CHUNK_ELEMENTS entries
        solve_chunk = max(1, min(S, NOISE_SOLVE_COLUMNS))
        chunk = max(1, min(solve_chunk, NOISE_CHUNK_ELEMENTS // (R_out * S)))

        def block(lo_s: int) -> None:  # fills the columns lo_s .. lo_s + solve_chunk
            hi_s = min(S, lo_s + solve_chunk)
            E = np.zeros((S, hi_s - lo_s))
            E[np.arange(lo_s, hi_s), np.arange(hi_s - lo_s)] = 1.0
            Rs = self._solve(E)  # columns lo_s..hi_s of (I - discount P_G)^{-1}
            for lo in range(lo_s, hi_s, chunk):
                hi = min(hi_s, lo + chunk)
                BR = np.asarray(B @ Rs[:, lo - lo_s:hi - lo_s]).reshape(R_out, S, hi - lo)
                Z[:, lo:hi] = np.einsum("rsc,rsc->rc", BR, BR)
                y[:, lo:hi] = BR[:, np.arange(lo, hi), np.arange(hi - lo)]

        starts = range(0, S, solve_chunk)
        # the first block alone: it settles how the system is solved (a factorisation is
        # then in place for every later block, whichever thread takes it)
        block(starts[0])
        if threads == 1 or len(starts) <= 2:
            for lo_s in starts[1:]:
                block(lo_s)
        else:
            with ThreadPoolExecutor(threads) as pool:
                for done in [pool.submit(block, lo_s) for lo_s in starts[1:]]:
                    done.result()
        self.ed, self.y, self.Z = ed, y, Z

    def gains(self, cov: np.ndarray) -> np.ndarray:
        """The four exact gains for an (A, A) or (S, A, A) covariance, GAIN_FIELDS order."""
        self.prepare()
        ed, w, gamma = self.ed, self.w, self.gamma
        n_features = self.shape[2]
        L = self.system.basis.n_low
        if cov.ndim == 2:
            edS = ed @ cov  # (S, R, A)
            Sw = w @ cov  # (S, A)
        else:
            edS = np.einsum("sra,sab->srb", ed, cov)
            Sw = np.einsum("sab,sb->sa", cov, w)
        local = (edS * ed).sum(axis=2)  # (S, R)
        X = np.einsum("sra,sa->sr", ed, Sw)  # (S, R): ed Sigma_s w_s
        sigma = (w * Sw).sum(axis=1)  # (S,): Var z_s
        rows = local.sum(axis=0) + 2 * gamma * (X * self.y.T).sum(axis=0) \
            + gamma**2 * (self.Z @ sigma)
        return np.array([rows[:L].sum(), rows[L:n_features].sum(),
                         rows[n_features:2 * n_features].sum(), rows[2 * n_features]])


def _dense_gains(system: ProjectedSystem, cov: np.ndarray) -> np.ndarray:
    """The gains from ``J = M^{-1} Phi^T N`` formed densely by the system's dense twin
    (the paper's explicit matrices, :func:`~fourier_sac.fixed_point.projected_blocks`)."""
    S, A = system.mdp.n_states, system.mdp.n_actions
    if S * A > NOISE_DENSE_SA_MAX:
        raise ValidationError(f"the dense route forms SA x SA matrices; S*A = {S * A} exceeds "
                              f"{NOISE_DENSE_SA_MAX}, use method='structured'")
    twin = system.dense()
    phi, n, L = system.basis.matrix, system.n, system.basis.n_low
    # column (t, b) of Phi^T N: the unit reward perturbation at state t, action b
    unit = np.zeros((S, phi.shape[1], S, A))
    unit[np.arange(S), :, np.arange(S), :] = np.transpose(n[:, :, None] * phi[None], (0, 2, 1))
    J = twin.apply_m_inv(unit.reshape(S, phi.shape[1], S * A))   # (S, K, S*A)

    def variances(rows):  # diag(rows Sigma rows^T) for rows (..., S*A), Sigma block diagonal
        r = rows.reshape(-1, S, A)
        rs = r @ cov if cov.ndim == 2 else np.einsum("isa,sab->isb", r, cov)
        return (rs * r).sum(axis=(1, 2)).reshape(rows.shape[:-1])

    var_omega = variances(J)                                      # (S, K)
    Jq = np.einsum("ak,skj->saj", phi, J)                         # (S, A, S*A)
    Jv = np.einsum("sa,saj->sj", system.policy, Jq)               # (S, S*A)
    nbar = n / n.sum()
    return np.array([var_omega[:, :L].sum(), var_omega[:, L:].sum(),
                     float((nbar * variances(Jq)).sum()),
                     float((nbar.sum(axis=1) * variances(Jv)).sum())])


def _noise_map(mdp, policy, basis, target, density) -> _NoiseMap:
    # solve_fixed_point validates everything and raises SingularSystemError when the
    # target has no unique fixed point, in which case no gain exists either. The map
    # eps -> Delta omega does not involve the temperature (it only shifts the reward by
    # the entropy term), so the system is built at temperature 0.
    fp = solve_fixed_point(mdp, policy, basis, 0.0, target, density)
    return _NoiseMap(fp.system)


# ----------------------------------------------------------------- public API
def noise_gain(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis, target="classic",
               length: float = 0.2, density=None, *, white: float = 0.0,
               covariance=None, method: str = "structured", threads: int = 1) -> NoiseGain:
    """Exact expected squared errors of the fixed point under action-correlated reward noise.

    The expected squared error of a readout ``E`` is ``tr(E J Sigma J^T E^T)`` with
    ``J = M(G)^{-1} Phi^T N``, for the readouts of the four gains (see :class:`NoiseGain` and
    the module notes). The noise is independent across states with the
    :func:`ou_covariance` block along the actions.

    Parameters
    ----------
    mdp : TabularMDP
    policy : (S, A) ndarray
    basis : FourierBasis
    target : "classic", "bandlimited", filter array or Target
        (There is no temperature argument: the gains do not depend on it, since the
        entropy term does not involve ``r``; they depend on the policy only.)
    length : float, > 0
        OU correlation length along the action axis (``mdp.grid`` geometry).
    density : None, a name of :data:`~fourier_sac.densities.DENSITY_NAMES` or (S, A) ndarray
    white : float, >= 0
        Added white-noise variance.
    covariance : (A, A) or (S, A, A) ndarray, optional
        An explicit per-state noise covariance (symmetric PSD) replacing the OU one;
        ``length`` and ``white`` are then ignored.
    method : {"structured", "dense"}
        ``"structured"``: ``S`` solves with ``I - discount P_G`` (one dense LU up to
        :data:`~fourier_sac._limits.DENSE_FACTOR_MAX` states; above, BiCGSTAB on each
        column, ``O(nnz(P_G))`` per iteration), no ``SA x SA`` matrix; about a second at
        ``S = 2000, A = 64, K = 13`` and 47-92 s at ``S = 10^4`` on one thread (two
        machines).
        ``"dense"``: ``J`` formed from :func:`~fourier_sac.fixed_point.projected_blocks`
        (``S*A`` up to :data:`~fourier_sac._limits.NOISE_DENSE_SA_MAX`).
    threads : int, >= 1
        Threads sharing the structured route's ``S`` solves (blocks of columns are
        independent). The result does not depend on it, bit for bit, unless a Krylov
        solve fails and falls back to a factorisation part-way (then to rounding).

    Returns
    -------
    NoiseGain

    Raises
    ------
    ValueError
        Bad ``length``, ``white`` or ``covariance`` (the message names the argument).
    SingularSystemError
        If the target has no unique fixed point.

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(5, 8, rng=0), FourierBasis(8, 1, 3)
    >>> g = noise_gain(mdp, uniform_policy(5, 8), basis, length=0.2)
    >>> d = noise_gain(mdp, uniform_policy(5, 8), basis, length=0.2, method="dense")
    >>> bool(np.allclose(list(g.as_dict().values()), list(d.as_dict().values())))
    True
    >>> g.omega_low > 0
    True
    """
    if method not in ("structured", "dense"):
        raise ValidationError(f"method must be 'structured' or 'dense', got {method!r}")
    threads = check_int(threads, "threads", minimum=1)
    if covariance is None:
        length = _check_length(length)
        white = _check_white(white)
    else:
        length, white = float("nan"), 0.0
    nm = _noise_map(mdp, policy, basis, target, density)
    cov = _noise_covariance(mdp, length, white, covariance)
    if method == "structured":
        nm.prepare(threads)
        g = nm.gains(cov)
    else:
        g = _dense_gains(nm.system, cov)
    return NoiseGain(*(float(v) for v in g), nm.system.target.name, length, white, method)


def noise_monte_carlo(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis,
                      target="classic", length: float = 0.2,
                      density=None, *, white: float = 0.0, covariance=None,
                      n_samples: int = 1000, rng=None,
                      batch: int = 256) -> NoiseMonteCarlo:
    """Monte-Carlo estimate of :func:`noise_gain`: sample ``eps``, apply the linear map.

    Draws ``eps ~ N(0, Sigma)`` independently per state (the same covariance as
    :func:`noise_gain`), maps each draw to ``Delta omega = J eps`` through the ``S x S``
    elimination (``I - discount P_G`` solved under the toolkit's factorisation policy:
    one LU shared by a chunk of draws where the policy factorises, a Krylov solve per
    draw above; ``batch`` draws at a time at most), and averages the squared errors.

    Parameters
    ----------
    mdp, policy, basis, target, length, density, white, covariance
        As in :func:`noise_gain`.
    n_samples : int, >= 2
    rng : int, numpy.random.Generator or None
    batch : int
        Draws mapped at once, at most (fewer when ``batch * S * A`` would exceed
        :data:`~fourier_sac._limits.NOISE_CHUNK_ELEMENTS`; the draws and the estimate do
        not depend on it beyond rounding).

    Returns
    -------
    NoiseMonteCarlo

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(5, 8, rng=0), FourierBasis(8, 1, 3)
    >>> pi = uniform_policy(5, 8)
    >>> mc = noise_monte_carlo(mdp, pi, basis, n_samples=2000, rng=0)
    >>> z = mc.zscores(noise_gain(mdp, pi, basis))
    >>> bool(max(abs(v) for v in z.values()) < 4)
    True
    """
    n_samples = check_int(n_samples, "n_samples", minimum=2)
    batch = check_int(batch, "batch", minimum=1)
    if covariance is None:
        length = _check_length(length)
        white = _check_white(white)
    rng = as_rng(rng)
    nm = _noise_map(mdp, policy, basis, target, density)
    cov = _noise_covariance(mdp, length, white, covariance)
    # A symmetric square root is well defined for semi-definite blocks (Cholesky is not).
    lam, U = np.linalg.eigh(cov)
    root = U * np.sqrt(np.clip(lam, 0.0, None))[..., None, :]  # cov = root root^T
    S, A = mdp.n_states, mdp.n_actions
    # draws of at most NOISE_CHUNK_ELEMENTS entries at a time: the (m, S, A) draws and
    # their temporaries stay a few tens of MB, reused from one chunk to the next (fresh
    # memory is slow to touch: 32 draws at S = 10^4, A = 64 at once held 1.1 GB and took
    # 5-12 s on their first call); the draws are the same whatever the chunking (one
    # stream, consumed in order)
    batch = min(batch, max(1, NOISE_CHUNK_ELEMENTS // (S * A)))
    errs = []
    for lo in range(0, n_samples, batch):
        m = min(batch, n_samples - lo)
        z = rng.standard_normal((m, S, A))
        eps = z @ np.swapaxes(root, -1, -2) if root.ndim == 2 else np.einsum(
            "sab,msb->msa", root, z)
        errs.append(nm.errors(nm.apply(eps)))
    e = np.concatenate(errs, axis=0)
    mean = e.mean(axis=0)
    se = e.std(axis=0, ddof=1) / np.sqrt(n_samples)
    return NoiseMonteCarlo(*(float(v) for v in mean), *(float(v) for v in se), n_samples,
                           nm.system.target.name)


def _check_lengths(lengths) -> list[float]:
    vals = np.atleast_1d(np.asarray(lengths, dtype=float))
    if vals.ndim != 1 or vals.size == 0:
        raise ValidationError(f"lengths must be a non-empty sequence of numbers, got {lengths!r}")
    return [_check_length(float(v)) for v in vals]


def noise_sweep(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis,
                targets=("classic", "bandlimited"), lengths=(0.05, 0.1, 0.2, 0.5, 1.0),
                density=None, *, white: float = 0.0, threads: int = 1) -> pd.DataFrame:
    """Noise gains over OU correlation lengths, for each target.

    The covariance-independent part of the structured route is computed once per target,
    so each extra length costs only ``O(S R A^2)``.

    Parameters
    ----------
    mdp, policy, basis, density, white, threads
        As in :func:`noise_gain`.
    targets : sequence of target specs
    lengths : sequence of float, each > 0

    Returns
    -------
    pandas.DataFrame
        One row per (length, target): ``length``, ``target``, ``white``, ``gain_low``,
        ``gain_high``, ``gain_q``, ``gain_value``.

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(5, 8, rng=0), FourierBasis(8, 1, 3)
    >>> df = noise_sweep(mdp, uniform_policy(5, 8), basis, lengths=[0.1, 1.0])
    >>> df[["length", "target"]].values.tolist()
    [[0.1, 'classic'], [0.1, 'bandlimited'], [1.0, 'classic'], [1.0, 'bandlimited']]
    """
    lens = _check_lengths(lengths)
    white = _check_white(white)
    threads = check_int(threads, "threads", minimum=1)
    tgts = Target.parse_many(targets, mdp.n_states, mdp.n_actions)
    maps = [_noise_map(mdp, policy, basis, t, density) for t in tgts]
    for nm in maps:
        nm.prepare(threads)
    rows = []
    for length in lens:
        cov = ou_covariance(mdp.action_shape, length, grid=mdp.grid, white=white)
        for tgt, nm in zip(tgts, maps, strict=True):
            rows.append((length, tgt.name, white, *nm.gains(cov)))
    return pd.DataFrame(rows, columns=["length", "target", "white", "gain_low", "gain_high",
                                       "gain_q", "gain_value"])


def noise_temperature_sweep(mdp: TabularMDP, basis: FourierBasis, temperatures,
                            targets=("classic", "bandlimited"), length: float = 0.2,
                            density=None, *, white: float = 0.0,
                            threads: int = 1) -> pd.DataFrame:
    """Noise gains of the soft-optimal Boltzmann policy over temperatures.

    At each temperature ``T`` the policy is ``soft_value_iteration(mdp, T).policy``
    (the Boltzmann policy of ``Q*_T``), evaluated at ``T`` under ``density``
    (default: that policy's on-policy density).

    Parameters
    ----------
    mdp : TabularMDP
    basis : FourierBasis
    temperatures : sequence of float, each >= 0
    targets, length, density, white, threads
        As in :func:`noise_sweep`.

    Returns
    -------
    pandas.DataFrame
        One row per (temperature, target): ``temperature``, ``target``, ``length``,
        ``white``, ``entropy`` (mean ``H / log A`` of the policy), ``gain_low``,
        ``gain_high``, ``gain_q``, ``gain_value`` and ``singular`` (True, with NaN gains,
        where the target has no unique fixed point, e.g. a near-greedy policy whose
        on-policy density leaves Gram blocks singular).

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis
    >>> mdp, basis = garnet(5, 8, rng=0), FourierBasis(8, 1, 3)
    >>> df = noise_temperature_sweep(mdp, basis, [0.5, 5.0])
    >>> df.shape, bool(df.entropy.iloc[2] > df.entropy.iloc[0])
    ((4, 10), True)
    """
    temps = [check_temperature(float(t)) for t in np.atleast_1d(temperatures)]
    if not temps:
        raise ValidationError("temperatures must be a non-empty sequence")
    length = _check_length(length)
    white = _check_white(white)
    threads = check_int(threads, "threads", minimum=1)
    tgts = Target.parse_many(targets, mdp.n_states, mdp.n_actions)
    cov = ou_covariance(mdp.action_shape, length, grid=mdp.grid, white=white)
    rows = []
    for T in temps:
        pi = soft_value_iteration(mdp, T).policy
        ent = float(normalized_entropy(pi).mean())
        for tgt in tgts:
            try:
                nm = _noise_map(mdp, pi, basis, tgt, density)
                nm.prepare(threads)
                g = nm.gains(cov)
                singular = False
            except SingularSystemError:
                g, singular = np.full(4, np.nan), True
            rows.append((T, tgt.name, length, white, ent, *g, singular))
    return pd.DataFrame(rows, columns=["temperature", "target", "length", "white", "entropy",
                                       "gain_low", "gain_high", "gain_q", "gain_value",
                                       "singular"])

