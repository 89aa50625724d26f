"""Which target critic the projected Bellman equation bootstraps from.

Every target of the theory is a linear map ``G`` from coefficients ``omega`` to a
target critic ``G omega``: classic ``G = Phi``; band-limited ``G = [Phi^L | 0]`` (the
ideal low-pass); filtered ``G = (I_S kron H) Phi`` for an action-axis filter ``H``,
shared ``(A, A)`` or one per state ``(S, A, A)``. The solvers only need, per state, the
row vector ``m_s = pi(.|s)^T H_s phi`` (masked to the low columns for the band-limited
target), so a :class:`Target` supplies exactly that.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ._repr import one_line, shape
from ._validation import as_float_array, check_action_shape
from .basis import FourierBasis
from .errors import ValidationError, ValidationTypeError
from .filters import gaussian_kernel_filter, separable_sinc_filter, sinc_filter
from .policies import policy_std

__all__ = ["Target", "TARGET_NAMES", "TARGET_SPECS", "FILTER_STD_MIN", "FILTER_STD_MAX"]

TARGET_NAMES = ("classic", "bandlimited", "filtered")

#: The target specs :meth:`Target.parse_spec` reads (in ``sinc:TAPS``, ``TAPS`` is the sinc
#: half-length ``taps``; the spec keeps the paper's letter).
TARGET_SPECS = ("classic", "bandlimited", "sinc:TAPS", "gaussian")

#: Smallest policy std a policy-adaptive filter uses: a (near-)deterministic policy has
#: std 0, where the filter would collapse to the identity and the std to a division by 0.
FILTER_STD_MIN = 1e-3
#: Largest policy std a policy-adaptive filter uses. The sinc taps sit at
#: ``delta_k = 2 std k / taps`` (:func:`~fourier_sac.filters.sinc_shifts`), so at
#: ``std = 0.5`` they span ``|delta| <= 1``: the whole periodic axis (a circle of length
#: 2), with the cutoff ``pi / (2 std) = pi`` at the lowest non-constant DFT mode. A wider
#: std would wrap weighted taps past the antipode and alias; the circular std of a
#: near-uniform periodic policy grows without bound (about 11.8 at the uniform policy).
#: (The std of the uniform law on [-1, 1], ``1/sqrt(3) = 0.577``, once used instead, is a
#: property of a policy, not of the filter, and lets ``taps >= 8`` wrap.)
FILTER_STD_MAX = 0.5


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
            raise ValidationError(f"target must be one of {TARGET_NAMES} or a filter array, "
                             f"got {self.kind!r}")
        if self.kind == "filtered":
            if self.filter is None:
                raise ValidationError("a filtered target needs a filter array H")
            H = as_float_array(self.filter, "target filter", ndim=(2, 3))
            if H.shape[-1] != H.shape[-2]:
                raise ValidationError(
                    f"target filter must be (A, A) or (S, A, A), got shape {H.shape}")
            object.__setattr__(self, "filter", H)
        elif self.filter is not None:
            raise ValidationError(f"a {self.kind} target takes no filter")

    def __repr__(self) -> str:
        parts = [repr(self.kind)]
        if self.filter is not None:
            parts.append(f"filter={shape(self.filter)}")
        if self.label is not None:
            parts.append(f"label={self.label!r}")
        return one_line(self, *parts)

    @classmethod
    def parse(cls, spec, n_states: int | None = None, n_actions: int | None = None, *,
              policy: np.ndarray | None = None, grid: str = "periodic",
              action_shape: tuple | None = None) -> Target:
        """Make a Target from ``"classic"``, ``"bandlimited"``, a filter array or a Target.

        Shapes are checked against ``n_states`` and ``n_actions`` when given. With the
        evaluated ``policy`` (and its grid and action shape), the policy-adaptive specs
        ``"sinc:TAPS"`` and ``"gaussian"`` of :meth:`parse_spec` are understood too.

        Examples
        --------
        >>> pi = np.full((2, 8), 1 / 8)
        >>> Target.parse("sinc:2", 2, 8, policy=pi).name
        'sinc:2'
        """
        if isinstance(spec, Target):
            t = spec
        elif isinstance(spec, str) and policy is not None and spec not in (
                "classic", "bandlimited"):
            parsed = cls.parse_spec(spec, policy, grid, arg="target", action_shape=action_shape)
            if len(parsed) != 1:
                raise ValidationError(f"target must name one target, got {spec!r}")
            t = parsed[0]
        elif isinstance(spec, str):
            if spec == "gaussian" or spec.startswith("sinc:"):
                raise ValidationError(
                    f"target {spec!r} adapts to the policy: give policy= (the filter's width "
                    "is the policy's std per state); the form is sinc:TAPS or gaussian")
            if spec not in ("classic", "bandlimited"):
                raise ValidationError(
                    f"target must be 'classic', 'bandlimited', an (A, A) or (S, A, A) filter "
                    f"array or a Target, got {spec!r}"
                )
            t = cls(spec)
        elif isinstance(spec, numbers.Number):
            # e.g. a temperature passed where noise_gain and td_rates now take the target
            raise ValidationTypeError(
                f"target must be 'classic', 'bandlimited', an (A, A) or (S, A, A) filter "
                f"array or a Target, got the number {spec!r}"
            )
        elif spec is None or sp.issparse(spec):
            raise ValidationTypeError(
                f"target must be 'classic', 'bandlimited', an (A, A) or (S, A, A) filter "
                f"array (dense) or a Target, got {type(spec).__name__}")
        else:
            t = cls("filtered", np.asarray(spec))
        if t.kind == "filtered":
            H = t.filter
            if n_actions is not None and H.shape[-1] != n_actions:
                raise ValidationError(f"target filter must act on {n_actions} actions, got shape "
                                 f"{H.shape}")
            if H.ndim == 3 and n_states is not None and H.shape[0] != n_states:
                raise ValidationError(f"a per-state target filter must have {n_states} states, got "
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
        if isinstance(specs, (str, Target, np.ndarray, numbers.Number)):
            specs = [specs]
        out = [cls.parse(t, n_states, n_actions) for t in specs]
        if not out:
            raise ValidationError("targets must name at least one target, got an empty sequence")
        return out

    @staticmethod
    def filter_std(policy: np.ndarray, grid: str = "periodic",
                   action_shape: tuple | None = None) -> np.ndarray:
        """The per-state width of the policy-adaptive filters: the policy's std, clipped.

        ``policy_std(policy, grid, action_shape)`` clipped to
        ``[FILTER_STD_MIN, FILTER_STD_MAX]`` = ``[1e-3, 0.5]``: the floor keeps
        deterministic policies finite, the cap keeps the sinc taps (at
        ``|delta| <= 2 std``) inside the periodic axis; see :data:`FILTER_STD_MAX`. On a
        product grid (``action_shape`` of ``d >= 2`` axes) the std of each axis'
        marginal, clipped the same way, ``(S, d)``.

        Examples
        --------
        >>> Target.filter_std(np.full((2, 8), 1 / 8))    # uniform: capped
        array([0.5, 0.5])
        >>> Target.filter_std(np.eye(8)[:1])               # deterministic: floored
        array([0.001])
        >>> Target.filter_std(np.eye(8)[:1], action_shape=(4, 2))
        array([[0.001, 0.001]])
        """
        pi = as_float_array(policy, "policy", ndim=2)
        return np.clip(policy_std(pi, grid, action_shape), FILTER_STD_MIN, FILTER_STD_MAX)

    @classmethod
    def sinc(cls, policy: np.ndarray, grid: str, taps: int, *, normalize: bool = True,
             label: str | None = None, action_shape: tuple | None = None) -> Target:
        """The paper's sinc-filter target with the policy's own width in every state.

        The filter :func:`~fourier_sac.filters.sinc_filter` has ``2 taps + 1`` taps at
        shifts ``delta_k = 2 std k / taps`` with weights ``sinc(k / taps)``, and one
        width per state, ``std = Target.filter_std(policy, grid)``: the policy's std
        (:func:`~fourier_sac.policies.policy_std`) clipped to
        ``[FILTER_STD_MIN, FILTER_STD_MAX] = [1e-3, 0.5]``. The cap 0.5 is the largest
        std whose taps stay inside the periodic axis (``|delta| <= 1`` on a circle of
        length 2); the circular std of a near-uniform periodic policy is unbounded, and
        wider taps would wrap around the circle and alias. The same clip applies on an
        interval grid, so that the target is one function of the policy.

        On a product grid (``action_shape`` of ``d >= 2`` axes) the filter is the paper's
        separable one as the deep runner applies it,
        :func:`~fourier_sac.filters.separable_sinc_filter`, with one width per state and
        axis: the std of the policy's marginal on that axis, clipped the same way
        (:meth:`filter_std`).

        Parameters
        ----------
        policy : (S, A) ndarray
        grid : {"periodic", "interval"}
            The action grid's geometry (``mdp.grid``).
        taps : int
            The half-length of the filter, ``>= 1`` (the paper's ``K``).
        normalize : bool
            Unit DC gain (the default; the raw weights inflate the discount).
        label : str, optional
            Default ``"sinc K=<taps>"``.
        action_shape : tuple of int, optional
            The product grid ``(A_1, ..., A_d)`` (``mdp.action_shape``), with
            ``A_1 ... A_d = A``; default one axis of ``A`` actions.

        Examples
        --------
        >>> pi = np.full((3, 8), 1 / 8)
        >>> t = Target.sinc(pi, "periodic", 2)
        >>> t.name, t.filter.shape
        ('sinc K=2', (3, 8, 8))
        >>> bool(np.allclose(t.filter.sum(axis=-1), 1.0))
        True
        >>> Target.sinc(np.full((3, 32), 1 / 32), "periodic", 2, action_shape=(8, 4)).filter.shape
        (3, 32, 32)
        """
        pi = as_float_array(policy, "policy", ndim=2)
        if action_shape is None:
            H = sinc_filter(pi.shape[1], cls.filter_std(pi, grid), taps, grid=grid,
                            normalize=normalize)
        else:
            H = separable_sinc_filter(action_shape, cls.filter_std(pi, grid, action_shape),
                                      taps, grid=grid, normalize=normalize)
        return cls("filtered", H, label=label or f"sinc K={taps}")

    @classmethod
    def gaussian(cls, policy: np.ndarray, grid: str, label: str | None = None, *,
                 action_shape: tuple | None = None) -> Target:
        """The Gaussian policy-kernel target (Appendix B) with the policy's own width.

        ``(H q)[a] = E_{a' ~ N(x_a, std)}[q(a')]``
        (:func:`~fourier_sac.filters.gaussian_kernel_filter`), one width per state from
        :meth:`filter_std`, the same clipped std as :meth:`sinc`, so that the two
        filtered targets compare at the same width. On a product grid
        (``action_shape``) the product Gaussian with one width per state and axis.

        Examples
        --------
        >>> t = Target.gaussian(np.full((2, 8), 1 / 8), "periodic")
        >>> t.name, t.filter.shape
        ('gaussian', (2, 8, 8))
        >>> Target.gaussian(np.full((2, 8), 1 / 8), "interval", action_shape=(2, 4)).filter.shape
        (2, 8, 8)
        """
        pi = as_float_array(policy, "policy", ndim=2)
        if action_shape is None:
            H = gaussian_kernel_filter(pi.shape[1], cls.filter_std(pi, grid), grid=grid)
        else:
            shape = check_action_shape(action_shape)
            H = gaussian_kernel_filter(shape, cls.filter_std(pi, grid, shape), grid=grid)
        return cls("filtered", H, label=label or "gaussian")

    @classmethod
    def parse_spec(cls, text: str, policy: np.ndarray | None = None,
                   grid: str = "periodic", *, arg: str = "targets",
                   action_shape: tuple | None = None) -> list[Target]:
        """Targets from a comma-separated spec such as ``"classic,bandlimited,sinc:3"``.

        Each item is one of :data:`TARGET_SPECS`: ``classic``, ``bandlimited``,
        ``sinc:TAPS`` (:meth:`sinc` with ``taps = TAPS``) or ``gaussian`` (:meth:`gaussian`);
        the filtered targets are labelled by their spec (``"sinc:3"``) and need the
        evaluated ``policy`` and the grid. ``arg`` names the argument in error messages
        (e.g. ``"--targets"`` on a command line). ``action_shape`` (a product grid
        ``(A_1, ..., A_d)``, ``mdp.action_shape``) is passed on to the filtered targets.

        Raises
        ------
        ValueError
            Naming the argument, the rule and the value, e.g. ``targets: unknown target
            'foo'; known: classic, bandlimited, sinc:TAPS, gaussian``.

        Examples
        --------
        >>> pi = np.full((3, 8), 1 / 8)
        >>> [t.name for t in Target.parse_spec("classic, sinc:2,gaussian", pi)]
        ['classic', 'sinc:2', 'gaussian']
        >>> Target.parse_spec("foo")
        Traceback (most recent call last):
        ...
        fourier_sac.errors.ValidationError: targets: unknown target 'foo'; known: classic, \
