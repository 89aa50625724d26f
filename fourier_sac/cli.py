"""The ``fourier-sac`` command line: argument parsing and wiring only.

Subcommands: ``generate`` (an MDP to ``.npz``), ``solve`` (a projected fixed point),
``sweep`` (a resumable coupling sweep), ``figures`` (the closed-form figures),
``filter`` (a filter's frequency response) and ``sac`` (the deep runner). Errors are
reported as one line on stderr with exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

__all__ = ["main", "build_parser"]

GENERATORS = ("garnet", "chain", "ring", "pendulum")


def _add_mdp_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("MDP (when no MDP file is given)")
    g.add_argument("--kind", choices=GENERATORS, default="garnet",
                   help="generator (pendulum: a square angle x velocity grid of about "
                        "--states states on an interval action grid; deterministic)")
    g.add_argument("--states", type=int, default=50, help="number of states S")
    g.add_argument("--actions", type=int, default=32, help="action grid size A")
    g.add_argument("--successors", type=int, default=5, help="Garnet successors per state")
    g.add_argument("--bandwidth", type=int, default=2,
                   help="Garnet: highest frequency of the transition logits along the action "
                        "axis (-1: independent per action)")
    g.add_argument("--reward", default=None,
                   help="reward shape: smooth, rough, smooth+noise, multipeak (default: "
                        "smooth for garnet, the goal reward for chain/ring)")
    g.add_argument("--discount", type=float, default=0.9, help="discount (the paper's gamma)")
    g.add_argument("--grid", choices=("periodic", "interval"), default="periodic",
                   help="action-grid geometry")


def _make_mdp(args):
    from . import chain_world, garnet, inverted_pendulum

    if getattr(args, "mdp", None):
        from .mdp import TabularMDP
        return TabularMDP.load(args.mdp)
    if args.kind == "garnet":
        bw = None if args.bandwidth < 0 else args.bandwidth
        return garnet(args.states, args.actions, args.successors, bandwidth=bw,
                      reward=args.reward or "smooth", discount=args.discount, grid=args.grid,
                      rng=args.seed)
    if args.kind in ("chain", "ring"):
        return chain_world(args.states, args.actions, ring=args.kind == "ring",
                           reward=args.reward or "goal", discount=args.discount,
                           grid=args.grid, rng=args.seed)
    side = max(3, int(round(np.sqrt(args.states))))
    return inverted_pendulum(side, side, args.actions, discount=args.discount)


def _add_basis_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("basis and evaluation")
    g.add_argument("--cutoff", type=int, default=2, help="highest frequency of the low band")
    g.add_argument("--max-frequency", type=int, default=6, help="highest basis frequency")
    g.add_argument("--basis", choices=("dft", "dct"), default=None,
                   help="basis kind (default: dft on a periodic grid, dct on an interval)")
    g.add_argument("--targets", default="classic,bandlimited",
                   help="comma-separated targets: classic, bandlimited, sinc:K (the paper's "
                        "sinc filter with 2K+1 taps), gaussian (the policy kernel)")
    g.add_argument("--density", default="on-policy",
                   help="on-policy, mixed, behaviour, replay (sweeps), discounted (solve)")


def _basis(args, mdp):
    from .basis import FourierBasis

    kind = args.basis or ("dft" if mdp.grid == "periodic" else "dct")
    return FourierBasis(mdp.n_actions, args.cutoff, args.max_frequency, kind)


def _targets(spec: str, mdp, policy):
    from .filters import gaussian_kernel_filter, sinc_filter
    from .policies import policy_std
    from .targets import Target

    out = []
    for name in [s.strip() for s in spec.split(",") if s.strip()]:
        if name in ("classic", "bandlimited"):
            out.append(name)
        elif name.startswith("sinc:") or name == "gaussian":
            std = np.clip(policy_std(policy, mdp.grid), 1e-3, 1 / np.sqrt(3))
            if name == "gaussian":
                H = gaussian_kernel_filter(mdp.n_actions, std, grid=mdp.grid)
            else:
                spec_k = name.split(":", 1)[1]
                if not spec_k.isdigit():
                    raise ValueError(f"--targets: sinc:K needs an integer K >= 1, got {name!r}")
                H = sinc_filter(mdp.n_actions, std, int(spec_k), grid=mdp.grid)
            out.append(Target("filtered", H, label=name))
        else:
            raise ValueError(f"--targets: unknown target {name!r} (classic, bandlimited, "
                             "sinc:K, gaussian)")
    if not out:
        raise ValueError("--targets: give at least one target")
    return out


def _policy(args, mdp):
    from .bellman import soft_value_iteration
    from .policies import gaussian_policy, uniform_policy

    if args.policy == "uniform":
        return uniform_policy(mdp.n_states, mdp.n_actions)
    if args.policy == "soft-optimal":
        return soft_value_iteration(mdp, args.temperature).policy
    means = mdp.actions[np.argmax(mdp.rewards, axis=1)]
    return gaussian_policy(means, np.full(mdp.n_states, args.std), mdp.n_actions, mdp.grid)


# --------------------------------------------------------------- commands
def cmd_generate(args) -> int:
    mdp = _make_mdp(args)
    mdp.save(args.out)
    print(json.dumps(dict(out=str(args.out), states=mdp.n_states, actions=mdp.n_actions,
                          sparse=mdp.is_sparse, nnz=mdp.nnz, discount=mdp.discount)))
    return 0


def cmd_solve(args) -> int:
    from .fixed_point import solve_fixed_point

    mdp = _make_mdp(args)
    basis = _basis(args, mdp)
    pi = _policy(args, mdp)
    density = None if args.density == "on-policy" else args.density
    summary = {}
    arrays = {"policy": pi}
    for target in _targets(args.targets, mdp, pi):
        fp = solve_fixed_point(mdp, pi, basis, args.temperature, target, density)
        name = fp.target.name
        arrays[f"{name}/omega"] = fp.omega
        arrays[f"{name}/q"] = fp.q
        arrays[f"{name}/omega_lowres"] = fp.omega_lowres
        summary[name] = dict(residual=fp.residual, condition_blocks=fp.condition_blocks,
                             coupling_norm=fp.coupling_norm, radius=fp.radius,
                             diverges=fp.diverges, solver=fp.solve_info.method)
    if args.out:
        np.savez_compressed(args.out, **{k.replace("/", "__"): v for k, v in arrays.items()})
        Path(args.out).with_suffix(".json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


def cmd_sweep(args) -> int:
    import pandas as pd

    from .analysis.sweeps import coupling_sweep

    mdp = _make_mdp(args)
    basis = _basis(args, mdp)
    out = Path(args.out)
    # finished points go to a CSV record beside the output (rerunning resumes from it);
    # the tidy table is written to --out at the end
    record = out.with_suffix(out.suffix + ".partial.csv")
    densities = [d.strip() for d in args.density.split(",")]
    targets = [t.strip() for t in args.targets.split(",") if t.strip()]
    bad = [t for t in targets if t not in ("classic", "bandlimited")]
    if not targets:
        raise ValueError("--targets: give at least one target")
    if bad:
        # filters depend on each point's policy; the Python API's filter_taps grid has them
        raise ValueError(f"--targets: a temperature sweep takes classic and bandlimited, "
                         f"got {', '.join(bad)}")
    if out.suffix not in (".csv", ".parquet", ".pq"):
        raise ValueError(f"--out must end in .csv or .parquet, got {out.name!r}")
    df = coupling_sweep(mdp, basis, temperatures=args.temperatures, targets=targets,
                        density=densities if len(densities) > 1 else densities[0],
                        workers=args.workers, results=record, progress=not args.quiet)
    if out.suffix in (".parquet", ".pq"):
        df.to_parquet(out, index=False)
    else:
        df.to_csv(out, index=False)
    if not args.quiet:
        with pd.option_context("display.width", 160, "display.max_columns", 12):
            print(df[["value", "density", "target", "entropy", "coupling_norm", "error",
                      "radius", "singular"]].to_string(index=False))
    return 0


def cmd_filter(args) -> int:
    import pandas as pd

    from .basis import FourierBasis
    from .filters import (
        frequency_response,
        gaussian_kernel_filter,
        mode_angular_frequency,
        sinc_filter,
        sinc_response,
    )

    A = args.actions
    kind = "dft" if args.grid == "periodic" else "dct"
    top = A // 2 if kind == "dft" else A - 1
    basis = FourierBasis(A, 0, top, kind)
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
    if args.out:
        df.to_csv(args.out, index=False)
    print(df.to_string(index=False))
    return 0


def cmd_figures(args) -> int:
    from .figures import render_figures

    only = [s.strip() for s in args.only.split(",")] if args.only else None
    render_figures(args.out, only=only, small=args.small, seed=args.seed,
                   progress=not args.quiet)
    return 0


def cmd_claims(args) -> int:
    from .claims import claims_markdown, claims_table, update_appendix

    only = [s.strip() for s in args.only.split(",")] if args.only else None
    df = claims_table(only)
    if args.write:
        update_appendix(args.write, df)
    print(claims_markdown(df))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``fourier-sac`` (``--help`` on each subcommand)."""
    parser = argparse.ArgumentParser(
        prog="fourier-sac",
        description="Band-limited Soft Actor-Critic: closed-form fixed points, sweeps, "
                    "figures and a deep SAC runner.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("generate", help="generate an MDP and save it as .npz")
    _add_mdp_options(p)
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--out", required=True, help="output .npz file")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("solve", help="solve the projected fixed points of one policy")
    p.add_argument("mdp", nargs="?", help="an MDP .npz written by 'generate'")
    _add_mdp_options(p)
    _add_basis_options(p)
    p.add_argument("--policy", choices=("soft-optimal", "uniform", "gaussian"),
                   default="soft-optimal", help="the evaluated policy")
    p.add_argument("--std", type=float, default=0.2, help="std of the gaussian policy")
    p.add_argument("--temperature", type=float, default=0.5, help="temperature (alpha)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--out", help="result .npz (a .json summary is written beside it)")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("sweep", help="a resumable temperature sweep of the coupling")
    p.add_argument("mdp", nargs="?", help="an MDP .npz written by 'generate'")
    _add_mdp_options(p)
    _add_basis_options(p)
    p.add_argument("--temperatures", type=float, nargs="+", required=True,
                   help="temperatures T1 T2 ...")
    p.add_argument("--workers", type=int, default=None, help="worker processes")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table")
    p.add_argument("--out", required=True,
                   help="results .csv (resumable) or .parquet")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("figures", help="reproduce the closed-form figures")
    p.add_argument("--only", default=None, help="comma-separated figure names")
    p.add_argument("--small", action="store_true", help="a quick, small run")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--out", default="figures", help="output directory")
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser("filter", help="frequency response of an action-axis filter")
    p.add_argument("--kind", choices=("sinc", "gaussian"), default="sinc")
    p.add_argument("--taps", type=int, default=3, help="sinc filter K (2K+1 taps)")
    p.add_argument("--std", type=float, default=0.2, help="policy std sigma")
    p.add_argument("--actions", type=int, default=64, help="action grid size")
    p.add_argument("--grid", choices=("periodic", "interval"), default="periodic")
    p.add_argument("--raw", action="store_true", help="unnormalised sinc weights")
    p.add_argument("--out", default=None, help="CSV output")
    p.set_defaults(func=cmd_filter)

    p = sub.add_parser("claims", help="decide the paper's claims with numbers")
    p.add_argument("--only", default=None, help="comma-separated claim ids (C1,C2,...)")
    p.add_argument("--write", default=None, metavar="APPENDIX",
                   help="rewrite the claims table in this paper_appendix.md")
    p.set_defaults(func=cmd_claims)

    sub.add_parser("sac", help="train the deep SAC (see 'fourier-sac sac --help')",
                   add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fourier-sac`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "sac":
        try:
            from .deep.cli import main as sac_main
        except ImportError as exc:
            print(f"fourier-sac sac: the deep runner needs the 'deep' extra ({exc})",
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
        print("fourier-sac: interrupted (finished sweep points are kept in the results file)",
              file=sys.stderr)
        return 130
    except (ValueError, TypeError, OSError, MemoryError, RuntimeError,
            np.linalg.LinAlgError) as exc:
        print(f"fourier-sac {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
