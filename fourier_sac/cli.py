"""The ``fourier-sac`` command line: argument parsing and wiring only.

Subcommands: ``generate`` (an MDP to ``.npz``), ``solve`` (a projected fixed point),
``sweep`` (a resumable coupling sweep), ``figures`` (the closed-form figures),
``filter`` (a filter's frequency response), ``claims`` (the paper's claims, decided)
and ``sac`` (the deep runner).

Bad input (the toolkit's own :class:`~fourier_sac.ValidationError`, a bad option, a
file that cannot be read or written) is reported as one line on stderr with exit
status 2, before any output is written; any other exception is a bug and keeps its
traceback. Every output location is checked (missing folders created) before the work
starts, an existing output file is replaced only with ``--force``, and every output
records the settings and versions that produced it
(:func:`fourier_sac.provenance.read_provenance`).
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import json
import os
import sys
from pathlib import Path

from ._version import __version__
from .errors import USER_ERRORS, ValidationError

BANDS = ("max", "l1", "l2")          # fourier_sac.basis.BANDS, without importing numpy

__all__ = ["main", "build_parser", "OneLineParser"]

GENERATORS = ("garnet", "chain", "ring", "pendulum", "point-mass")
POLICIES = ("soft-optimal", "uniform", "gaussian")


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``prog: error: ...``), exit 2.

    argparse prints the whole usage before a bad option; a user needs the one line
    that says what is wrong (``--help`` shows the usage).
    """

    def error(self, message: str):
        if "required: command" in message:     # no subcommand given
            choices = next(a.choices for a in self._actions
                           if isinstance(a, argparse._SubParsersAction))
            message = f"choose a command: {', '.join(choices)}"
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help that shows every default."""


def _choice(flag: str, value: str, known) -> str:
    """``value`` if it is one of ``known``; else a one-line error with the closest name."""
    known = list(known)
    if value in known:
        return value
    close = difflib.get_close_matches(value, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValidationError(f"{flag}: unknown value {value!r}{hint}; known: {', '.join(known)}")


def _bandwidth(text: str) -> int:
    """``--bandwidth``: an integer >= -1 (-1: transition logits independent per action)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an int, got {text!r}") from None
    if value < -1:
        raise argparse.ArgumentTypeError(f"must be >= 0, or -1 for independent logits, got "
                                         f"{text}")
    return value


