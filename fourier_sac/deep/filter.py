"""The paper's band-limiting filter on the target critics (section "A filter that adapts
to temperature values").

The next-state value of a target critic ``Q'`` is replaced by the separable sinc filter

    (h * Q')(s', a') = sum_{i=1..N_A} sum_{k=-taps..taps} w_{ik} Q'(s', tanh(u' + delta_{ik} e_i))

with ``u'`` the actor's pre-squash sample at ``s'`` (``a' = tanh(u')``), the paper's shift
``delta_{ik} = (k/taps) pi / w_cutoff_i`` and ``w_cutoff_i = pi / (2 sigma_i(s'))``, i.e.
``delta_{ik} = 2 sigma_i(s') k / taps``, where ``sigma_i(s')`` is the actor's pre-squash
standard deviation, and ``taps`` the half-length (the paper's ``K``). Shifting ``u'``
rather than ``a'`` keeps every shifted action inside ``(-1, 1)`` (the paper shifts "the
inverse logistic transform of the action").

Normalisation (a deliberate departure from the paper's raw weights): the paper's
``sinc(k/taps)`` weights sum to ``1 + 4/pi = 2.27`` at ``taps = 2`` per dimension, and
the sum over ``N_A`` dimensions multiplies that again, which would inflate the effective
discount ``gamma`` by the same factor and make the target diverge. Here
``w_{ik} = sinc(k/taps) / (N_A * sum_j sinc(j/taps))`` (:func:`fourier_sac.filters.sinc_weights`
divided by ``N_A``), so the weights over all dimensions and taps sum to 1 (unit DC gain):
a critic that does not depend on the action passes
unchanged. The ``N_A`` centre taps (``k = 0``) all evaluate the same action ``a'`` and
are merged into one evaluation of weight ``w_0 N_A``; the end taps ``|k| = taps`` have
``sinc(1) = 0`` and are skipped. A filter of half-length ``taps`` thus costs
``1 + 2 N_A (taps - 1)`` critic evaluations per next state, done in a single batched
forward pass.
"""

from __future__ import annotations

import numpy as np
import torch

# The separable sinc taps have one definition, in the numpy-only fourier_sac.filters
# (shared with the tabular filters); re-exported here.
from ..filters import filter_taps

__all__ = ["filter_taps", "filtered_value", "filtered_value_loop"]


def filtered_value(q_fn, obs: torch.Tensor, pre_action: torch.Tensor, std: torch.Tensor,
                   unit: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Filtered critic values at ``(s', a')``, all taps in one forward pass.

    Parameters
    ----------
    q_fn : callable
        ``q_fn(obs (M, obs_dim), action (M, N_A)) -> (C, M)`` for ``C`` critics
        (the twin critics give ``C = 2``).
    obs : (B, obs_dim) tensor
        Next states ``s'``.
    pre_action : (B, N_A) tensor
        Pre-squash next actions ``u'`` (``a' = tanh(u')``).
    std : (B, N_A) tensor
        The actor's pre-squash std ``sigma(s')``.
    unit, weights : (T, N_A) and (T,) tensors
        From :func:`filter_taps`.

    Returns
    -------
    (C, B) tensor
        ``sum_t weights[t] q_fn(s', tanh(u' + std * unit[t]))``.

    Examples
    --------
    A critic linear in the action is left unchanged by the symmetric filter at ``u' = 0``:

    >>> import torch
    >>> unit, w = (torch.as_tensor(x, dtype=torch.float32) for x in filter_taps(3, 2))
    >>> q = lambda o, a: (o.sum(1) + a.sum(1))[None]
    >>> obs, u = torch.ones(4, 3), torch.zeros(4, 2)
    >>> filtered_value(q, obs, u, torch.full((4, 2), 0.5), unit, w)
    tensor([[3., 3., 3., 3.]])
    """
    B, n = pre_action.shape
    T = unit.shape[0]
    if T == 1:
        return q_fn(obs, torch.tanh(pre_action))
    shifted = pre_action[:, None, :] + std[:, None, :] * unit[None, :, :]  # (B, T, N_A)
    taps_fn = getattr(q_fn, "forward_taps", None)
    if taps_fn is not None and not torch.is_grad_enabled():
        # a critic that shares the state part of its first layer among the taps
        return taps_fn(obs, torch.tanh(shifted)) @ weights
    actions = torch.tanh(shifted).reshape(B * T, n)
    obs_rep = obs[:, None, :].expand(B, T, obs.shape[1]).reshape(B * T, obs.shape[1])
    q = q_fn(obs_rep, actions)  # (C, B*T)
    return q.reshape(q.shape[0], B, T) @ weights


def filtered_value_loop(q_fn, obs, pre_action, std, taps: int) -> np.ndarray:
    """Reference implementation of the paper's formula as plain Python loops.

    One critic evaluation per (sample, dimension, tap), straight from eqs.
    (criticlossLOW)-(deltas) with ``w_cutoff = pi / (2 sigma)`` and the weights
    normalised as described in the module docstring. For tests only.

    Parameters
    ----------
    q_fn : callable
        ``q_fn(obs (obs_dim,), action (N_A,)) -> (C,)`` array-like, one state-action.
    obs, pre_action, std : (B, obs_dim), (B, N_A), (B, N_A) array_like

    Returns
    -------
    (C, B) ndarray
    """
    import math

    obs, pre_action, std = (np.asarray(x, dtype=float) for x in (obs, pre_action, std))
    B, n = pre_action.shape
    out = []
    for b in range(B):
        if taps == 0:
            out.append(np.asarray(q_fn(obs[b], np.tanh(pre_action[b])), dtype=float))
            continue
        raw = [1.0 if k == 0 else math.sin(math.pi * k / taps) / (math.pi * k / taps)
               for k in range(-taps, taps + 1)]
        raw[0] = raw[-1] = 0.0
        total = 0.0
        for i in range(n):
            w_cutoff = math.pi / (2.0 * std[b, i])
            for j, k in enumerate(range(-taps, taps + 1)):
                w = raw[j] / sum(raw) / n
                if w == 0.0:
                    continue
                u = pre_action[b].copy()
                u[i] += (k / taps) * math.pi / w_cutoff
                total = total + w * np.asarray(q_fn(obs[b], np.tanh(u)), dtype=float)
        out.append(total)
    return np.stack(out, axis=1)
