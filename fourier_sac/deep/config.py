"""Hyper-parameters of the deep SAC runner, as one frozen dataclass.

Every field carries its help text in ``metadata["help"]``; :mod:`fourier_sac.deep.cli`
turns the fields into command-line options, so the dataclass *is* the CLI reference.
Three presets fill in consistent values:

``standard``
    CleanRL's ``sac_continuous_action.py`` defaults (also :class:`SACConfig`'s defaults),
    except that the actor is updated at every step (the paper's "1 update per step").
``paper``
    The paper's Appendix A: discount 0.99, tau 0.005, learning rate 0.003 for every
    optimiser, batch 256, training starts at 5 000 steps, replay 1M, the actor loss on
    the mean of the twin critics, and the filter length per task (Hopper 7,
    HalfCheetah 9, the rest 5, i.e. ``filter_taps = 3, 4, 2``).
``fast``
    A small network for CPU tests and quick studies (two hidden layers of 64 units,
    training from step 1 000, learning rate 0.002, batch 128). It is plain SAC with
    smaller numbers, no algorithmic shortcut.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field

from ..errors import ValidationError

__all__ = ["SACConfig", "PRESETS", "preset", "paper_filter_taps"]


def _opt(default, help: str, **extra):
    return field(default=default, metadata={"help": help, **extra})


#: Fields that change how a run is reported or saved, not what it computes.
BOOKKEEPING = ("progress_every", "checkpoint_every", "torch_threads")


@dataclass(frozen=True)
class SACConfig:
    """Hyper-parameters of one SAC run (one environment, one seed).

    Examples
    --------
    >>> cfg = SACConfig(env="Pendulum-v1", steps=500, filter_taps=3)
    >>> cfg.filter_length
    7
    >>> cfg.replace(seed=4).seed
    4
    >>> SACConfig(filter_taps=7)
    Traceback (most recent call last):
    ...
    fourier_sac.errors.ValidationError: filter_taps must be 0 (plain SAC) or in 2..6 (the paper \
uses 2, 3, 4), got 7
    """

    # ----------------------------------------------------------------- experiment
    env: str = _opt("Pendulum-v1", "gymnasium environment id (continuous actions), or "
                    "'tabular:PATH' for the continuous-action lift of a TabularMDP saved "
                    "with TabularMDP.save")
    steps: int = _opt(100_000, "total environment steps")
    seed: int = _opt(0, "seed of every random number generator of the run")
    name: str = _opt("", "label of the run in tables and plots (default: derived from "
                     "the filter settings)")
    torch_threads: int = _opt(1, "torch.set_num_threads for this run (small networks are "
                              "fastest on 1 thread)")

    # ---------------------------------------------------------------- algorithm
    discount: float = _opt(0.99, "discount factor gamma")
    tau: float = _opt(0.005, "Polyak averaging coefficient of the target critics")
    batch_size: int = _opt(256, "minibatch size of every update")
    buffer_size: int = _opt(1_000_000, "replay buffer capacity (transitions)")
    learning_starts: int = _opt(5_000, "uniformly random actions and no updates before "
                                "this step")
    policy_lr: float = _opt(3e-4, "Adam learning rate of the actor")
    q_lr: float = _opt(1e-3, "Adam learning rate of the twin critics")
    alpha_lr: float = _opt(1e-3, "Adam learning rate of the log-temperature")
    lr_decay: bool = _opt(False, "decay every learning rate linearly to 0 at the last step "
                          "(torch.optim.lr_scheduler.LambdaLR): stochastic approximation "
                          "then converges instead of hovering at a noise floor")
    hidden: int = _opt(256, "units per hidden layer (actor and critics)")
    layers: int = _opt(2, "hidden layers (actor and critics)")
    autotune: bool = _opt(True, "tune the temperature to the target entropy -dim(A) "
                          "(otherwise keep --alpha fixed)")
    alpha: float = _opt(0.2, "initial (autotune) or fixed temperature")
    actor_q: str = _opt("min", "reduction of the twin critics in the actor loss: 'min' "
                        "(standard SAC) or 'mean' (the paper)", choices=("min", "mean"))

    critic: str = _opt("mlp", "critic model: 'mlp' (twin MLPs on [s, a]) or 'fourier-linear' "
                       "(one-hot state times the Fourier action features of the tabular "
                       "lift's grid, evaluated at a continuous action through the lift's "
                       "interpolation weights: Q = Phi omega on the grid; tabular: "
                       "environments only)", choices=("mlp", "fourier-linear"))
    cutoff: int = _opt(2, "low band of the fourier-linear critic's basis (every axis)")
    max_frequency: int = _opt(0, "highest frequency of the fourier-linear critic's basis "
                              "(0: the highest the grid holds, a complete basis)")
    freeze_actor: bool = _opt(False, "never update the actor or the temperature (policy "
                              "evaluation of the actor as initialised or loaded with "
                              "--actor-from, at temperature --alpha)")
    actor_from: str = _opt("", "load the actor's weights from this checkpoint (a run "
                           "directory, its checkpoint folder or a model.pt of an agent with "
                           "the same observation, action and network sizes)")

    # ------------------------------------------------------------------ targets
    filter_taps: int = _opt(0, "half-length of the band-limiting sinc filter on the target "
                            "critics (filter length 2 * taps + 1; 0 = plain SAC target)")
    smoothing_noise: float = _opt(0.0, "TD3 target policy smoothing: std of the clipped "
                                  "Gaussian noise added to the next action (0 = off)")
    smoothing_clip: float = _opt(0.5, "TD3 target policy smoothing: noise clip")

    # ---------------------------------------------------------- reward noise
    reward_noise: float = _opt(0.0, "stationary std of the self-correlated reward noise "
                               "(0 = off)")
    noise_grid: int = _opt(9, "grid points per action dimension of the reward noise")
    noise_length: float = _opt(0.5, "correlation length of the reward noise across the "
                               "action box [-1, 1]^d (L1 distance)")
    noise_theta: float = _opt(0.1, "mean reversion of the reward noise per episode: "
                              "correlation exp(-theta) between consecutive episodes")

    # ---------------------------------------------------------- bookkeeping
    max_episode_steps: int = _opt(0, "episode length limit (0 = the environment's own; "
                                  "tabular lifts default to 100)")
    eval_every: int = _opt(5_000, "steps between deterministic evaluations")
    eval_episodes: int = _opt(0, "episodes per deterministic evaluation (0 = none)")
    stop_return: float = _opt(float("nan"), "stop early once an evaluation mean reaches "
                              "this return (nan = never)")
    checkpoint_every: int = _opt(5_000, "steps between checkpoints (taken at the next "
                                 "episode end; 0 = none, an interrupted run restarts)")
    progress_every: int = _opt(0, "steps between progress lines on stderr (0 = quiet)")

    def __post_init__(self):
        def bad(name, rule, value):
            raise ValidationError(f"{name} must be {rule}, got {value!r}")

        ints_min = dict(steps=1, batch_size=1, buffer_size=1, learning_starts=0, hidden=1,
                        layers=1, torch_threads=1, noise_grid=1, max_episode_steps=0,
                        eval_every=1, eval_episodes=0, checkpoint_every=0, progress_every=0)
        for name, lo in ints_min.items():
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                bad(name, f"an integer >= {lo}", v)
        if (not isinstance(self.filter_taps, int) or not 0 <= self.filter_taps <= 6
                or self.filter_taps == 1):
            # filter_taps = 1 leaves only the centre tap (sinc(+-1) = 0): plain SAC, renamed
            bad("filter_taps", "0 (plain SAC) or in 2..6 (the paper uses 2, 3, 4)",
                self.filter_taps)
        if not 0.0 <= self.discount < 1.0:
            bad("discount", "in [0, 1)", self.discount)
        if not 0.0 < self.tau <= 1.0:
            bad("tau", "in (0, 1]", self.tau)
        for name in ("policy_lr", "q_lr", "alpha_lr"):
            if not 0 < getattr(self, name) < math.inf:
                bad(name, "finite and > 0", getattr(self, name))
        if not self.noise_length > 0:
            bad("noise_length", "> 0", self.noise_length)
        for name in ("alpha", "smoothing_noise", "smoothing_clip", "reward_noise",
                     "noise_theta"):
            if not 0 <= getattr(self, name) < math.inf:
                bad(name, "finite and >= 0", getattr(self, name))
        if self.autotune and not self.alpha > 0:
            bad("alpha", "> 0 with autotune (it initialises log alpha)", self.alpha)
        if self.actor_q not in ("min", "mean"):
            bad("actor_q", "'min' or 'mean'", self.actor_q)
        if self.critic not in ("mlp", "fourier-linear"):
            bad("critic", "'mlp' or 'fourier-linear'", self.critic)
        if self.critic == "fourier-linear" and not self.env.startswith("tabular:"):
            bad("critic", "'mlp' on a non-tabular environment ('fourier-linear' needs the "
                "grid of a tabular: lift)", self.critic)
        for name, lo in (("cutoff", 0), ("max_frequency", 0)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                bad(name, f"an integer >= {lo}", v)
        if self.max_frequency and self.max_frequency < self.cutoff:
            bad("max_frequency", f">= cutoff {self.cutoff} (or 0: the grid's highest)",
                self.max_frequency)
        if self.filter_taps and self.smoothing_noise:
            bad("smoothing_noise", "0 when filter_taps > 0 (one target per run)",
                self.smoothing_noise)

    # ------------------------------------------------------------------ helpers
    @property
    def filter_length(self) -> int:
        """``2K + 1`` (1 for plain SAC)."""
        return 2 * self.filter_taps + 1

    @property
    def label(self) -> str:
        """:attr:`name`, or a label derived from the target and noise settings."""
        if self.name:
            return self.name
        if self.filter_taps:
            base = f"bandlimited-K{self.filter_taps}"
        elif self.smoothing_noise:
            base = f"smoothed-{self.smoothing_noise:g}"
        else:
            base = "plain"
        return base + (f"-noise{self.reward_noise:g}" if self.reward_noise else "")

    def replace(self, **changes) -> SACConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def same_as(self, other: SACConfig) -> bool:
        """Whether two configs describe the same run: field-wise equality (``nan == nan``)
        except for the bookkeeping fields that do not change the result."""
        def key(c):
            d = c.to_dict()
            for name in BOOKKEEPING:
                d.pop(name, None)
            return json.dumps(d, sort_keys=True)

        return key(self) == key(other)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SACConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValidationError(f"config has unknown fields {unknown}")
        hints = {f.name: f.type for f in dataclasses.fields(cls)}
        # JSON has no NaN: a float field saved as null reads back as nan
        d = {k: (float("nan") if v is None and hints[k] in (float, "float") else v)
             for k, v in d.items()}
        return cls(**d)

    def save(self, path: str | os.PathLike) -> None:
        """Write the fields as JSON, with a ``provenance`` field: the package, numpy,
        scipy, pandas, torch and gymnasium versions that ran it."""
        import gymnasium
        import torch

        from ..provenance import provenance

        fields = {k: (None if isinstance(v, float) and v != v else v)   # NaN -> null
                  for k, v in self.to_dict().items()}
        record = provenance(fields)
        record.update(torch=torch.__version__, gymnasium=gymnasium.__version__)
        if self.env.startswith("tabular:"):
            import hashlib

            mdp_file = self.env.split(":", 1)[1]
            with open(mdp_file, "rb") as fh:
                record["mdp_sha1"] = hashlib.sha1(fh.read()).hexdigest()[:16]
        with open(path, "w") as fh:
            json.dump(dict(fields, provenance=record), fh, indent=1, allow_nan=False)

    @classmethod
    def load(cls, path: str | os.PathLike) -> SACConfig:
        """Read a config written by :meth:`save` (its ``provenance`` field is ignored)."""
        with open(path) as fh:
            d = json.load(fh)
        d.pop("provenance", None)
        return cls.from_dict(d)


def paper_filter_taps(env: str) -> int:
    """The paper's filter half-length (its ``K``) for a task (Appendix A: filter length 7 for
    Hopper, 9 for HalfCheetah, 5 for the rest).

    Examples
    --------
    >>> [paper_filter_taps(env) for env in ("Hopper-v5", "HalfCheetah-v5", "Ant-v5")]
    [3, 4, 2]
    """
    base = env.split(":")[-1].lower()
    if base.startswith("hopper"):
        return 3
    if base.startswith("halfcheetah"):
        return 4
    return 2


def _standard(env: str) -> dict:
    return {}


def _paper(env: str) -> dict:
    return dict(discount=0.99, tau=0.005, policy_lr=3e-3, q_lr=3e-3, alpha_lr=3e-3,
                batch_size=256, learning_starts=5_000, buffer_size=1_000_000,
                actor_q="mean", filter_taps=paper_filter_taps(env))


def _fast(env: str) -> dict:
    return dict(hidden=64, layers=2, batch_size=128, learning_starts=1_000,
                policy_lr=2e-3, q_lr=2e-3, alpha_lr=2e-3, buffer_size=100_000)


#: Preset name -> function of the environment id returning field overrides.
PRESETS = {"standard": _standard, "paper": _paper, "fast": _fast}


def preset(which: str, /, **fields) -> SACConfig:
    """A :class:`SACConfig` from a preset, with explicit fields taking precedence.

    Parameters
    ----------
    which : {"standard", "paper", "fast"}
    **fields
        Any :class:`SACConfig` fields; ``env`` also selects the paper's filter length.

    Examples
    --------
    >>> cfg = preset("paper", env="Hopper-v5", steps=1000)
    >>> cfg.q_lr, cfg.learning_starts, cfg.filter_length, cfg.actor_q
    (0.003, 5000, 7, 'mean')
    >>> preset("paper", filter_taps=0).filter_taps  # the paper's baseline
    0
    """
    if which not in PRESETS:
        raise ValidationError(f"preset must be one of {sorted(PRESETS)}, got {which!r}")
    env = fields.get("env", SACConfig().env)
    values = dict(PRESETS[which](env), env=env)
    values.update(fields)
    return SACConfig(**values)
