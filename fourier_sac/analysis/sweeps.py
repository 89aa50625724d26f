"""Coupling sweeps: how the low/high-frequency coupling depends on the policy's entropy.

:func:`coupling_sweep` evaluates a grid of policies (Boltzmann policies of the soft
optimum over temperatures, discretised Gaussians over standard deviations, a fixed
policy over cutoffs or sinc-filter lengths) under one or several densities, and returns
one tidy row per grid point and target. Points run serially or through any
``concurrent.futures.Executor`` (a process pool, or a ``dask.distributed`` client's
``get_executor()``), are appended to a results file as they finish, and are skipped
when the sweep is restarted, so an interrupted sweep loses nothing.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import pickle
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from .._lazy import pandas as pd
from .._linalg import SingularSystemError
from .._validation import check_int, check_mdp, check_real, check_temperature
from ..basis import FourierBasis
from ..bellman import exact_soft_q, soft_value_iteration
from ..densities import DENSITY_NAMES, check_density_name, density_by_name, density_norm
from ..errors import ValidationError
from ..fixed_point import _solve, projected_system
from ..mdp import TabularMDP
from ..policies import (
    boltzmann_policy,
    gaussian_policy,
    normalized_entropy,
)
from ..provenance import append_csv_rows, first_difference, read_provenance
from ..spectral import coupling_norm_pair
from ..targets import Target
from .policy_iteration import soft_policy_iteration

__all__ = ["coupling_sweep", "point_metrics", "aggregate_quantiles", "check_metrics",
           "DENSITIES", "METRIC_COLUMNS", "ALWAYS_COLUMNS", "SETTING_COLUMNS"]

#: Named densities a sweep understands, those of :data:`~fourier_sac.densities.DENSITY_NAMES`
#: (an (S, A) array is also accepted).
DENSITIES = tuple(DENSITY_NAMES)

#: Metric columns of every sweep row.
METRIC_COLUMNS = (
    "entropy", "v_lh_norm", "u_lh_norm", "delta_lh_norm", "m_lh_norm", "coupling_norm",
    "mll_condition", "error", "best_error", "value_error", "policy_error", "radius",
    "condition_blocks", "singular", "diverges",
)
#: Columns every row has whatever ``metrics`` asks for.
ALWAYS_COLUMNS = ("entropy", "singular")
#: The metrics that need the exact soft ``Q^pi`` of the point.
_EXACT_METRICS = frozenset({"error", "best_error", "value_error", "policy_error"})
_NORM_METRICS = frozenset({"v_lh_norm", "u_lh_norm", "delta_lh_norm", "m_lh_norm"})


def check_metrics(metrics) -> tuple[str, ...]:
    """The metric columns to compute: all of :data:`METRIC_COLUMNS` for ``None``, else the
    names given (each one of them) plus :data:`ALWAYS_COLUMNS`, in table order."""
    if metrics is None:
        return METRIC_COLUMNS
    try:
        names = [metrics] if isinstance(metrics, str) else list(metrics)
    except TypeError:
        raise ValidationError(f"metrics must be a sequence of metric column names, got "
                              f"{metrics!r}") from None
    if not names:
        raise ValidationError("metrics must name at least one metric column (or be None "
                              "for all of them), got an empty sequence")
    unknown = [m for m in names if m not in METRIC_COLUMNS]
    if unknown:
        raise ValidationError(f"metrics must name metric columns "
                              f"({', '.join(METRIC_COLUMNS)}); unknown: "
                              f"{', '.join(repr(m) for m in unknown)}")
    wanted = set(names) | set(ALWAYS_COLUMNS)
    return tuple(c for c in METRIC_COLUMNS if c in wanted)


def point_metrics(mdp: TabularMDP, basis: FourierBasis, policy: np.ndarray,
                  temperature: float, targets: Sequence, density: np.ndarray,
                  metrics: Sequence[str] | None = None, *, warm: dict | None = None
                  ) -> list[dict]:
    """The sweep metrics of one (policy, density) for each target: one dict per target.

    ``error`` is the relative ``N``-norm error of the fixed point's critic against the
    exact soft ``Q^pi``; ``best_error`` that of the ``N``-projection of ``Q^pi`` (the best
    any target can do in this basis and norm); ``value_error`` the relative
    ``d``-weighted error of ``E_pi[q]`` per state (the value the actor sees);
    ``policy_error`` the ``d``-weighted mean total variation between the Boltzmann
    policies of the critic and of ``Q^pi``. A target whose system is singular gets
    ``singular=True`` and NaN metrics. ``metrics`` (default: all of
    :data:`METRIC_COLUMNS`) names the columns to compute (:func:`check_metrics`); the
    others are not computed and not in the dicts. ``warm``, a dict kept from one point
    to the next, carries each target's top coupling vector so that the next point's
    Lanczos starts from it (:func:`~fourier_sac.spectral.coupling_norm_pair`; the same
    norm to its stopping rule, in fewer steps when the points are neighbours).
    """
    temperature = check_temperature(temperature)
    wanted = set(check_metrics(metrics))
    n = density
    d = n.sum(axis=1)
    exact = exact_soft_q(mdp, policy, temperature) if wanted & _EXACT_METRICS else None
    if exact is not None:
        qn = density_norm(exact, n) or 1.0
        ref_value = (policy * exact).sum(axis=1)
        ref_pol = boltzmann_policy(exact, temperature)
    entropy = float(normalized_entropy(policy).mean())
    shared = None
    first = None
    rows = []
    for target in targets:
        # a spec such as "sinc:2" adapts to this point's policy
        tgt = Target.parse(target, mdp.n_states, mdp.n_actions, policy=policy, grid=mdp.grid,
                           action_shape=mdp.action_shape)
        row = dict(target=tgt.name, entropy=entropy)
        try:
            # the targets of a point share the Gram blocks, their factors and X_L
            system = projected_system(mdp, policy, basis, temperature, tgt, n, like=first)
            fp = _solve(system)
        except SingularSystemError:
            row.update({c: np.nan for c in METRIC_COLUMNS if c in wanted and c not in row})
            row.update(singular=True)
            if "diverges" in wanted:
                row.update(diverges=True)
            rows.append(row)
            continue
        first = first or system
        values = {}
        if shared is None:
            shared = {}
            if wanted & (_NORM_METRICS - {"m_lh_norm"}):
                norms = system.lh_norms()
                shared.update(v_lh_norm=norms["v_lh_norm"], u_lh_norm=norms["u_lh_norm"],
                              delta_lh_norm=norms["delta_lh_norm"])
                values["m_lh_norm"] = norms["m_lh_norm"]
            if "best_error" in wanted:
                proj = system.solve_gram((n * exact) @ basis.matrix) @ basis.matrix.T
                shared["best_error"] = density_norm(proj - exact, n) / qn
        values.update(shared)
        if "m_lh_norm" in wanted and "m_lh_norm" not in values:
            values["m_lh_norm"] = system.lh_norms()["m_lh_norm"]
        if "coupling_norm" in wanted:
            key = ("coupling", tgt.name, mdp.n_states, basis.n_low)
            values["coupling_norm"], vector = coupling_norm_pair(
                system, lambda fp=fp: fp.coupling, start=None if warm is None else warm.get(key))
            if warm is not None and vector is not None:
                warm[key] = vector
        if "mll_condition" in wanted:
            values["mll_condition"] = system.mll_condition()
        if "error" in wanted:
            values["error"] = density_norm(fp.q - exact, n) / qn
        if "value_error" in wanted:
            dv = (policy * fp.q).sum(axis=1) - ref_value
            # (norms, not sums of squares: values near the float range do not overflow)
            values["value_error"] = density_norm(dv, d) / max(density_norm(ref_value, d),
                                                              1e-150)
        if "policy_error" in wanted:
            pol = boltzmann_policy(fp.q, temperature)
            values["policy_error"] = float(
                (d * 0.5 * np.abs(pol - ref_pol).sum(axis=1)).sum() / d.sum())
        if "radius" in wanted:
            values["radius"] = fp.radius
        if "condition_blocks" in wanted:
            values["condition_blocks"] = fp.condition_blocks
        if "diverges" in wanted:
            values["diverges"] = bool(fp.radius >= 1.0)
        row.update({k: v for k, v in values.items() if k in wanted})
        row.update(singular=False)
        rows.append(row)
    return rows


# ------------------------------------------------------------------ points
#: The columns of a results-file row, in a fixed order (rows of failed points hold NaN).
#: Columns that say which problem and basis a row belongs to, so that the tables of two
#: sweeps can be concatenated and still told apart.
SETTING_COLUMNS = ("n_states", "n_actions", "discount", "basis", "band", "cutoff",
                   "max_frequency")

ROW_COLUMNS = ("point_index", "parameter", "value", "temperature", "density", "seed",
               "target") + SETTING_COLUMNS + METRIC_COLUMNS


def _point_key(point: dict) -> str:
    return json.dumps({k: point[k] for k in sorted(point) if k != "index"}, sort_keys=True)


def _digest(h, obj) -> None:
    """Feed an array, a sparse matrix, an MDP, a basis, a target or a scalar into ``h``."""
    if obj is None:
        h.update(b"none")
    elif isinstance(obj, TabularMDP):
        P = obj.flat_transitions
        for a in ((P.data, P.indices, P.indptr) if obj.is_sparse else (P,)):
            _digest(h, np.asarray(a))
        for a in (obj.rewards, obj.initial, obj.discount, obj.grid):
            _digest(h, a)
        if obj.n_action_dims > 1:
            _digest(h, obj.action_shape)
    elif type(obj).__name__ == "ChunkedMDP":       # an opened store: its content checksums
        h.update(f"store:{obj.fingerprint()}".encode())
    elif isinstance(obj, FourierBasis):
        key = (obj.n_actions, obj.cutoff, obj.max_frequency, obj.kind)
        if obj.n_dims > 1 or obj.band != "max":   # 1-D fingerprints stay as they were
            key += (obj.action_shape, obj.band)
        h.update(repr(key).encode())
    elif isinstance(obj, Target):
        h.update(obj.name.encode())
        _digest(h, obj.filter)
    elif isinstance(obj, np.ndarray):
        h.update(str((obj.dtype, obj.shape)).encode())
        h.update(np.ascontiguousarray(obj).tobytes())
    elif callable(obj):
        try:
            h.update(pickle.dumps(obj))
        except (pickle.PicklingError, AttributeError, TypeError):
            code = getattr(obj, "__code__", None)  # a lambda: its bytecode and constants
            h.update(repr((getattr(obj, "__qualname__", type(obj).__name__),
                           code.co_code if code else None,
                           code.co_consts if code else None)).encode())
    else:
        h.update(repr(obj).encode())


def _config_digest(mdp, basis, targets, options, mdp_hash=None) -> str:
    """A fingerprint of everything a point's result depends on besides the point itself,
    so a results file is never resumed with another MDP, basis, target set or option
    (``mdp_hash``: :func:`_hashed` of ``mdp``, when already computed)."""
    h = (mdp_hash or _hashed(mdp)).copy()
    _digest(h, basis)
    for t in targets:
        _digest(h, t if isinstance(t, (str, Target)) else np.asarray(t, dtype=float))
    for key in sorted(options):
        h.update(key.encode())
        val = options[key]
        if isinstance(val, dict):
            for k2 in sorted(val):
                h.update(k2.encode())
                _digest(h, val[k2])
        else:
            _digest(h, val)
    return h.hexdigest()[:16]


def _hashed(obj):
    """A sha1 object fed with ``obj`` (:func:`_digest`)."""
    h = hashlib.sha1()
    _digest(h, obj)
    return h


def _fingerprint(obj) -> str:
    return _hashed(obj).hexdigest()[:16]


def _sweep_settings(mdp, basis, targets, options, mdp_print: str | None = None) -> dict:
    """The configuration of a sweep in readable form, recorded in its results file.

    Two sweeps may share a results file only when these agree (the grid values and the
    densities swept may differ: they are points, keyed one by one). ``mdp_print``: the
    MDP's :func:`_fingerprint`, when already computed.
    """
    mdp_print = mdp_print or _fingerprint(mdp)
    if isinstance(mdp, TabularMDP):
        m = dict(mdp=f"sha1:{mdp_print}", n_states=mdp.n_states,
                 n_actions=mdp.n_actions, discount=mdp.discount, grid=mdp.grid)
    else:
        m = dict(mdp=f"factory {getattr(mdp, '__qualname__', type(mdp).__name__)} "
                     f"sha1:{mdp_print}")
    out = dict(m, basis=basis.kind, basis_actions=basis.n_actions, cutoff=basis.cutoff,
               max_frequency=basis.max_frequency, band=basis.band,
               action_shape=list(basis.action_shape),
               targets=[_target_name(t) for t in targets] if targets else [],
               # (a spec string such as "sinc:2" builds its filter per point: none here)
               target_filters=_fingerprint([np.asarray(t.filter) for t in
                                            (Target.parse(x) for x in targets
                                             if not isinstance(x, str))
                                            if t.filter is not None]) if targets else None)
    for key in sorted(options):
        val = options[key]
        if isinstance(val, (int, float, str)) or val is None:
            out[key] = val
        elif isinstance(val, dict):
            out[key] = {k: f"sha1:{_fingerprint(v)}" for k, v in sorted(val.items())}
        elif isinstance(val, (list, tuple)) and all(isinstance(x, str) for x in val):
            out[key] = list(val)
        else:
            out[key] = f"sha1:{_fingerprint(np.asarray(val, dtype=float))}"
    return out


def _check_same_settings(path: Path, stored: dict | None, settings: dict) -> None:
    """Refuse to resume a results file written by another configuration, naming the
    first setting that differs."""
    if stored is None:
        raise ValidationError(
            f"results: {path} has no fourier_sac configuration record (not written by "
            "coupling_sweep, or by an older version), so it cannot be resumed safely; give "
            "another file, or overwrite=True (command line: --force) to start it anew")
    difference = first_difference(stored, settings)
    if difference is not None:
        raise ValidationError(
            f"results: {path} holds a sweep with another configuration ({difference}); "
            "resume only with the same settings, or give another file, or overwrite=True "
            "(command line: --force) to replace it")


def _read_results(path: Path, rows_per_point=None) -> pd.DataFrame:
    """The rows of a results file.

    A sweep killed while writing leaves at most its last point incomplete (points are
    appended one at a time and flushed): a last line cut short, or fewer rows than the
    point has targets (``rows_per_point(point_key)``). That point is removed from the file,
    so it is computed again and appends cleanly. Any other damage is reported, never
    parsed into wrong numbers.
    """
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        raw = raw[: raw.rfind(b"\n") + 1]
        path.write_bytes(raw)
    try:
        table = pd.read_csv(path, comment="#")
        if "point_key" not in table:
            raise ValueError("no point_key column")
        for key in pd.unique(table.point_key):
            if not isinstance(json.loads(key), dict):
                raise ValueError(f"point_key {key!r} is not a point")
    except (ValueError, TypeError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ValidationError(
            f"results: {path} is damaged and cannot be resumed ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); give another file, or "
            "overwrite=True (command line: --force) to start it anew") from None
    if rows_per_point is not None and len(table):
        last = table.point_key.iloc[-1]
        n = int((table.point_key == last).sum())
        if n < rows_per_point(last):
            lines = raw.splitlines(keepends=True)
            path.write_bytes(b"".join(lines[: len(lines) - n]))
            table = table.iloc[: len(table) - n]
    return table


def _targets_for(point: dict, targets, mdp, policy, basis):
    """The targets of a point; filter-length sweeps add the paper's sinc filter."""
    out = list(targets)
    if point.get("kind") == "filter_taps":
        # the policy's std, clipped to the filter's width range (Target.filter_std)
        out.append(Target.sinc(policy, mdp.grid, int(point["value"]),
                               action_shape=mdp.action_shape))
    return out