def _positive(kind):
    """An argparse type: ``kind`` (int or float) and > 0, with a one-line message."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a {kind.__name__}, got {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    parse.__name__ = f"positive {kind.__name__}"
    return parse


def _action_shape(text: str):
    """An argparse type: ``A`` (an int, one axis) or ``A_1xA_2x...`` (a product grid).

    One axis gives an int, so one-axis commands and their records are unchanged; a
    product grid gives a tuple of axis sizes (actions flattened in row-major order).
    """
    parts = text.split("x")
    try:
        sizes = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer or axis sizes joined by 'x' such as 16x16, got {text!r}"
        ) from None
    if len(sizes) == 1:
        if not sizes[0] > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return sizes[0]
    if not all(n > 0 for n in sizes):
        raise argparse.ArgumentTypeError(f"every axis size must be > 0, got {text}")
    return tuple(sizes)


_action_shape.__name__ = "action grid"


def _shape_text(actions) -> str:
    """``16`` or ``16x16``: the ``--actions`` value as written."""
    return "x".join(str(n) for n in actions) if isinstance(actions, tuple) else str(actions)


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _frequency_limit(text: str):
    """An argparse type: a frequency ``>= 0``, or one per action axis (``2,2,1``)."""
    parts = text.split(",")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer or one per axis such as 2,2,1, got {text!r}") from None
    if any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return values[0] if len(values) == 1 else tuple(values)


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text}")
    return value


# --------------------------------------------------------------- outputs
def _output_file(path: str | os.PathLike, force: bool, flag: str = "--out") -> Path:
    """Check before any work that ``path`` can be written: an existing file is replaced
    only with ``--force``, and its folder must exist as a writable directory or be
    creatable (:func:`_output_dir`; it is created when the output is written, so a
    command refused later leaves nothing behind)."""
    p = Path(path)
    if p.is_dir():
        raise ValidationError(f"{flag}: {p} is a directory, expected a file name")
    if p.exists() and not force:
        raise ValidationError(f"{flag}: {p} exists; pass --force to replace it")
    _output_dir(p.parent if str(p.parent) else Path("."), flag)
    return p


def _output_dir(path: str | os.PathLike, flag: str = "--out") -> Path:
    """Check that the directory ``path`` exists and is writable, or can be created: its
    nearest existing ancestor is a writable directory. Nothing is created here."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValidationError(f"{flag}: {p} exists and is not a directory")
    ancestor = p
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ValidationError(f"{flag}: {ancestor} exists and is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ValidationError(f"{flag}: the directory {ancestor} is not writable")
    return p


def _create_parent(path: Path) -> Path:
    """Create the (checked) folder of an output just before it is written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _sha1(path) -> str:
    """Fingerprint of a file; of a ``.zarr`` store, of its metadata and the CRC32C that
    ends every chunk (its content's checksum), without reading the chunks."""
    if Path(path).is_dir():
        from .store import store_fingerprint

        return store_fingerprint(path)
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


# -------------------------------------------------------------------- MDP
class _GeneratorOption(argparse._StoreAction):
    """Stores an MDP-generator option and notes that it was given (an MDP file makes
    such options meaningless: they are refused then, not silently ignored)."""

    def __call__(self, parser, namespace, values, option_string=None):
        super().__call__(parser, namespace, values, option_string)
        given = getattr(namespace, "generator_options_given", None) or []
        namespace.generator_options_given = sorted({*given, self.option_strings[0]})


def _add_mdp_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("MDP (when no MDP file is given)")
    p.set_defaults(generator_options_given=[])

    def option(*names, **kw):           # each notes that it was given (_GeneratorOption)
        g.add_argument(*names, action=_GeneratorOption, **kw)

    option("--kind", choices=GENERATORS, default="garnet",
           help="generator (pendulum: a square angle x velocity grid of about "
                "--states states on an interval action grid; point-mass: an "
                "(x, y, vx, vy) grid of side about --states ** (1/4), at least 3, "
                "with an NxN interval force grid; both deterministic)")
    option("--states", type=_positive(int), default=50, help="number of states S")
    option("--actions", type=_action_shape, default=32,
           help="action grid: A (one axis) or the axis sizes of a product grid "
                "such as 16x16 or 4x4x2 (garnet; point-mass takes N or NxN)")
    option("--successors", type=_positive(int), default=5,
           help="Garnet successors per state")
    option("--bandwidth", type=_bandwidth, default=2,
           help="Garnet: highest frequency of the transition logits along the action "
                "axis (-1: independent per action)")
    option("--reward", default=None,
           help="reward shape: smooth, rough, smooth+noise, multipeak (default: "
                "smooth for garnet, the goal reward for chain/ring)")
    option("--discount", type=float, default=0.9, help="discount (the paper's gamma)")
    option("--grid", choices=("periodic", "interval"), default="periodic",
           help="action-grid geometry")


def _mdp_settings(args) -> dict:
    """What the MDP of a command is: its file (with a fingerprint) or its generator."""
    if getattr(args, "mdp", None):
        return dict(mdp_file=str(args.mdp), mdp_sha1=_sha1(args.mdp))
    # a product grid is recorded as a list of axis sizes (what JSON reads back), one axis
    # as an int as before
    actions = list(args.actions) if isinstance(args.actions, tuple) else args.actions
    return dict(generator=args.kind, states=args.states, actions=actions,
                successors=args.successors, bandwidth=args.bandwidth,
                reward=_reward(args),
                discount=args.discount, grid=args.grid, seed=args.seed)


def _reward(args) -> str | None:
    """The reward shape a generator uses: ``--reward`` checked against the known shapes,
    or the generator's default (recorded as used, not as ``None``)."""
    from .generators import REWARD_KINDS

    if args.kind in ("pendulum", "point-mass"):
        return None if args.reward is None else _choice("--reward", args.reward, ())
    known = REWARD_KINDS + (("goal",) if args.kind in ("chain", "ring") else ())
    if args.reward is None:
        return "smooth" if args.kind == "garnet" else "goal"
    return _choice("--reward", args.reward, known)


def _make_mdp(args):
    import numpy as np

    from . import chain_world, garnet, inverted_pendulum, point_mass

    if getattr(args, "mdp", None):
        from .mdp import TabularMDP

        given = getattr(args, "generator_options_given", [])
        if given:
            raise ValidationError(
                f"{', '.join(given)}: the MDP is read from {args.mdp}, so the generator "
                f"option{'s' if len(given) > 1 else ''} would be ignored; drop "
                f"{'them' if len(given) > 1 else 'it'} (a file keeps its own discount, "
                "sizes and grid)")
        if str(args.mdp).rstrip("/").endswith(".zarr"):
            return TabularMDP.open(args.mdp)   # streamed: the transitions stay on disk
        if Path(args.mdp).is_dir():
            raise ValidationError(f"mdp: {args.mdp!r} is a directory, expected an MDP .npz "
                                  "file or a .zarr store")
        if not Path(args.mdp).is_file():
            raise ValidationError(f"mdp: no such file {args.mdp!r}")
        try:
            return TabularMDP.load(args.mdp)
        except ValidationError as exc:   # the file's fault, not an option's: name the file
            raise ValidationError(f"mdp: {args.mdp}: {exc}") from None
    if args.kind == "point-mass":
        shape = args.actions if isinstance(args.actions, tuple) else (args.actions,) * 2
        if len(shape) != 2 or shape[0] != shape[1]:
            raise ValidationError(f"--actions: point-mass has a square force grid, N or NxN, "
                                  f"got {_shape_text(args.actions)}")
        side = max(3, int(round(args.states ** 0.25)))
        return point_mass(side, side, shape[0], discount=args.discount)
    if isinstance(args.actions, tuple) and args.kind != "garnet":
        raise ValidationError(f"--actions: {args.kind} has one action axis, got "
                              f"{_shape_text(args.actions)} (product grids: garnet, "
                              "point-mass)")
    if args.kind == "garnet":
        bw = None if args.bandwidth < 0 else args.bandwidth
        return garnet(args.states, args.actions, args.successors, bandwidth=bw,
                      reward=_reward(args), discount=args.discount, grid=args.grid,
                      rng=args.seed)
    if args.kind in ("chain", "ring"):
        return chain_world(args.states, args.actions, ring=args.kind == "ring",
                           reward=_reward(args), discount=args.discount,
                           grid=args.grid, rng=args.seed)
    side = max(3, int(round(np.sqrt(args.states))))
    return inverted_pendulum(side, side, args.actions, discount=args.discount)


# ------------------------------------------------------ basis and targets
def _add_basis_options(p: argparse.ArgumentParser, densities) -> None:
    g = p.add_argument_group("basis and evaluation")
    g.add_argument("--cutoff", type=_frequency_limit, default=2,
                   help="highest frequency of the low band (per axis of a product grid: "
                        "e.g. 2,2,1)")
    g.add_argument("--max-frequency", type=_frequency_limit, default=6,
                   help="highest basis frequency (per axis of a product grid: e.g. 4,4,1)")
    g.add_argument("--basis", choices=("dft", "dct"), default=None,
                   help="basis kind (default: dft on a periodic grid, dct on an interval)")
    g.add_argument("--band", choices=BANDS, default="max",
                   help="on a product action grid, the norm of the frequency vector that "
                        "--cutoff and --max-frequency bound: max (a box), l1 (a diamond), "
                        "l2 (a ball); all agree on one axis")
    g.add_argument("--targets", default="classic,bandlimited",
                   help="comma-separated targets: classic, bandlimited, sinc:TAPS (the "
                        "paper's sinc filter with 2*TAPS+1 taps), gaussian (the policy kernel)")
    g.add_argument("--density", default="on-policy",
                   help=f"state-action density: {', '.join(densities)}")


def _basis(args, mdp):
    from .basis import FourierBasis

    kind = args.basis or FourierBasis.kind_for(mdp.grid)
    shape = mdp.action_shape if mdp.n_action_dims > 1 else mdp.n_actions
    return FourierBasis(shape, args.cutoff, args.max_frequency, kind, args.band)


def _action_dims(args) -> int:
    """Number of action axes of the command's MDP, without building it (a file's
    ``action_shape`` entry is read alone; an unreadable file counts as one axis here and
    is reported when it is loaded)."""
    if not getattr(args, "mdp", None):
        return len(args.actions) if isinstance(args.actions, tuple) else (
            2 if args.kind == "point-mass" else 1)
    import zipfile

    import numpy as np

    try:
        f = np.load(args.mdp, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return 1
    if not isinstance(f, np.lib.npyio.NpzFile):
        return 1
    with f:
        return int(np.size(f["action_shape"])) if "action_shape" in f.files else 1


def _basis_settings(args) -> dict:
    def plain(v):   # JSON reads a tuple back as a list
        return list(v) if isinstance(v, tuple) else v

    out = dict(basis=args.basis or "auto", cutoff=plain(args.cutoff),
               max_frequency=plain(args.max_frequency))
    # the band is recorded where it can matter (a product grid) or was asked for, so a
    # one-axis record is what it was before --band existed (absent means "max")
    if args.band != "max" or _action_dims(args) > 1:
        out["band"] = args.band
    return out


def _policy(args, mdp):
    import numpy as np

    from .bellman import soft_optimal_policy
    from .policies import gaussian_policy, uniform_policy

    if args.policy == "uniform":
        return uniform_policy(mdp.n_states, mdp.n_actions)
    if args.policy == "soft-optimal":
        return soft_optimal_policy(mdp, args.temperature)
    means = mdp.actions[np.argmax(mdp.rewards, axis=1)]
    if mdp.n_action_dims > 1:          # (S, d) means, the same std on every axis
        return gaussian_policy(means, np.full((mdp.n_states, 1), args.std), mdp.action_shape,
                               mdp.grid)
    return gaussian_policy(means, np.full(mdp.n_states, args.std), mdp.n_actions, mdp.grid)


# --------------------------------------------------------------- commands
def _write_store(out: Path, write) -> None:
    """``write(path)`` a new store beside ``out``, then put it in place: with ``--force`` an
    old store is replaced only once the new one is whole."""
    import shutil

    new = out.with_name(f"{out.stem}.{os.getpid()}.new.zarr")
    write(_create_parent(new))
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    os.replace(new, out)


def cmd_generate(args) -> int:
    store = str(args.out).rstrip("/").endswith(".zarr")   # a store is a folder
    if store:
        out = Path(str(args.out).rstrip("/"))
        if out.exists() and not args.force:
            raise ValidationError(f"--out: {out} exists; pass --force to replace it")
        _output_dir(out.parent if str(out.parent) else Path("."))
    else:
        out = _output_file(args.out, args.force)
    settings = dict(command="generate", **_mdp_settings(args))
    if store and args.kind == "garnet" and not isinstance(args.actions, str):
        # straight to disk, one block of states at a time: the same MDP as in memory
        from .mdp import TabularMDP
        from .store import garnet_store

        _make_mdp(argparse.Namespace(**dict(vars(args), states=1, successors=1)))  # checks
        _write_store(out, lambda new: garnet_store(
            new, args.states, args.actions, args.successors,
            bandwidth=None if args.bandwidth < 0 else args.bandwidth, reward=_reward(args),
            discount=args.discount, grid=args.grid, rng=args.seed, settings=settings))
        mdp = TabularMDP.open(out)
        shape = {} if mdp.n_action_dims == 1 else {"action_shape": list(mdp.action_shape)}
        print(json.dumps(dict(out=str(out), states=mdp.n_states, actions=mdp.n_actions,
                              **shape, format="zarr (csr blocks of "
                              f"{mdp.chunk_states} states)", nnz=mdp.nnz,
                              stored_entries=mdp.nnz, discount=mdp.discount)))
        return 0
    mdp = _make_mdp(args)
    if store:
        _write_store(out, lambda new: mdp.save(new, settings=settings))
    else:
        with open(_create_parent(out), "wb") as fh:  # the name as given (numpy adds .npz)
            mdp.save(fh, settings=settings)
    shape = {} if mdp.n_action_dims == 1 else {"action_shape": list(mdp.action_shape)}
    print(json.dumps(dict(out=str(out), states=mdp.n_states, actions=mdp.n_actions, **shape,
                          format="csr" if mdp.is_sparse else "dense",
                          nnz=mdp.nonzero_transitions, stored_entries=mdp.nnz,
                          discount=mdp.discount)))
    return 0


def cmd_solve(args) -> int:
    import numpy as np

    from ._blocks import row_blocks
    from .densities import DENSITY_NAMES
    from .fixed_point import _solve, projected_system
    from .provenance import provenance
    from .spectral import chain_radius, coupling_norm
    from .targets import Target

    density = _choice("--density", args.density, DENSITY_NAMES)
    npz = json_path = None
    if args.out:
        npz = _output_file(args.out, args.force)
        json_path = _output_file(npz.with_suffix(".json") if npz.suffix == ".npz"
                                 else npz.with_name(npz.name + ".json"), args.force)
    mdp = _make_mdp(args)
    basis = _basis(args, mdp)
    grid_shape = {} if mdp.n_action_dims == 1 else {"action_shape": mdp.action_shape}
    # the names are checked before the policy is computed (filters are built for it below)
    Target.parse_spec(args.targets, np.full((1, mdp.n_actions), 1 / mdp.n_actions), mdp.grid,
                      arg="--targets", **grid_shape)
    pi = _policy(args, mdp)
    shape = {k: list(v) for k, v in grid_shape.items()}
    settings = {"command": "solve", **_mdp_settings(args), **_basis_settings(args),
                "n_states": mdp.n_states, "n_actions": mdp.n_actions, **shape,
                "discount": mdp.discount, "policy": args.policy,
                "std": args.std if args.policy == "gaussian" else None,
                "temperature": args.temperature, "basis_kind": basis.kind,
                "targets": args.targets, "density": density}
    summary = {}
    record = provenance(settings)
    with _NpzWriter(npz) as out:
        out.add("policy", pi)
        # the density once, and the targets share the Gram blocks, their factors and X_L
        # (each a pass over the transitions, from disk for a store); each target's arrays
        # are written as soon as they are solved, then dropped
        first = None
        for target in Target.parse_spec(args.targets, pi, mdp.grid, arg="--targets",
                                        **grid_shape):
            # (later targets take the lender's density: None with like=)
            system = projected_system(mdp, pi, basis, args.temperature, target,
                                      density if first is None else None, like=first)
            fp = _solve(system)
            first = system   # the next target borrows from the newest (this one is freed)
            name = fp.target.name
            out.add(f"{name}__omega", fp.omega)
            out.add_rows(f"{name}__q", (mdp.n_states, mdp.n_actions),
                         (fp.q_rows(s0, s1)
                          for s0, s1 in row_blocks(mdp.n_states, mdp.n_actions)))
            out.add(f"{name}__omega_lowres", fp.omega_lowres)
            solved = dict(residual=fp.residual, condition_blocks=fp.condition_blocks)
            method = fp.solve_info.method
            del fp           # (written: the diagnostics need only the system)
            radius = chain_radius(system.chain, system.discount)
            summary[name] = dict(solved, coupling_norm=coupling_norm(system), radius=radius,
                                 diverges=radius >= 1.0, solver=method)
            del system
        out.add("provenance", np.array(json.dumps(record, sort_keys=True)))
    if json_path is not None:
        json_path.write_text(json.dumps(dict(summary, provenance=record), indent=2))
    print(json.dumps(summary, indent=2))
    return 0


class _NpzWriter:
    """A compressed ``.npz`` written one array at a time (``numpy.load`` reads it as
    ``savez_compressed``'s), into a temporary file beside ``path`` that replaces it only
    once whole; ``path`` None writes nothing."""

    def __init__(self, path: Path | None):
        self.path = path

    def __enter__(self):
        import zipfile

        if self.path is not None:
            self.tmp = _create_parent(self.path).with_name(
                f"{self.path.name}.{os.getpid()}.partial")
            self.zip = zipfile.ZipFile(self.tmp, "w", compression=zipfile.ZIP_DEFLATED,
                                       allowZip64=True)
        return self

    def add(self, name: str, array) -> None:
        import numpy as np

        if self.path is not None:
            with self.zip.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(array), allow_pickle=False)

    def add_rows(self, name: str, shape: tuple[int, int], blocks) -> None:
        """A float64 ``shape`` array written from its blocks of rows, in order (never
        whole in memory)."""
        import numpy as np

        if self.path is None:
            return
        with self.zip.open(f"{name}.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(
                fh, {"descr": np.dtype(float).str, "fortran_order": False,
                     "shape": tuple(shape)})
            rows = 0
            for block in blocks:
                block = np.ascontiguousarray(block, dtype=float)
                if block.ndim != 2 or block.shape[1] != shape[1]:
                    raise RuntimeError(f"{name}: a block of shape {block.shape}, expected "
                                       f"(k, {shape[1]})")
                fh.write(block.tobytes())
                rows += len(block)
            if rows != shape[0]:
                raise RuntimeError(f"{name}: {rows} rows written, expected {shape[0]}")

    def __exit__(self, kind, value, tb):
        if self.path is None:
            return False
        try:
            self.zip.close()
            if kind is None:
                os.replace(self.tmp, self.path)
        finally:
            self.tmp.unlink(missing_ok=True)   # (gone once replaced; a failure's is removed)
        return False


def cmd_sweep(args) -> int:
    import pandas as pd

    from .analysis.sweeps import DENSITIES, coupling_sweep
    from .provenance import (
        first_difference,
        read_csv,
        read_provenance,
        write_csv,
        write_parquet,
    )

    out = Path(args.out)
    if out.suffix not in (".csv", ".parquet", ".pq"):
        raise ValidationError(f"--out must end in .csv or .parquet, got {out.name!r}")
    densities = [_choice("--density", d.strip(), DENSITIES) for d in args.density.split(",")
                 if d.strip()]
    if not densities:
        raise ValidationError("--density: give at least one density")
    targets = [t.strip() for t in args.targets.split(",") if t.strip()]
    if not targets:
        raise ValidationError("--targets: give at least one target")
    bad = [t for t in targets if t not in ("classic", "bandlimited")]
    if bad:
        # filters depend on each point's policy; the Python API's filter_taps grid has them
        raise ValidationError(f"--targets: a temperature sweep takes classic and "
                              f"bandlimited, got {', '.join(bad)}")
    metrics = None
    if args.metrics is not None:
        from .analysis.sweeps import METRIC_COLUMNS, check_metrics

        names = [m.strip() for m in args.metrics.split(",") if m.strip()]
        try:
            metrics = list(check_metrics(names))
        except ValidationError as exc:
            raise ValidationError(f"--metrics: {exc}") from None
        if tuple(metrics) == METRIC_COLUMNS:
            metrics = None         # all of them: the default, recorded as such
    settings = dict(command="sweep", **_mdp_settings(args), **_basis_settings(args),
                    targets=targets, density=densities, temperatures=args.temperatures)
    if metrics is not None:        # (absent by default: earlier outputs stay complete)
        settings["metrics"] = metrics
    if out.exists() and not args.force:
        try:
            stored = (read_provenance(out) or {}).get("settings")
        except ValidationError:
            stored = None          # not a sweep of this toolkit: never replaced unasked
        if stored != settings:
            what = "holds another sweep" if stored is None else (
                f"holds another sweep ({first_difference(stored, settings)})")
            raise ValidationError(f"--out: {out} exists and {what}; pass --force to replace "
                                  "it, or give another file")
        expected = len(args.temperatures) * len(densities) * len(targets)
        try:
            df = read_csv(out) if out.suffix == ".csv" else pd.read_parquet(out)
        except (pd.errors.EmptyDataError, pd.errors.ParserError, ValueError, OSError) as exc:
            raise ValidationError(f"--out: {out} holds this sweep's settings but its table "
                                  f"cannot be read ({type(exc).__name__}); pass --force to "
                                  "compute it again") from None
        if len(df) != expected:
            raise ValidationError(f"--out: {out} holds this sweep's settings but {len(df)} of "
                                  f"its {expected} rows (cut short or edited); pass --force "
                                  "to compute it again")
        if not args.quiet:
            print(f"{out}: this sweep is complete (rerun with --force to recompute)",
                  file=sys.stderr)
    else:
        _output_file(out, force=True)
        _create_parent(out)
        # finished points go to a record beside the output (rerunning resumes from it);
        # the tidy table is written to --out at the end and the record removed
        record = out.with_name(out.name + ".partial.csv")
        mdp = _make_mdp(args)
        basis = _basis(args, mdp)
        try:
            df = coupling_sweep(mdp, basis, temperatures=args.temperatures, targets=targets,
                                density=densities if len(densities) > 1 else densities[0],
                                workers=args.workers, results=record, overwrite=args.force,
                                progress=not args.quiet, metrics=metrics)
        except ValidationError as exc:     # the API's wording, in the command line's
            raise ValidationError(str(exc).replace("overwrite=True (command line: --force)",
                                                   "--force")) from None
        if out.suffix == ".csv":
            write_csv(df, out, settings)
        else:
            write_parquet(df, out, settings)
        # the record goes only when --out holds all it holds: points of another grid
        # (an interrupted sweep over other temperatures) are kept for that sweep
        kept = pd.read_csv(record, comment="#", usecols=["point_key"]).point_key.nunique()
        ours = len(args.temperatures) * len(densities)
        if kept > ours:
            print(f"{record}: kept, it holds {kept - ours} finished point(s) of another "
                  "temperature grid (rerun that sweep to finish it, or delete the file)",
                  file=sys.stderr)
        else:
            record.unlink()
    if not args.quiet:
        with pd.option_context("display.width", 160, "display.max_columns", 12):
            shown = [c for c in ("value", "density", "target", "entropy", "coupling_norm",
                                 "error", "radius", "singular") if c in df]
            print(df[shown].to_string(index=False))
    return 0


def cmd_filter(args) -> int:
    import numpy as np
    import pandas as pd

    from .basis import FourierBasis
    from .filters import (
        frequency_response,
        gaussian_kernel_filter,
        mode_angular_frequency,
        sinc_filter,
        sinc_response,
    )
    from .provenance import write_csv

    out = _output_file(args.out, args.force) if args.out else None
    A = args.actions
    basis = FourierBasis.complete(A, 0, FourierBasis.kind_for(args.grid))
    w = mode_angular_frequency(basis)
    if args.kind == "sinc":
        H = sinc_filter(A, args.std, args.taps, grid=args.grid, normalize=not args.raw)
        closed = sinc_response(w, args.taps, args.std, normalize=not args.raw)
    else:
        H = gaussian_kernel_filter(A, args.std, grid=args.grid)
        closed = np.exp(-(w**2) * args.std**2 / 2)
    df = pd.DataFrame(dict(frequency=basis.frequencies, angular_frequency=w,
                           grid_gain=frequency_response(H, basis), closed_form=closed))
    df = df.drop_duplicates("frequency")
    if out is not None:
        write_csv(df, _create_parent(out), dict(command="filter", kind=args.kind,
                                                taps=args.taps,
                                std=args.std, actions=A, grid=args.grid,
                                normalized=not args.raw))
    print(df.to_string(index=False))
    return 0


def cmd_figures(args) -> int:
    from .figures import FIGURES, render_figures

    only = None
    if args.only:
        only = [_choice("--only", s.strip(), FIGURES) for s in args.only.split(",")
                if s.strip()]
        if not only:
            raise ValidationError("--only: give at least one figure name")
    _output_dir(args.out)
    render_figures(args.out, only=only, small=args.small, seed=args.seed,
                   progress=not args.quiet)
    return 0


def _atlas_axes_arg(items) -> dict:
    """``--axis density=on-policy,broader`` (repeatable) -> ``{"density": (...)}``."""
    from .atlas import AXES

    axes: dict = {}
    for item in items or []:
        if "=" not in item:
            raise ValidationError(f"--axis: expected NAME=V1,V2,..., got {item!r}")
        name, _, text = item.partition("=")
        name = _choice("--axis", name.strip(), AXES)
        values = []
        for word in (w.strip() for w in text.split(",")):
            if not word:
                continue
            if isinstance(AXES[name][0], str):
                values.append(_choice(f"--axis {name}", word, AXES[name]))
                continue
            try:
                number = float(word)
            except ValueError:
                raise ValidationError(f"--axis {name}: expected numbers, got {word!r}") from None
            if name in ("cutoff", "action_dims"):
                values.append(int(_choice(f"--axis {name}", word,
                                          [str(v) for v in AXES[name]])))
            else:
                values.append(number)
        if not values:
            raise ValidationError(f"--axis {name}: give at least one value")
        axes[name] = tuple(values)
    return axes


def _run_atlas(args, only) -> object:
    """``claims --atlas``: evaluate, merge with an atlas of the same settings in --out, and
    write the atlas, its verdicts and its figures."""
    import pandas as pd

    from .atlas import ATLAS_CLAIMS, N_SEEDS, SMALL_SEEDS, atlas_grid, claims_atlas
    from .claims import read_atlas
    from .figures import render_atlas
    from .provenance import first_difference, read_provenance

    if not args.out:
        raise ValidationError("--atlas needs --out DIR (the folder for atlas.csv and its "
                              "figures)")
    out = _output_dir(args.out)
    axes = _atlas_axes_arg(args.axis)
    atlas_grid(small=args.small, axes=axes)   # every value checked before anything is written
    n_seeds = args.seeds or (SMALL_SEEDS if args.small else N_SEEDS)
    from .atlas import ATLAS_VERSION

    settings = dict(kind="claims_atlas", small=bool(args.small), n_seeds=int(n_seeds),
                    axes={k: list(v) for k, v in sorted(axes.items())},
                    version=ATLAS_VERSION)
    target = out / "atlas.csv"
    old = None
    if target.exists():
        record = read_provenance(target)
        stored = None if record is None else record.get("settings")
        if stored == settings:
            old = read_atlas(target)  # merged: claims not evaluated now are kept
        elif not args.force:
            diff = (first_difference(stored, settings) if isinstance(stored, dict)
                    else "no configuration record")
            raise ValidationError(f"--out: {target} holds another atlas ({diff}); pass "
                                  "--force to replace it, or give another folder")
    elif not args.force:
        clash = sorted(p.name for p in out.glob("atlas_*.png")) if out.is_dir() else []
        if clash:
            raise ValidationError(f"--out: {out} already holds atlas figures ({clash[0]}, ...) "
                                  "without their atlas.csv; pass --force to replace them")
    out.mkdir(parents=True, exist_ok=True)
    partial = out / "atlas.partial.csv"
    df = claims_atlas(claims=only, small=args.small, axes=axes or None, n_seeds=n_seeds,
                      workers=args.workers, results=partial, overwrite=args.force,
                      progress=not args.quiet)
    if old is not None:
        df = pd.concat([old[~old.claim.isin(df.claim)].reindex(columns=df.columns), df],
                       ignore_index=True)
        rank = {c.id: i for i, c in enumerate(ATLAS_CLAIMS)}
        df = (df.assign(_r=df.claim.map(lambda c: rank.get(c, len(rank))))
                .sort_values("_r", kind="stable").drop(columns="_r").reset_index(drop=True))
    render_atlas(out, df, settings)
    partial.unlink(missing_ok=True)
    if not args.quiet:
        print(f"atlas: {len(df)} rows -> {target}", file=sys.stderr)
    return df


def cmd_claims(args) -> int:
    from .claims import CLAIMS, check_appendix, claims_markdown, claims_table, update_appendix

    only = None
    if args.only:
        only = [_choice("--only", s.strip(), [c.id for c in CLAIMS])
                for s in args.only.split(",") if s.strip()]
        if not only:
            raise ValidationError("--only: give at least one claim id")
    if args.atlas and args.source:
        raise ValidationError("--from: give either --atlas (evaluate an atlas) or --from "
                              "(read one), not both")
    if not args.atlas:
        for flag, given in (("--out", args.out), ("--axis", args.axis),
                            ("--small", args.small), ("--seeds", args.seeds)):
            if given:
                raise ValidationError(f"{flag} applies to --atlas only")
    control_ids = {c.id for c in CLAIMS if c.source == "control"}
    if only is not None and set(only) & control_ids and not args.control:
        raise ValidationError(f"--only: {', '.join(sorted(set(only) & control_ids))} are "
                              "decided by the continuous-control table; give --control CSV")
    if args.control:
        from .continuous_control import read_control_table

        read_control_table(args.control)    # a clear error before any atlas work
    atlas_wanted = only is None or bool(set(only) - control_ids)
    if args.write:
        if atlas_wanted and not (args.atlas or args.source):
            raise ValidationError("--write: the appendix's verdicts are regions of an atlas; "
                                  "give --atlas --out DIR or --from ATLAS_CSV with it")
        check_appendix(args.write)
    if not atlas_wanted:
        df = claims_table(only, control=args.control)
    elif args.atlas:
        atlas_only = None if only is None else [c for c in only if c not in control_ids]
        df = claims_table(only, atlas=_run_atlas(args, atlas_only), control=args.control)
    elif args.source:
        df = claims_table(only, atlas=args.source, control=args.control)
    else:
        df = claims_table(only, control=args.control)
    if args.write:
        update_appendix(args.write, df)   # merges: rows not evaluated are kept as they are
    if not args.quiet:
        print(claims_markdown(df))
        if not args.control and only is None:
            print(f"({', '.join(sorted(control_ids))}: decided by the continuous-control "
                  "table; add --control CSV)", file=sys.stderr)
    return 0


def cmd_crosscheck(args) -> int:
    from .provenance import write_csv

    out = _output_dir(args.out)
    csv = out / "crosscheck.csv"
    if csv.exists() and not args.force:
        raise ValidationError(f"--out: {csv} exists; pass --force to replace it")
    mdp_path = Path(args.mdp)
    from .mdp import TabularMDP

    if not mdp_path.is_file():
        raise ValidationError(f"--mdp: no such file {args.mdp!r}")
    mdp = TabularMDP.load(mdp_path)          # a clear error before torch is imported
    if args.seed < 0:
        raise ValidationError(f"--seed: must be >= 0, got {args.seed}")
    try:
        from .deep.bridge import linear_crosscheck
        from .deep.config import SACConfig
    except ImportError as exc:
        raise ValidationError(f"crosscheck needs the 'deep' extra ({exc})") from None
    config = SACConfig(env=f"tabular:{mdp_path}", critic=args.critic, cutoff=args.cutoff,
                       max_frequency=args.max_frequency, filter_taps=args.filter_taps,
                       steps=args.steps, seed=args.seed, alpha=args.alpha, autotune=False,
                       freeze_actor=True, actor_from=args.actor_from, q_lr=args.q_lr,
                       lr_decay=True, batch_size=args.batch_size,
                       learning_starts=args.learning_starts, discount=mdp.discount,
                       hidden=32, checkpoint_every=min(args.every, 2000))
    if config.steps <= config.learning_starts:
        raise ValidationError(f"--steps {config.steps} does not exceed --learning-starts "
                              f"{config.learning_starts}: no update would be made")
    from .deep.sac import Actor, _load_actor, linear_critic_basis

    linear_critic_basis(mdp, config)          # the basis must fit the lift's grid
    if config.actor_from:                     # a matching checkpoint, before any file
        _load_actor(Actor(mdp.n_states, mdp.n_action_dims, config.hidden, config.layers),
                    config.actor_from)
    run_dir = out / "run"
    if args.force and run_dir.exists():
        import shutil

        shutil.rmtree(run_dir)            # --force: the run is replaced, not resumed
    out.mkdir(parents=True, exist_ok=True)
    df = linear_crosscheck(config, every=args.every, out=run_dir, progress=not args.quiet)
    settings = dict(command="crosscheck", mdp=str(mdp_path), mdp_sha1=_sha1(mdp_path),
                    **{k: v for k, v in config.to_dict().items()
                       if k in ("critic", "cutoff", "max_frequency", "filter_taps", "steps",
                                "seed", "alpha", "q_lr", "batch_size", "learning_starts",
                                "discount", "actor_from")}, every=args.every)
    write_csv(df, csv, settings, float_format="%.10g")
    if not args.quiet:
        last = df.iloc[-1]
        print(f"step {int(last.step)}: rel_error {last.rel_error:.4f} to the predicted "
              f"{last.predicted} fixed point (classic {last.rel_error_classic:.4f}, "
              f"bandlimited {last.rel_error_bandlimited:.4f}, filtered "
              f"{last.rel_error_filtered:.4f}) -> {csv}")
    return 0


def cmd_control(args) -> int:
    from .continuous_control import control_markdown, control_verdicts, read_control_table

    if args.write:
        from .claims import check_appendix

        check_appendix(args.write)
        _check_control_markers(args.write)
    if args.figure:
        if Path(args.figure).suffix.lower() != ".png":
            raise ValidationError(f"--figure: must be a .png file (it carries the record of "
                                  f"its settings), got {args.figure!r}")
        _output_file(args.figure, args.force, "--figure")
    if args.source:
        if args.out:
            raise ValidationError("--from: give either --out (run the experiment) or --from "
                                  "(read its table), not both")
        for flag, given in (("--env", args.env), ("--seeds", args.seeds),
                            ("--steps", args.steps), ("--scheduler", args.scheduler),
                            ("--budget", args.budget != "small"),
                            ("--preset", args.preset != "paper"),
                            ("--workers", args.workers != 2)):
            if given:
                raise ValidationError(f"{flag} applies to running the experiment (--out), "
                                      "not to --from")
        if Path(args.source).is_dir():
            raise ValidationError(f"--from: {args.source} is a folder; give the "
                                  "continuous_control.csv in it (written by fourier-sac "
                                  "control)")
        if not Path(args.source).is_file():
            raise ValidationError(f"--from: {args.source} does not exist (a "
                                  "continuous_control.csv written by fourier-sac control)")
        try:
            table = read_control_table(args.source)
        except ValidationError as exc:
            raise ValidationError("--from: " + str(exc).split(": ", 1)[1]) from None
        if table.empty:
            raise ValidationError(f"--from: {args.source} holds no finished run")
    else:
        if not args.out:
            raise ValidationError("--out: required (the experiment's folder), or --from CSV")
        out = _output_dir(args.out)
        try:
            from .deep.control import CONTROL_ENVS, control_experiment
        except ImportError as exc:
            raise ValidationError(f"control needs the 'deep' extra ({exc})") from None
        import contextlib

        with contextlib.ExitStack() as stack:
            executor = None
            if args.scheduler:
                from dask.distributed import Client

                try:
                    client = stack.enter_context(Client(args.scheduler, timeout="30s"))
                except ValueError as exc:
                    raise ValidationError(f"--scheduler: not a scheduler address "
                                          f"({exc}), e.g. tcp://host:8786") from None
                executor = client.get_executor()
            control_experiment(out, envs=args.env or CONTROL_ENVS, budget=args.budget,
                               seeds=args.seeds, steps=args.steps, preset_name=args.preset,
                               executor=executor, max_workers=args.workers,
                               force=args.force, progress=not args.quiet)
        table = read_control_table(out / "continuous_control.csv")
    from .figures import render_continuous_control

    if args.figure or not args.source:
        png = render_continuous_control(
            table, _create_parent(Path(args.figure)) if args.figure
            else Path(args.out) / "continuous_control.png")
        if not args.quiet:
            print(f"figure -> {png}", file=sys.stderr)
    verdicts = control_verdicts(table)
    if args.write:
        from .claims import CLAIMS, claims_table, update_appendix

        ids = [c.id for c in CLAIMS if c.source == "control"]
        update_appendix(args.write, claims_table(ids, control=table))
        _write_control_section(args.write, control_markdown(verdicts))
    if not args.quiet:
        cols = ["env", "noise", "statistic", "n_plain", "n_bandlimited", "plain_mean",
                "bandlimited_mean", "delta", "t_stat", "p_value", "detectable", "verdict"]
        print(verdicts[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    return 0


CONTROL_START, CONTROL_END = "<!-- control:start -->", "<!-- control:end -->"


def _check_control_markers(path) -> None:
    text = Path(path).read_text()
    if text.count(CONTROL_START) != 1 or text.count(CONTROL_END) != 1:
        raise ValidationError(f"--write: {path} must hold the markers {CONTROL_START} and "
                              f"{CONTROL_END} once each (around the continuous-control "
                              "table)")
    if text.index(CONTROL_START) > text.index(CONTROL_END):
        raise ValidationError(f"--write: {path} has {CONTROL_END} before {CONTROL_START}")


def _write_control_section(path, table_md: str) -> None:
    """Replace the per-cell table between the control markers (atomically)."""
    text = Path(path).read_text()
    head, rest = text.split(CONTROL_START, 1)
    tail = rest.split(CONTROL_END, 1)[1]
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    tmp.write_text(head + CONTROL_START + "\n" + table_md + "\n" + CONTROL_END + tail)
    os.replace(tmp, path)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``fourier-sac`` (``--help`` on each subcommand)."""
    from .analysis.sweeps import DENSITIES
    from .densities import DENSITY_NAMES

    parser = OneLineParser(
        prog="fourier-sac", formatter_class=_Formatter,
        description="Band-limited Soft Actor-Critic: closed-form fixed points, sweeps, "
                    "figures and a deep SAC runner.")
    parser.add_argument("--version", action="version", version=f"fourier-sac {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    def add(name, help_text):
        return sub.add_parser(name, help=help_text, description=help_text,
                              formatter_class=_Formatter)

    force = dict(action="store_true", help="replace existing output files")

    p = add("generate", "generate an MDP and save it as .npz")
    _add_mdp_options(p)
    p.add_argument("--seed", type=_seed, default=0, help="random seed (>= 0)")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--force", **force)
    p.set_defaults(func=cmd_generate)

    p = add("solve", "solve the projected fixed points of one policy")
    p.add_argument("mdp", nargs="?", help="an MDP .npz written by 'generate' (or np.savez "
                                          "with transitions, rewards, discount)")
    _add_mdp_options(p)
    _add_basis_options(p, DENSITY_NAMES)
    p.add_argument("--policy", choices=POLICIES, default="soft-optimal",
                   help="the evaluated policy")
    p.add_argument("--std", type=_positive(float), default=0.2,
                   help="std of the gaussian policy")
    p.add_argument("--temperature", type=_nonnegative_float, default=0.5,
                   help="temperature (alpha)")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (>= 0)")
    p.add_argument("--out", help="result .npz (a .json summary is written beside it)")
    p.add_argument("--force", **force)
    p.set_defaults(func=cmd_solve)

    p = add("sweep", "a resumable temperature sweep of the coupling")
    p.add_argument("mdp", nargs="?", help="an MDP .npz written by 'generate'")
    _add_mdp_options(p)
    _add_basis_options(p, DENSITIES)
    p.add_argument("--temperatures", type=_nonnegative_float, nargs="+", required=True,
                   help="temperatures T1 T2 ...")
    p.add_argument("--workers", type=_positive(int), default=None, help="worker processes")
    p.add_argument("--metrics", default=None,
                   help="comma-separated metric columns to compute (default: all)")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (>= 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table")
    p.add_argument("--out", required=True,
                   help="results .csv or .parquet (an interrupted sweep resumes from "
                        "OUT.partial.csv when rerun with the same settings)")
    p.add_argument("--force", action="store_true",
                   help="replace an output or a partial record of another sweep")
    p.set_defaults(func=cmd_sweep)

    p = add("figures", "reproduce the closed-form figures")
    p.add_argument("--only", default=None, help="comma-separated figure names (default all)")
    p.add_argument("--small", action="store_true", help="a quick, small run")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (>= 0)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--out", default="figures",
                   help="output directory (its figures are regenerated)")
    p.set_defaults(func=cmd_figures)

    p = add("filter", "frequency response of an action-axis filter")
    p.add_argument("--kind", choices=("sinc", "gaussian"), default="sinc", help="the filter")
    p.add_argument("--taps", type=_positive(int), default=3,
                   help="the sinc filter's half-length (2*TAPS+1 taps)")
    p.add_argument("--std", type=_positive(float), default=0.2, help="policy std sigma")
    p.add_argument("--actions", type=_positive(int), default=64, help="action grid size")
    p.add_argument("--grid", choices=("periodic", "interval"), default="periodic",
                   help="action-grid geometry")
    p.add_argument("--raw", action="store_true", help="unnormalised sinc weights")
    p.add_argument("--out", default=None, help="CSV output")
    p.add_argument("--force", **force)
    p.set_defaults(func=cmd_filter)

    p = add("claims", "decide the paper's claims, in the base cell or over the atlas of "
                      "problem families")
    p.add_argument("--only", default=None, help="comma-separated claim ids (C1,C2,...)")
    p.add_argument("--atlas", action="store_true",
                   help="evaluate the claims over the atlas grid; writes DIR/atlas.csv, "
                        "atlas_verdicts.csv and the atlas_<family> figures (an atlas.csv of "
                        "the same settings in DIR is merged; an interrupted run resumes)")
    p.add_argument("--out", default=None, metavar="DIR", help="the atlas's folder")
    p.add_argument("--small", action="store_true",
                   help="the small atlas grid (3 seeds; under a minute)")
    p.add_argument("--axis", action="append", default=None, metavar="NAME=V1,V2",
                   help="replace the values of one atlas axis (repeatable): mdp, "
                        "transitions, reward, density, temperature, discount, basis, cutoff, "
                        "action_dims")
    p.add_argument("--seeds", type=_positive(int), default=None,
                   help="random problems per atlas cell (default 10, 3 with --small)")
    p.add_argument("--workers", type=_positive(int), default=None,
                   help="worker processes (default the CPU count)")
    p.add_argument("--from", dest="source", default=None, metavar="ATLAS_CSV",
                   help="read the verdicts from this atlas.csv instead of evaluating")
    p.add_argument("--control", default=None, metavar="CSV",
                   help="decide the continuous-control claims (C19, C20) from this per-run "
                        "table (continuous_control.csv of fourier-sac control)")
    p.add_argument("--write", default=None, metavar="APPENDIX",
                   help="write the rows into the claims table of this paper_appendix.md "
                        "(other rows are kept)")
    p.add_argument("--force", **force)
    p.add_argument("--quiet", action="store_true", help="no progress output or table")
    p.set_defaults(func=cmd_claims)

    p = add("crosscheck", "train a linear-critic SAC with its actor frozen on a tabular "
                          "lift and compare its critic with the predicted fixed points")
    p.add_argument("--mdp", required=True, help="a TabularMDP .npz (fourier-sac generate)")
    p.add_argument("--critic", choices=("fourier-linear",), default="fourier-linear",
                   help="the critic model (the linear Fourier critic of the theory)")
    p.add_argument("--filter-taps", type=int, default=0,
                   help="half-length of the sinc filter on the target (0: plain target)")
    p.add_argument("--cutoff", type=int, default=2, help="low band of the critic's basis")
    p.add_argument("--max-frequency", type=int, default=0,
                   help="highest frequency of the critic's basis (0: complete)")
    p.add_argument("--steps", type=_positive(int), default=20_000, help="environment steps")
    p.add_argument("--every", type=_positive(int), default=1000, help="steps between rows")
    p.add_argument("--seed", type=int, default=0, help="seed of the run")
    p.add_argument("--alpha", type=float, default=0.2, help="the fixed temperature")
    p.add_argument("--q-lr", type=_positive(float), default=0.02,
                   help="Adam learning rate of the critic, decayed linearly to 0")
    p.add_argument("--batch-size", type=_positive(int), default=256, help="minibatch size")
    p.add_argument("--learning-starts", type=int, default=1000,
                   help="uniformly random actions before this step (they stay in the buffer)")
    p.add_argument("--actor-from", default="", help="the frozen actor's checkpoint "
                   "(default: the actor as initialised)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="writes DIR/crosscheck.csv; the run (resumable) in DIR/run")
    p.add_argument("--force", **force)
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_crosscheck)

    p = add("control", "plain against band-limited SAC on continuous control (MuJoCo), reward "
                       "noise off and on, with the paper's statistics")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="the experiment's folder: one resumable run folder per task, variant "
                        "and seed, and DIR/continuous_control.csv (one row per finished run)")
    p.add_argument("--env", action="append", default=None, metavar="ID",
                   help="a gymnasium task (repeatable; default Hopper-v5 and HalfCheetah-v5)")
    p.add_argument("--budget", choices=("small", "paper"), default="small",
                   help="small: 5 seeds x 30000 steps; paper: the paper's 30 seeds x 1M steps "
                        "(for a cluster: --scheduler)")
    p.add_argument("--seeds", type=_positive(int), default=None,
                   help="seeds per cell (default the budget's)")
    p.add_argument("--steps", type=_positive(int), default=None,
                   help="steps per run (default the budget's)")
    p.add_argument("--preset", choices=("paper", "standard", "fast"), default="paper",
                   help="hyper-parameters: the paper's Appendix A (its filter length per task), "
                        "CleanRL's standard, or the small fast network")
    p.add_argument("--workers", type=_positive(int), default=2,
                   help="parallel run processes (one thread each)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on this dask.distributed scheduler instead of local processes")
    p.add_argument("--from", dest="source", default=None, metavar="CSV",
                   help="print the statistics of this continuous_control.csv, run nothing")
    p.add_argument("--figure", default=None, metavar="PNG",
                   help="draw the runs here (default with --out: DIR/continuous_control.png)")
    p.add_argument("--write", default=None, metavar="APPENDIX",
                   help="write the verdicts of C19 and C20 into the claims table of this "
                        "paper_appendix.md and the per-cell statistics between its "
                        "control markers (other rows are kept)")
    p.add_argument("--force", **force)
    p.add_argument("--quiet", action="store_true", help="no progress output or table")
    p.set_defaults(func=cmd_control)

    sub.add_parser("sac", help="train the deep SAC (see 'fourier-sac sac --help')",
                   add_help=False)
    return parser


#: API argument names that a message may start with, and the options that set them.
_FLAGS = {"n_successors": "--successors", "n_states": "--states", "n_actions": "--actions",
          "max_frequency": "--max-frequency", "cutoff": "--cutoff", "bandwidth": "--bandwidth",
          "discount": "--discount", "temperature": "--temperature", "std": "--std",
          "taps": "--taps", "grid": "--grid", "band": "--band",
          "targets": "--targets", "density": "--density", "actor_from": "--actor-from",
          "filter_taps": "--filter-taps", "critic": "--critic", "steps": "--steps",
          "alpha": "--alpha", "q_lr": "--q-lr", "batch_size": "--batch-size",
          "learning_starts": "--learning-starts", "axes": "--axis", "control": "--control",
          "every": "--every"}


def _in_flags(message: str, flags: dict = _FLAGS) -> str:
    """A message of the API, with the argument it starts with named as its option
    (``flags``: argument name -> option)."""
    head, sep, rest = message.partition(" ")
    name = head.rstrip(":")
    if name in flags:
        return flags[name] + head[len(name):] + sep + rest
    return message


#: What an interrupted command keeps (its message).
_INTERRUPTED = {
    "sweep": "finished sweep points are kept in the results file; rerun the same command "
             "to resume",
    "claims": "finished atlas cells are kept; rerun the same command to resume",
    "control": "finished runs are kept and the runs in flight resume from their last "
               "checkpoint; rerun the same command to go on",
    "crosscheck": "the run resumes from its last checkpoint; rerun the same command",
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fourier-sac`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "sac":
        try:
            from .deep.cli import main as sac_main
        except ImportError as exc:
            print(f"fourier-sac sac: error: the deep runner needs the 'deep' extra ({exc})",
                  file=sys.stderr)
            return 2
        return sac_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        from threadpoolctl import threadpool_limits

        # many small dense solves: one BLAS thread is far faster on a shared machine
        with threadpool_limits(limits=int(os.environ.get("OPENBLAS_NUM_THREADS", 1)),
                               user_api="blas"):
            return args.func(args)
    except KeyboardInterrupt:
        kept = _INTERRUPTED.get(args.command, "rerun the same command to go on")
        print(f"fourier-sac {args.command}: interrupted ({kept})", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        print(f"fourier-sac {args.command}: error: {_in_flags(str(exc))}", file=sys.stderr)
        return 2
    except MemoryError as exc:
        print(f"fourier-sac {args.command}: error: out of memory ({exc}); try a smaller "
              "problem or the sparse form", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