bandlimited, sinc:TAPS, gaussian
        >>> Target.parse_spec("sinc:0", pi)
        Traceback (most recent call last):
        ...
        fourier_sac.errors.ValidationError: targets: sinc:TAPS needs an integer TAPS >= 1, \
got 'sinc:0'
        """
        if not isinstance(text, str):
            raise ValidationTypeError(f"{arg} must be a string such as 'classic,bandlimited', "
                                      f"got {type(text).__name__}")
        out = []
        for name in (s.strip() for s in text.split(",")):
            if not name:
                continue
            if name in ("classic", "bandlimited"):
                out.append(cls(name))
                continue
            if name != "gaussian" and not name.startswith("sinc:"):
                raise ValidationError(f"{arg}: unknown target {name!r}; known: "
                                      f"{', '.join(TARGET_SPECS)}")
            if policy is None:
                raise ValidationError(f"{arg}: {name!r} adapts to the policy, so it needs one; "
                                      "got policy=None")
            if name == "gaussian":
                out.append(cls.gaussian(policy, grid, label=name, action_shape=action_shape))
                continue
            taps = name.split(":", 1)[1]
            if not (taps.isdigit() and int(taps) >= 1):
                raise ValidationError(f"{arg}: sinc:TAPS needs an integer TAPS >= 1, got {name!r}")
            out.append(cls.sinc(policy, grid, int(taps), label=name, action_shape=action_shape))
        if not out:
            raise ValidationError(f"{arg}: give at least one target, got {text!r}")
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