def _soft_optimal(mdp, T: float, seed, warm: dict):
    """The soft-optimal policy at ``T``, by soft policy iteration started from the
    ``Q*`` of the previous temperature of the same MDP (``warm``, the last point's
    ``seed``, ``T`` and result): neighbouring temperatures of a grid have close ``Q*``,
    and Newton's method from there takes about 1.7 instead of 3.2 steps (``S = 200``,
    100 temperatures). Same seed and temperature (another density): reused. Another
    seed (another MDP) starts cold, and only the last result is kept (points run seed
    after seed)."""
    same = "soft" in warm and warm["seed"] == seed
    if same and warm["T"] == T:
        return warm["soft"].policy
    soft = soft_value_iteration(mdp, T, q0=warm["soft"].q if same else None)
    warm.update(seed=seed, T=T, soft=soft)
    return soft.policy


def _run_point(mdp, basis: FourierBasis, point: dict, targets, options: dict,
               warm: dict | None = None) -> list[dict]:
    kind, value = point["kind"], point["value"]
    T = options["temperature"]
    replay_from = None
    if kind == "temperature":
        T = float(value)
        q = options.get("q")
        if q is None:
            policy = _soft_optimal(mdp, T, point.get("seed"), {} if warm is None else warm)
            if point["density"] == "replay":
                replay_from = soft_policy_iteration(mdp, T).policies
        else:
            policy = boltzmann_policy(q, T)
    elif kind == "std":
        means = options.get("means")
        if means is None:
            means = mdp.actions[np.argmax(mdp.rewards, axis=1)]
        std = np.full(mdp.n_states if mdp.n_action_dims == 1 else (mdp.n_states, 1),
                      float(value))
        policy = gaussian_policy(means, std, mdp.action_shape, mdp.grid)
    else:
        policy = options["policy"]
    if kind == "cutoff":
        shape = basis.action_shape if basis.n_dims > 1 else basis.n_actions
        basis = FourierBasis(shape, int(value), basis.max_frequency, basis.kind, basis.band)
    if warm is not None and warm.get("coupling_seed") != point.get("seed"):
        # another MDP: the coupling vectors of the last one are not kept
        for key in [k for k in warm if isinstance(k, tuple) and k[0] == "coupling"]:
            del warm[key]
        warm["coupling_seed"] = point.get("seed")
    dens_spec = options["density_arrays"].get(point["density"], point["density"])
    try:
        n = (density_by_name(mdp, policy, dens_spec, mixing=options["mixing"],
                             behaviour_factor=options["behaviour_factor"],
                             replay_from=replay_from)
             if isinstance(dens_spec, str) else np.asarray(dens_spec, dtype=float))
        rows = point_metrics(mdp, basis, policy, T, _targets_for(point, targets, mdp, policy,
                                                                  basis), n,
                             options.get("metrics"), warm=warm)
    except SingularSystemError:
        # a density with empty states (e.g. a greedy chain) makes every target singular
        wanted = check_metrics(options.get("metrics"))
        rows = [dict(target=_target_name(t), entropy=float(
            normalized_entropy(policy).mean()), **{c: np.nan for c in wanted[1:]})
            for t in targets]
        for r in rows:
            r.update(singular=True)
            if "diverges" in wanted:
                r.update(diverges=True)
    for r in rows:
        r.update(point_index=point["index"], parameter=kind, value=float(value),
                 density=point["density"], temperature=float(T), n_states=mdp.n_states,
                 n_actions=mdp.n_actions, discount=mdp.discount, basis=basis.kind,
                 band=basis.band, cutoff=basis.cutoff, max_frequency=basis.max_frequency)
        if "seed" in point:
            r["seed"] = point["seed"]
    return rows


