"""Which target critic the projected Bellman equation bootstraps from.

Every target of the theory is a linear map ``G`` from coefficients ``omega`` to a
target critic ``G omega``: classic ``G = Phi``; band-limited ``G = [Phi^L | 0]`` (the
ideal low-pass); filtered ``G = (I_S kron H) Phi`` for an action-axis filter ``H``,
shared ``(A, A)`` or one per state ``(S, A, A)``. The solvers only need, per state, the
row vector ``m_s = pi(.|s)^T H_s phi`` (masked to the low columns for the band-limited
target), so a :class:`Target` supplies exactly that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_float_array
from .basis import FourierBasis

__all__ = ["Target", "TARGET_NAMES"]

TARGET_NAMES = ("classic", "bandlimited", "filtered")


@dataclass(frozen=True, eq=False)
class Target:
    """A target map ``G``.

    Parameters
    ----------
    kind : {"classic", "bandlimited", "filtered"}
    filter : (A, A) or (S, A, A) ndarray, optional
        The action-axis filter ``H`` of a filtered target, ``(H q)[a] = sum_b H[a, b] q[b]``.
    label : str, optional
        Name used in tables (defaults to ``kind``).

    Examples
    --------
    >>> Target.parse("bandlimited").name
    'bandlimited'
    >>> Target.parse(np.eye(4), n_actions=4).kind
    'filtered'
    """

    kind: str
    filter: np.ndarray | None = None
    label: str | None = None

    def __post_init__(self):
        if self.kind not in TARGET_NAMES:
            raise ValueError(f"target must be one of {TARGET_NAMES} or a filter array, "
                             f"got {self.kind!r}")
        if self.kind == "filtered":
            if self.filter is None:
                raise ValueError("a filtered target needs a filter array H")
            H = as_float_array(self.filter, "target filter", ndim=(2, 3))
            if H.shape[-1] != H.shape[-2]:
                raise ValueError(f"target filter must be (A, A) or (S, A, A), got shape {H.shape}")
            object.__setattr__(self, "filter", H)
        elif self.filter is not None:
            raise ValueError(f"a {self.kind} target takes no filter")

    @classmethod
    def parse(cls, spec, n_states: int | None = None, n_actions: int | None = None) -> Target:
        """Make a Target from ``"classic"``, ``"bandlimited"``, a filter array or a Target.

        Shapes are checked against ``n_states`` and ``n_actions`` when given.
        """
        if isinstance(spec, Target):
            t = spec
        elif isinstance(spec, str):
            if spec not in ("classic", "bandlimited"):
                raise ValueError(
                    f"target must be 'classic', 'bandlimited', an (A, A) or (S, A, A) filter "
                    f"array or a Target, got {spec!r}"
                )
            t = cls(spec)
        else:
            t = cls("filtered", np.asarray(spec))
        if t.kind == "filtered":
            H = t.filter
            if n_actions is not None and H.shape[-1] != n_actions:
                raise ValueError(f"target filter must act on {n_actions} actions, got shape "
                                 f"{H.shape}")
            if H.ndim == 3 and n_states is not None and H.shape[0] != n_states:
                raise ValueError(f"a per-state target filter must have {n_states} states, got "
                                 f"shape {H.shape}")
        return t

    @classmethod
    def parse_many(cls, specs, n_states: int | None = None,
                   n_actions: int | None = None) -> list[Target]:
        """:meth:`parse` each of a sequence of specs (a single spec counts as one).

        Examples
        --------
        >>> [t.name for t in Target.parse_many(["classic", "bandlimited"])]
        ['classic', 'bandlimited']
        """
        if isinstance(specs, (str, Target, np.ndarray)):
            specs = [specs]
        out = [cls.parse(t, n_states, n_actions) for t in specs]
        if not out:
            raise ValueError("targets must name at least one target, got an empty sequence")
        return out

    @property
    def name(self) -> str:
        return self.label or self.kind

    def mean_features(self, policy: np.ndarray, basis: FourierBasis) -> np.ndarray:
        """``m_s = pi(.|s)^T H_s phi`` (masked for band-limited), ``(S, K)``.

        ``v(s') = m_{s'} . omega_{s'}`` is the next-state value the target sees.
        """
        phi = basis.matrix
        if self.kind == "filtered":
            H = self.filter
            piH = policy @ H if H.ndim == 2 else np.einsum("sa,sab->sb", policy, H)
            return piH @ phi
        m = policy @ phi
        if self.kind == "bandlimited":
            m[:, basis.n_low :] = 0.0
        return m

    def critic(self, omega: np.ndarray, basis: FourierBasis) -> np.ndarray:
        """The target critic ``(G omega)(s, .)``, ``(S, A)``, for coefficients ``(S, K)``."""
        phi = basis.matrix
        if self.kind == "bandlimited":
            return omega[:, : basis.n_low] @ basis.low.T
        q = omega @ phi.T
        if self.kind == "classic":
            return q
        H = self.filter
        return q @ H.T if H.ndim == 2 else np.einsum("sab,sb->sa", H, q)

    def action_map(self, basis: FourierBasis, n_states: int) -> np.ndarray:
        """Per-state matrices ``G_s`` with ``(G omega)(s, .) = G_s omega_s``, ``(S, A, K)``."""
        phi = basis.matrix
        if self.kind == "classic":
            return np.broadcast_to(phi, (n_states,) + phi.shape).copy()
        if self.kind == "bandlimited":
            g = phi.copy()
            g[:, basis.n_low :] = 0.0
            return np.broadcast_to(g, (n_states,) + g.shape).copy()
        H = self.filter
        g = H @ phi
        return g if g.ndim == 3 else np.broadcast_to(g, (n_states,) + g.shape).copy()
