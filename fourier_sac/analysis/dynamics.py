"""Learning dynamics of TD(0) on the projected soft Bellman equation.

The projected fixed point of a target map ``G`` solves ``M(G) omega = r_soft`` with
``M(G) = Phi^T N (Phi - discount P_pi G)`` and ``r_soft = Phi^T N (r - discount P_pi Omega)``
(see :mod:`fourier_sac.fixed_point`). Expected (mean-path) TD(0) with step size ``eta`` is the
Richardson iteration

    omega_{t+1} = omega_t + eta (r_soft - M(G) omega_t)
                = omega_t + eta Phi^T N (T_G Phi omega_t - Phi omega_t),

so its error obeys ``e_{t+1} = (I - eta M) e_t``: it converges from every start iff every
eigenvalue ``lambda`` of ``M(G)`` satisfies ``|1 - eta lambda| < 1``, and asymptotically at the
geometric rate ``max |1 - eta lambda|``. This is the test of the paper's claim that the
band-limited target learns the low-frequency coefficients faster: compare the rates of the
targets at a *common* step size.

* :func:`mean_path_td` runs the expected iteration with the per-state operators (never an
  ``SA x SA`` matrix): ``M(G) omega = phi^T (n_s * (q_s - discount E[v](s, .)))`` with
  ``q = Phi omega`` and ``v(s') = m_{s'} . omega_{s'}``, ``O(S A K + nnz(P))`` per iteration.
* :func:`td_rates` gives the eigenvalues of ``M(G)``, of its low block ``M_LL`` and of the
  Schur complement on the high band, with the contraction factors ``max |1 - eta lambda|``.
* :func:`td_step_size` is the common default step size: the largest classic-stable choice
  of the form ``min Re(1/lambda)``.
* :func:`sampled_td` is a sampled TD(0) learner (transitions drawn from the MDP) with
  Robbins-Monro steps and Polyak-Ruppert averaging; its averaged iterate converges to the
  closed-form fixed point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._lazy import pandas as pd
from .._limits import DIVERGENCE_FACTOR, SAMPLE_CHUNK, TD_DENSE_EIG_MAX, TD_DENSE_SA_MAX
from .._repr import one_line
from .._validation import (
    as_rng,
    check_int,
    check_mdp,
    check_policy,
    check_real,
    check_temperature,
)
from ..basis import FourierBasis
from ..bellman import exact_soft_q
from ..errors import ValidationError
from ..fixed_point import FixedPoint, projected_blocks, projected_system, solve_fixed_point
from ..mdp import TabularMDP
from ..policies import entropy
from ..targets import Target

__all__ = [
    "mean_path_td",
    "td_rates",
    "td_step_size",
    "sampled_td",
    "SampledTD",
    "DIVERGENCE_FACTOR",
]



# ------------------------------------------------------------------------ helpers
def _check_step_size(step_size, name: str = "step_size") -> float:
    return check_real(step_size, name, low=0.0, low_open=True)


def _dense_ok(mdp: TabularMDP, basis: FourierBasis) -> bool:
    S = mdp.n_states
    return S * basis.n_columns <= TD_DENSE_EIG_MAX and S * mdp.n_actions <= TD_DENSE_SA_MAX


def _gershgorin_bound(mdp: TabularMDP, policy, basis: FourierBasis, density) -> float:
    """An upper bound on ``max |lambda|`` of the classic ``M`` from its absolute row sums.

    Row ``(s, k)`` of ``M = V - discount C (m ...)`` has entries ``V_s[k, k']`` and
    ``-discount C_s[k, s'] m_{s'}[k']`` with ``C_s = phi^T diag(n_s) P_s``; ``C`` comes from
    one pass over the transitions (``K`` stacked weights), so large sparse problems never
    form ``M``.
    """
    sys = projected_system(mdp, policy, basis, 0.0, "classic", density)
    phi, n = basis.matrix, sys.n
    rows_v = np.abs(sys.gram).sum(axis=2)  # (S, K)
    C = mdp.state_matrix(phi.T[:, None, :] * n[None, :, :])  # (K*S, S), row k*S + s
    mnorm = np.abs(sys.mean_features).sum(axis=1)  # (S,)
    rows_u = np.asarray(abs(C) @ mnorm).reshape(basis.n_columns, mdp.n_states).T
    return float((rows_v + mdp.discount * rows_u).max())


def td_step_size(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis, density=None, *,
                 method: str = "auto") -> float:
    """The common default step size of :func:`mean_path_td`, chosen from the classic ``M``.

    ``"eigen"``: with ``lambda`` the eigenvalues of the classic ``M = Delta`` (dense),
    ``eta = min_lambda Re(1 / lambda) = min Re(lambda) / |lambda|^2`` when every
    ``Re(lambda) > 0``. Then ``|1 - eta lambda|^2 <= 1 - eta Re(lambda) < 1`` for every
    classic eigenvalue, so the classic iteration is stable with margin (for a real
    spectrum this is ``1 / lambda_max``). If the classic ``M`` has an eigenvalue with
    ``Re(lambda) <= 0`` no step size is stable and ``1 / max |lambda|`` is returned.

    ``"bound"``: ``eta = 1 / rho`` with ``rho >= max |lambda|`` the largest absolute row sum
    of ``M`` (Gershgorin), computed without forming ``M``. This makes ``|eta lambda| <= 1``,
    which is stable whenever every classic eigenvalue lies within 60 degrees of the
    positive real axis (``|lambda| < 2 Re(lambda)``), as on-policy spectra typically do.

    ``"auto"``: ``"eigen"`` when ``S*K`` and ``S*A`` are at most
    :data:`~fourier_sac._limits.TD_DENSE_EIG_MAX` and
    :data:`~fourier_sac._limits.TD_DENSE_SA_MAX`, else ``"bound"``.

    Parameters
    ----------
    mdp : TabularMDP
    policy : (S, A) ndarray
    basis : FourierBasis
    density : None, a name of :data:`~fourier_sac.densities.DENSITY_NAMES` or (S, A) ndarray
        The weighting ``N`` (default on-policy).
    method : {"auto", "eigen", "bound"}

    Returns
    -------
    float

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(6, 8, rng=0), FourierBasis(8, 1, 2)
    >>> eta = td_step_size(mdp, uniform_policy(6, 8), basis)
    >>> bool(0 < eta <= td_step_size(mdp, uniform_policy(6, 8), basis, method="eigen"))
    True
    """
    check_mdp(mdp)
    if method not in ("auto", "eigen", "bound"):
        raise ValidationError(f"method must be 'auto', 'eigen' or 'bound', got {method!r}")
    if method == "auto":
        method = "eigen" if _dense_ok(mdp, basis) else "bound"
    if method == "bound":
        return 1.0 / _gershgorin_bound(mdp, policy, basis, density)
    blk = projected_blocks(mdp, policy, basis, 0.0, "classic", density)
    lam = np.linalg.eigvals(blk.M)
    if (lam.real > 0).all():
        return float((1.0 / lam).real.min())
    return float(1.0 / np.abs(lam).max())


def _resolve_step(step_size, mdp, policy, basis, density) -> float:
    if step_size is None:
        return td_step_size(mdp, policy, basis, density)
    return _check_step_size(step_size)


# --------------------------------------------------------------------- mean path
def mean_path_td(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis, temperature: float,
                 targets=("classic", "bandlimited"), density=None, *, step_size=None,
                 n_iter: int = 500, record_every: int = 1) -> pd.DataFrame:
    """Expected TD(0) from ``omega = 0`` for each target at a common step size.

    Iterates ``omega_{t+1} = omega_t + eta (r_soft - M(G) omega_t)`` with the per-state
    operators: ``M(G) omega = phi^T (n_s * (q_s - discount E[v](s, .)))``, ``q = Phi omega``,
    ``v(s') = m_{s'} . omega_{s'}`` (``O(S A K + nnz(P))`` per iteration, no ``SA x SA``
    matrix). Errors are measured against the closed-form fixed point of the same target
    (:func:`~fourier_sac.fixed_point.solve_fixed_point`).

    Parameters
    ----------
    mdp : TabularMDP
    policy : (S, A) ndarray
    basis : FourierBasis
    temperature : float, >= 0
    targets : sequence of target specs
        Each ``"classic"``, ``"bandlimited"``, a filter array or a
        :class:`~fourier_sac.targets.Target` (its ``name`` labels the rows).
    density : None, a name of :data:`~fourier_sac.densities.DENSITY_NAMES` or (S, A) ndarray
        The weighting ``N`` (default on-policy), shared by all targets.
    step_size : float, optional
        The common ``eta``; default :func:`td_step_size` (stable for the classic target).
    n_iter : int
        Number of iterations.
    record_every : int
        Record a row every this many iterations (iteration 0 and the last are always kept).

    Returns
    -------
    pandas.DataFrame
        One row per recorded iteration and target, columns:

        ``iteration``, ``target``;
        ``error_low`` ``|omega^L_t - omega^L*|_F`` and ``error_high``
        ``|omega^H_t - omega^H*|_F`` (Frobenius over states and coefficients), ``error``
        ``|omega_t - omega*|_F``;
        ``error_q`` the ``N``-norm critic error ``sqrt(sum n (q_t - q*)^2)`` against the
        fixed point's ``q``; ``error_exact`` the same ``N``-norm against the exact soft Q of
        the policy;
        ``step_size``; ``diverged``: True on every row of a target whose error exceeded
        :data:`DIVERGENCE_FACTOR` times its initial error (or stopped being finite); its
        iteration stops there, so the table never holds NaN or infinity.

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(6, 8, rng=0), FourierBasis(8, 1, 2)
    >>> df = mean_path_td(mdp, uniform_policy(6, 8), basis, 0.5, n_iter=20, record_every=10)
    >>> df.iteration.tolist(), df.target.unique().tolist()
    ([0, 10, 20, 0, 10, 20], ['classic', 'bandlimited'])
    >>> bool((df.groupby("target").error.diff().dropna() < 0).all())   # errors shrink
    True
    """
    check_mdp(mdp)
    n_iter = check_int(n_iter, "n_iter", minimum=0)
    record_every = check_int(record_every, "record_every", minimum=1)
    tgts = Target.parse_many(targets, mdp.n_states, mdp.n_actions)
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    temperature = check_temperature(temperature)
    fps = [solve_fixed_point(mdp, pi, basis, temperature, t, density) for t in tgts]
    eta = _resolve_step(step_size, mdp, pi, basis, density)
    q_exact = exact_soft_q(mdp, pi, temperature)
    phi, L = basis.matrix, basis.n_low
    frames = []
    for tgt, fp in zip(tgts, fps, strict=True):
        sys = fp.system
        n = sys.n
        r_soft = sys.reward_features  # (S, K), constant along the path
        star = fp.omega
        e0 = float(np.linalg.norm(star)) or 1.0
        limit = DIVERGENCE_FACTOR * e0
        rows = []

        def record(t, omega, fp=fp, star=star, n=n, rows=rows):
            d = omega - star
            q = omega @ phi.T
            rows.append((t, float(np.linalg.norm(d[:, :L])), float(np.linalg.norm(d[:, L:])),
                         float(np.linalg.norm(d)),
                         float(np.sqrt((n * (q - fp.q) ** 2).sum())),
                         float(np.sqrt((n * (q - q_exact) ** 2).sum()))))

        omega = np.zeros_like(star)
        record(0, omega)
        diverged = False
        for t in range(1, n_iter + 1):
            new = omega + eta * (r_soft - sys.apply_m(omega))
            err = float(np.linalg.norm(new - star))
            if not np.isfinite(err):
                # keep the last finite iterate so the table stays finite
                diverged = True
                if rows[-1][0] != t - 1:
                    record(t - 1, omega)
                break
            omega = new
            if err > limit:
                diverged = True
                record(t, omega)
                break
            if t % record_every == 0 or t == n_iter:
                record(t, omega)
        df = pd.DataFrame(rows, columns=["iteration", "error_low", "error_high", "error",
                                         "error_q", "error_exact"])
        df.insert(1, "target", tgt.name)
        df["step_size"] = eta
        df["diverged"] = diverged
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


# ------------------------------------------------------------------------- rates
def td_rates(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis,
             targets=("classic", "bandlimited"), density=None, *,
             step_size=None) -> pd.DataFrame:
    """Eigenvalues of ``M(G)`` that set the mean-path TD rates, per target and band.

    Dense (small problems): ``M`` comes from
    :func:`~fourier_sac.fixed_point.projected_blocks`, an independent construction from
    the explicit ``P_pi`` and ``Phi``. Three blocks per target:

    * ``"full"``: ``M(G)``; mean-path TD converges iff its ``contraction`` is ``< 1`` and
      then at that geometric rate;
    * ``"low"``: ``M_LL``, the low band with the high coefficients frozen (the
      low-resolution problem);
    * ``"schur"``: ``M_HH - M_HL M_LL^{-1} M_LH``, the high band once the low band has
      been eliminated exactly.

    Parameters
    ----------
    mdp, policy, basis, targets, density
        As in :func:`mean_path_td`. (There is no temperature argument: the temperature
        enters only ``r_soft``, not ``M``.)
    step_size : float, optional
        The common ``eta``; default :func:`td_step_size`.

    Returns
    -------
    pandas.DataFrame
        One row per eigenvalue: ``target``, ``block`` (``"full"``, ``"low"``, ``"schur"``),
        ``index`` (ascending real part), ``real`` and ``imag`` (the eigenvalue
        ``lambda``; kept real so the table groups and aggregates), ``modulus``,
        ``factor`` ``|1 - eta lambda|``, ``step_size``, and per (target, block)
        ``contraction`` (the largest ``factor``) and ``stable`` (``contraction < 1``).
        ``df.groupby(["target", "block"]).first()`` is the summary.

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(6, 8, rng=0), FourierBasis(8, 1, 2)
    >>> r = td_rates(mdp, uniform_policy(6, 8), basis)
    >>> summary = r.groupby(["target", "block"]).first()
    >>> bool(summary.loc[("classic", "full"), "stable"])
    True
    >>> len(r[(r.target == "classic") & (r.block == "full")]) == 6 * basis.n_columns
    True
    """
    check_mdp(mdp)
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    tgts = Target.parse_many(targets, mdp.n_states, mdp.n_actions)
    eta = _resolve_step(step_size, mdp, pi, basis, density)
    frames = []
    for tgt in tgts:
        blk = projected_blocks(mdp, pi, basis, 0.0, tgt, density)  # M has no temperature
        mats = {"full": blk.M}
        if basis.n_low:
            mats["low"] = blk.block("M", "LL")
        if basis.n_high and basis.n_low:
            M_LL, M_LH = blk.block("M", "LL"), blk.block("M", "LH")
            M_HL, M_HH = blk.block("M", "HL"), blk.block("M", "HH")
            mats["schur"] = M_HH - M_HL @ np.linalg.solve(M_LL, M_LH)
        for name, mat in mats.items():
            lam = np.linalg.eigvals(mat)
            lam = lam[np.lexsort((lam.imag, lam.real))]
            factor = np.abs(1.0 - eta * lam)
            frames.append(pd.DataFrame({
                "target": tgt.name, "block": name, "index": np.arange(lam.size),
                "real": lam.real, "imag": lam.imag,
                "modulus": np.abs(lam), "factor": factor, "step_size": eta,
                "contraction": factor.max(), "stable": bool(factor.max() < 1.0),
            }))
    return pd.concat(frames, ignore_index=True)


# ------------------------------------------------------------------- sampled TD
@dataclass(frozen=True, eq=False)
class SampledTD:
    """Result of :func:`sampled_td`.

    Attributes
    ----------
    omega : (S, K) ndarray
        The Polyak-Ruppert average of the iterates from step ``average_start`` on.
    omega_last : (S, K) ndarray
        The last iterate.
    fixed_point : FixedPoint
        The closed-form fixed point the learner estimates.
    history : pandas.DataFrame
        ``step``, ``samples`` (transitions used so far), ``step_size`` (``eta_t``),
        ``error`` (``|omega_avg - omega*|_F``, NaN before averaging starts) and
        ``error_last`` (``|omega_t - omega*|_F``).
    n_samples : int
        Transitions drawn in all.
    average_start : int
        First step included in the average.
    diverged : bool
        Whether the iterates blew up (then the arrays are the last finite ones).
    """

    omega: np.ndarray
    omega_last: np.ndarray
    fixed_point: FixedPoint
    history: pd.DataFrame
    n_samples: int
    average_start: int
    diverged: bool

    def __repr__(self) -> str:
        S, K = self.omega.shape
        h = self.history
        last = {"error": h["error"].iloc[-1]} if len(h) and "error" in h else {}
        return one_line(self, target=self.fixed_point.target.name, S=S, K=K,
                        n_samples=self.n_samples, average_start=self.average_start,
                        diverged=self.diverged, **last)

    @property
    def q(self) -> np.ndarray:
        """The averaged critic ``Phi omega``, (S, A)."""
        return self.omega @ self.fixed_point.system.basis.matrix.T

    @property
    def error(self) -> float:
        """``|omega_avg - omega*|_F``."""
        return float(np.linalg.norm(self.omega - self.fixed_point.omega))

    @property
    def error_last(self) -> float:
        """``|omega_last - omega*|_F``."""
        return float(np.linalg.norm(self.omega_last - self.fixed_point.omega))


def sampled_td(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis, temperature: float,
               target="classic", density=None, *, n_steps: int, step_size=None,
               rng=None, batch: int = 32, decay: float = 100.0, power: float = 2.0 / 3.0,
               average_from: float = 0.5, next_action: str = "expected",
               record_every: int | None = None) -> SampledTD:
    """Sampled TD(0) whose averaged iterate converges to the closed-form fixed point.

    Each step draws ``batch`` transitions: ``(s, a) ~ n / sum(n)``, ``s' ~ p(. | s, a)``
    (:meth:`~fourier_sac.mdp.TabularMDP.sample_next`), and forms the soft target

    * ``next_action="expected"`` (expected SARSA, lower variance):
      ``y = r(s, a) + discount (v_G(s') + temperature H(pi(.|s')))`` with
      ``v_G(s') = m_{s'} . omega_{s'} = E_{a' ~ pi}[(G omega)(s', a')]``;
    * ``next_action="sample"`` (SAC's form): ``a' ~ pi(.|s')`` and
      ``y = r(s, a) + discount ((G omega)(s', a') - temperature log pi(a'|s'))``.

    Both have ``E[y | s, a] = r_soft(s, a) + discount E[v_G](s, a)``
    (``Omega = temperature log pi <= 0``, so ``-discount P_pi Omega`` is the entropy bonus),
    so the expected update ``omega_s += eta phi[a] (y - q(s, a))`` is
    ``eta (r_soft - M(G) omega) / sum(n)``: the mean path of :func:`mean_path_td`. The
    batch is applied at once (all samples see the same ``omega``).

    Steps follow the Robbins-Monro schedule ``eta_t = step_size (1 + t / decay)^(-power)``
    (``sum eta_t = inf``, ``sum eta_t^2 < inf`` for ``1/2 < power <= 1``) and the iterates
    from step ``average_from * n_steps`` on are averaged (Polyak-Ruppert), which with
    ``power < 1`` attains the optimal ``1 / sqrt(samples)`` error rate whenever the mean
    path is stable (every eigenvalue of ``M(G)`` with positive real part).

    Parameters
    ----------
    mdp, policy, basis, temperature, target, density
        As in :func:`~fourier_sac.fixed_point.solve_fixed_point`.
    n_steps : int
        Number of updates.
    step_size : float, optional
        Initial step ``eta_0``; default ``td_step_size(...) * sum(n)``, the mean-path default
        rescaled to the per-sample update.
    rng : int, numpy.random.Generator or None
        Seed or generator; runs are reproducible.
    batch : int
        Transitions per update (vectorised).
    decay : float, > 0
        Steps over which ``eta_t`` starts to decay.
    power : float in (1/2, 1]
        Decay exponent.
    average_from : float in [0, 1)
        Fraction of the steps discarded before averaging.
    next_action : {"expected", "sample"}
    record_every : int, optional
        Steps between rows of ``history`` (default about 100 rows).

    Returns
    -------
    SampledTD

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(4, 6, 3, rng=0), FourierBasis(6, 1, 2)
    >>> res = sampled_td(mdp, uniform_policy(4, 6), basis, 0.5, n_steps=400, rng=0)
    >>> res.omega.shape, res.n_samples
    ((4, 5), 12800)
    >>> bool(res.error < 0.5 * np.linalg.norm(res.fixed_point.omega))
    True
    """
    check_mdp(mdp)
    n_steps = check_int(n_steps, "n_steps", minimum=1)
    batch = check_int(batch, "batch", minimum=1)
    decay = _check_step_size(decay, "decay")
    power = check_real(power, "power", low=0.5, low_open=True, high=1.0)
    average_from = check_real(average_from, "average_from", low=0.0, high=1.0, high_open=True)
    if next_action not in ("expected", "sample"):
        raise ValidationError(f"next_action must be 'expected' or 'sample', got {next_action!r}")
    if record_every is None:
        record_every = max(1, n_steps // 100)
    record_every = check_int(record_every, "record_every", minimum=1)
    rng = as_rng(rng)
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    temperature = check_temperature(temperature)
    fp = solve_fixed_point(mdp, pi, basis, temperature, target, density)
    sys = fp.system
    S, A = mdp.n_states, mdp.n_actions
    n, m, phi, gamma = sys.n, sys.mean_features, basis.matrix, mdp.discount
    total = float(n.sum())
    eta0 = (td_step_size(mdp, pi, basis, density) * total if step_size is None
            else _check_step_size(step_size))
    cdf_sa = np.cumsum(n.ravel())
    cdf_pi = np.cumsum(pi, axis=1)
    bonus = temperature * entropy(pi)  # (S,), expected next-state entropy bonus
    if next_action == "sample":
        gmap = sys.target.action_map(basis, S)  # (S, A, K): (G omega)(s, a) = gmap[s, a] . omega_s
        with np.errstate(divide="ignore"):
            logpi = np.log(pi)
    r = mdp.rewards
    start = int(average_from * n_steps)
    star = fp.omega
    limit = DIVERGENCE_FACTOR * (float(np.linalg.norm(star)) or 1.0)

    omega = np.zeros_like(star)
    avg = np.zeros_like(star)
    good, good_avg = omega.copy(), avg.copy()
    count = 0
    rows = []
    diverged = False
    chunk = max(1, min(n_steps, SAMPLE_CHUNK // batch + 1))  # steps drawn at once
    t = 0
    while t < n_steps and not diverged:
        c = min(chunk, n_steps - t)
        # Sampling does not depend on omega, so a chunk of steps is drawn in one go.
        u = rng.random(c * batch) * cdf_sa[-1]
        idx = np.minimum(np.searchsorted(cdf_sa, u, side="right"), S * A - 1)
        s, a = np.divmod(idx, A)
        s2 = mdp.sample_next(s, a, rng)
        if next_action == "sample":
            u2 = rng.random(c * batch) * cdf_pi[s2, -1]
            a2 = np.minimum((cdf_pi[s2] <= u2[:, None]).sum(axis=1), A - 1)
            base = r[s, a] - gamma * temperature * np.where(pi[s2, a2] > 0, logpi[s2, a2], 0.0)
            feat2 = gmap[s2, a2]  # (c*batch, K)
        else:
            base = r[s, a] + gamma * bonus[s2]
            feat2 = m[s2]
        feat = phi[a]
        for j in range(c):
            sl = slice(j * batch, (j + 1) * batch)
            ss, s2j = s[sl], s2[sl]
            eta = eta0 * (1.0 + t / decay) ** (-power)
            delta = (base[sl] + gamma * (feat2[sl] * omega[s2j]).sum(axis=1)
                     - (feat[sl] * omega[ss]).sum(axis=1))
            np.add.at(omega, ss, (eta / batch) * delta[:, None] * feat[sl])
            t += 1
            if t > start:
                count += 1
                avg += (omega - avg) / count
            if t % record_every == 0 or t == n_steps:
                err_last = float(np.linalg.norm(omega - star))
                if not (np.isfinite(err_last) and err_last <= limit):
                    diverged = True
                    break
                err = float(np.linalg.norm(avg - star)) if count else np.nan
                rows.append((t, t * batch, eta, err, err_last))
                good, good_avg = omega.copy(), avg.copy()
    if not diverged:
        good, good_avg = omega, avg
    if count == 0:
        good_avg = good.copy()
    history = pd.DataFrame(rows, columns=["step", "samples", "step_size", "error", "error_last"])
    return SampledTD(good_avg, good, fp, history, int(t * batch), start, diverged)