def _target_name(target) -> str:
    """The name a target's rows carry (a spec string is its own name)."""
    if isinstance(target, Target):
        return target.name
    if isinstance(target, str):
        return target
    return Target.parse(target).name


def _check_grid_values(kind: str, values) -> list:
    """The grid of a sweep: a non-empty list of numbers; temperatures and stds finite and
    >= 0, cutoffs and filter lengths integers >= 0 (a 1.5 is refused, not truncated)."""
    if not isinstance(values, (str, bytes)) and hasattr(values, "__iter__") and not hasattr(
            values, "__len__"):
        values = list(values)                   # a generator
    if isinstance(values, (str, bytes)) or np.ndim(values) != 1 or len(values) == 0:
        raise ValidationError(f"{kind}s must be a non-empty sequence of numbers, got "
                              f"{values!r}")
    if kind in ("cutoff", "filter_taps"):
        # whole numbers (2.0 is 2); 1.5 is refused, never truncated
        whole = [int(v) if isinstance(v, numbers.Real) and not isinstance(v, bool)
                 and float(v).is_integer() else v for v in values]
        return [check_int(v, f"{kind}s", minimum=0 if kind == "cutoff" else 1)
                for v in whole]
    return [check_real(v, f"{kind}s", low=0.0) for v in values]


def _run_chunk(mdp, basis, points, targets, options, warm: dict | None = None):
    """The rows of consecutive points; ``warm`` carries the last soft-optimal ``Q*`` and
    each target's top coupling vector from one point to the next (a fresh one per chunk
    by default)."""
    warm = {} if warm is None else warm
    out = []
    for p in points:
        m = mdp(p["seed"]) if callable(mdp) else mdp
        out.append((_point_key(p), _run_point(m, basis, p, targets, options, warm)))
    return out


def coupling_sweep(mdp: TabularMDP | Callable[[int], TabularMDP], basis: FourierBasis,
                   temperatures: Sequence[float] | None = None, *,
                   targets: Sequence = ("classic", "bandlimited"),
                   density="on-policy", q: np.ndarray | None = None,
                   stds: Sequence[float] | None = None, means: np.ndarray | None = None,
                   cutoffs: Sequence[int] | None = None,
                   filter_taps: Sequence[int] | None = None,
                   policy: np.ndarray | None = None, temperature: float = 0.0,
                   seeds: Sequence[int] | None = None, mixing: float = 0.1,
                   behaviour_factor: float = 4.0, executor: Executor | None = None,
                   workers: int | None = None, results: str | os.PathLike | None = None,
                   overwrite: bool = False, progress: bool | None = None,
                   metrics: Sequence[str] | None = None) -> pd.DataFrame:
    """Sweep the coupling and fixed-point metrics over a grid of policies.

    Exactly one grid is given:

    - ``temperatures``: the Boltzmann policy of the soft-optimal ``Q*`` at each
      temperature (or of ``q`` if given), evaluated at that temperature. ``Q*`` is
      found by soft policy iteration started from the previous temperature's ``Q*``
      on the same worker (to the solver's tolerance, a relative Bellman residual of
      ``1e-10``, so tables from different worker counts or resumed runs agree to about
      that, not bit for bit);
    - ``stds``: discretised Gaussian policies with those standard deviations (means
      ``means``, default the reward's argmax per state), evaluated at ``temperature``;
    - ``cutoffs``: the fixed ``policy`` with the basis re-split at each cutoff;
    - ``filter_taps``: the fixed ``policy`` with the paper's sinc filter of ``2 taps + 1``
      taps (:meth:`~fourier_sac.targets.Target.sinc`: std from the policy, per state) added
      as a target ``"sinc K=<taps>"``.

    Where ``coupling_norm`` needs Lanczos (above the dense size, when the coupling is not
    local), each point starts it from the previous point's top vector on the same worker
    (:func:`~fourier_sac.spectral.coupling_norm_pair`; that of the same MDP, seed and
    target). Lanczos stops at a relative residual of ``1e-7``, so this column, too,
    depends on the worker count and on where a run was resumed below that accuracy:
    by about ``1e-11`` relative in the cases measured (``S = 10^4``), by up to ``5e-8``
    relative where the top singular values of ``Gamma^LH`` are clustered.

    Parameters
    ----------
    mdp : TabularMDP or callable ``seed -> TabularMDP``
        A callable with ``seeds`` sweeps many random MDPs (column ``seed``); aggregate
        them with :func:`aggregate_quantiles`.
    basis : FourierBasis
    targets : sequence of target specs
        ``"classic"``, ``"bandlimited"``, filter arrays or :class:`~fourier_sac.Target`.
    density : str, (S, A) ndarray, or a sequence of them
        A name of :data:`~fourier_sac.densities.DENSITY_NAMES`: ``"on-policy"``;
        ``"discounted"``; ``"mixed"`` (the stationary density of the policy mixed with a
        ``mixing`` exploration floor); ``"behaviour"`` (of the broader policy
        ``pi^(1/behaviour_factor)``, the Boltzmann policy at ``behaviour_factor`` times the
        temperature); ``"replay"`` (a mixture of the stationary densities of the policies
        soft policy iteration visits from the uniform policy, what a replay buffer
        holds; for non-temperature grids a geometric path from uniform to the policy);
        or an array. A sequence sweeps over densities too.
    executor : concurrent.futures.Executor, optional
        Where to run points (e.g. ``client.get_executor()`` of ``dask.distributed``).
        Default: a local process pool of ``workers`` processes for 32 points or more
        (``workers`` defaults to the CPU count), serial otherwise.
    results : path, optional
        A CSV file that finished points are appended to as they complete; points already
        in it are skipped, so an interrupted sweep resumes where it stopped and returns
        the same table as an uninterrupted one (to the solvers' tolerances, above). Its
        first line records the sweep's configuration
        (:func:`fourier_sac.provenance.read_provenance`); a file written by another
        configuration (MDP, basis, targets, options) is refused with the first differing
        setting named. The grid values and densities may differ: a
        larger grid resumes the points it shares.
    overwrite : bool
        Replace a ``results`` file written by another configuration instead of
        refusing it.
    progress : bool, optional
        A progress bar (default: on for 20 points or more).
    metrics : sequence of str, optional
        The metric columns to compute (names of :data:`METRIC_COLUMNS`; ``entropy`` and
        ``singular`` are always there). Default: all. ``singular`` flags a point where a
        fixed point, or a metric asked for (the low system behind ``coupling_norm`` and
        ``mll_condition``), has no unique value; a low system singular where the whole
        one is not flags every target of the point, and only when those metrics are
        asked for. A point then costs little more
        than its floor (the soft-optimal policy, the exact ``Q^pi`` when an error is
        asked for, one solve per target); a results file records the list and is
        resumed only by a sweep asking for the same.

    Returns
    -------
    pandas.DataFrame
        One row per (point, target): ``parameter``, ``value``, ``temperature``,
        ``density``, ``target``, the problem and basis (:data:`SETTING_COLUMNS`) and
        :data:`METRIC_COLUMNS` (``coupling_norm`` is the
        spectral norm of ``Gamma^LH``, ``radius`` the spectral radius of projected value
        iteration, ``singular`` / ``diverges`` the flags).

    Examples
    --------
    >>> import fourier_sac as fs
    >>> mdp = fs.garnet(10, 16, rng=0)
    >>> basis = fs.FourierBasis(16, cutoff=1, max_frequency=4)
    >>> df = coupling_sweep(mdp, basis, temperatures=[0.5, 5000.0], progress=False)
    >>> list(df.columns[:5])
    ['parameter', 'value', 'temperature', 'density', 'target']
    >>> hot = df[df.value == 5000.0]
    >>> bool(hot.coupling_norm.max() < 1e-3)     # near-uniform policy: coupling vanishes
    True
    """
    grids = {k: v for k, v in dict(temperature=temperatures, std=stds, cutoff=cutoffs,
                                   filter_taps=filter_taps).items() if v is not None}
    if len(grids) != 1:
        raise ValidationError("give exactly one of temperatures, stds, cutoffs or filter_taps, "
                         f"got {sorted(grids) or 'none'}")
    (kind, values), = grids.items()
    values = _check_grid_values(kind, values)
    if not callable(mdp) or isinstance(mdp, TabularMDP):   # (a factory's MDPs: when built)
        check_mdp(mdp)
    if isinstance(targets, (str, Target)) or not (targets := list(targets)):
        raise ValidationError(f"targets must be a non-empty list of targets, e.g. "
                              f"['classic', 'bandlimited'], got {targets!r}")
    if not isinstance(density, str) and not hasattr(density, "shape"):
        density = list(density)
        if not density:
            raise ValidationError("density must be a density name, an (S, A) array or a "
                                  "non-empty list of them, got an empty list")
    if seeds is not None:
        if isinstance(seeds, (str, bytes)) or not (seeds := list(seeds)):
            raise ValidationError(f"seeds must be a non-empty list of integers >= 0, got "
                                  f"{seeds!r}")
        seeds = [check_int(s, "seeds", minimum=0) for s in seeds]
    if workers is not None:
        workers = check_int(workers, "workers", minimum=1)
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ValidationError(f"executor must be a concurrent.futures Executor (with "
                              f"submit), got {type(executor).__name__}")
    wanted = check_metrics(metrics)
    if kind in ("cutoff", "filter_taps") and policy is None:
        raise ValidationError(f"a {kind} sweep needs a fixed policy")
    if callable(mdp) and not isinstance(mdp, TabularMDP) and seeds is None:
        raise ValidationError("an MDP factory needs seeds")
    densities = [density] if isinstance(density, str) or hasattr(density, "shape") else list(
        density)
    density_arrays, density_names = {}, []
    for i, dspec in enumerate(densities):
        if isinstance(dspec, str):
            density_names.append(check_density_name(dspec))
        else:
            name = f"array{i}"
            density_arrays[name] = np.asarray(dspec, dtype=float)
            density_names.append(name)
    seed_list = [None] if seeds is None else [int(s) for s in seeds]
    points = []
    for seed in seed_list:
        for dname in density_names:
            for v in values:
                p = dict(kind=kind, value=float(v), density=dname)
                if seed is not None:
                    p["seed"] = seed
                p["index"] = len(points)
                points.append(p)
    options = dict(temperature=float(temperature), q=q, means=means, policy=policy,
                   mixing=mixing, behaviour_factor=behaviour_factor,
                   density_arrays=density_arrays)
    if wanted != METRIC_COLUMNS:   # (absent for all: the records of earlier sweeps hold)
        options["metrics"] = list(wanted)
    target_list = list(targets)
    mdp_hash = _hashed(mdp)         # (the MDP's arrays read once for both records)
    config = _config_digest(mdp, basis, target_list, options, mdp_hash)
    # the densities are part of the configuration: a file is resumed only by a sweep over
    # the same ones (the grid values may grow)
    settings = dict(_sweep_settings(mdp, basis, target_list, options,
                                    mdp_hash.hexdigest()[:16]),
                    densities=list(density_names), config=config)
    for p in points:
        p["config"] = config
    done: dict[str, list[dict]] = {}
    path = Path(results) if results is not None else None
    if path is not None and path.exists() and path.stat().st_size > 0:
        stored = read_provenance(path)
        if overwrite and (stored is None or stored.get("settings") != settings):
            path.unlink()
        else:
            _check_same_settings(path, None if stored is None else stored.get("settings"),
                                 settings)

            def rows_per_point(key):
                return len(target_list) + (json.loads(key).get("kind") == "filter_taps")

            old = _read_results(path, rows_per_point)
            for key, grp in old.groupby("point_key", sort=False):
                done[key] = grp.drop(columns="point_key").to_dict("records")
    todo = [p for p in points if _point_key(p) not in done]
    show = (len(points) >= 20) if progress is None else progress
    bar = None
    if show:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(points), initial=len(points) - len(todo), desc="coupling sweep")

    def finish(key, rows):
        done[key] = rows
        if path is not None:
            frame = pd.DataFrame(rows).reindex(columns=list(ROW_COLUMNS))
            frame.insert(0, "point_key", key)
            append_csv_rows(path, frame, settings)
        if bar is not None:
            bar.update(1)

    factory = callable(mdp) and not isinstance(mdp, TabularMDP)
    picklable = True
    if factory:
        try:
            pickle.dumps(mdp)
        except (pickle.PicklingError, AttributeError, TypeError):
            picklable = False
    if executor is not None and not picklable:
        raise ValidationError("mdp: an MDP factory run on an executor must be picklable (a "
                         "module-level function or functools.partial, not a lambda)")
    own_pool = None
    if executor is None and todo and picklable:
        n_workers = workers if workers is not None else (os.cpu_count() or 1)
        if n_workers > 1 and len(todo) >= 32:
            own_pool = executor = ProcessPoolExecutor(n_workers)
    try:
        if executor is None:
            warm: dict = {}
            for p in todo:
                for key, rows in _run_chunk(mdp, basis, [p], target_list, options, warm):
                    finish(key, rows)
        else:
            n_workers = workers or getattr(executor, "_max_workers", None) or 2
            size = max(1, min(4, math.ceil(len(todo) / (4 * n_workers))))
            futures = [executor.submit(_run_chunk, mdp, basis, todo[i:i + size], target_list,
                                       options) for i in range(0, len(todo), size)]
            for fut in as_completed(futures):
                for key, rows in fut.result():
                    finish(key, rows)
    finally:
        if own_pool is not None:
            own_pool.shutdown(cancel_futures=True)
        if bar is not None:
            bar.close()
    if path is not None:
        # the table is always read back from the file, so a resumed sweep and an
        # uninterrupted one return identical values
        table = _read_results(path)
        keys = {_point_key(p): p["index"] for p in points}
        table = table[table.point_key.isin(keys)]
        # indices of this call's grid (a resumed file may hold points of a smaller grid)
        table = table.assign(point_index=table.point_key.map(keys)).drop(columns="point_key")
    else:
        table = pd.DataFrame([r for p in points for r in done[_point_key(p)]]).reindex(
            columns=list(ROW_COLUMNS))
    order = {t: i for i, t in enumerate(pd.unique(table.target))}
    table = table.assign(_t=table.target.map(order)).sort_values(["point_index", "_t"])
    front = ["parameter", "value", "temperature", "density", "target"]
    if seeds is not None:
        front.insert(0, "seed")
        table["seed"] = table["seed"].astype(int)
    rest = [c for c in wanted if c in table]
    table = table[front + list(SETTING_COLUMNS) + rest].reset_index(drop=True)
    table["singular"] = table["singular"].astype(bool)
    if "diverges" in table:
        table["diverges"] = table["diverges"].astype(bool)
    return table


def aggregate_quantiles(df: pd.DataFrame, by: Sequence[str] = ("value", "target"),
                        columns: Sequence[str] = ("coupling_norm", "error"),
                        quantiles: Sequence[float] = (0.1, 0.5, 0.9)) -> pd.DataFrame:
    """Quantiles over seeds (or anything not in ``by``): one row per group and quantile.

    Examples
    --------
    >>> df = pd.DataFrame(dict(value=[1, 1, 1], target="classic", error=[1.0, 2.0, 3.0]))
    >>> aggregate_quantiles(df, columns=["error"], quantiles=[0.5])
       value   target  quantile  error
    0      1  classic       0.5    2.0
    """
    grouped = df.groupby(list(by), sort=True)[list(columns)]
    out = grouped.quantile(list(quantiles))
    out.index = out.index.set_names(list(by) + ["quantile"])
    return out.reset_index()
