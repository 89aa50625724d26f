"""``fourier-sac sac``: train one SAC run from the command line.

Every :class:`~fourier_sac.deep.config.SACConfig` field is an option (``filter_taps`` is
``--filter-taps``), with the field's help text; ``--preset`` picks the values of the
options not given. ``--out DIR`` writes ``DIR/metrics.csv`` (columns ``step``,
``episode_return``, ..., and ``eval_return`` with ``--eval-episodes E``), ``DIR/config.json``
and checkpoints; rerunning an interrupted command resumes it.

Examples
--------
>>> parser = build_parser()
>>> ns = parser.parse_args(["--steps", "300", "--filter-taps", "3", "--no-autotune"])
>>> sorted(vars(ns).items())
[('autotune', False), ('filter_taps', 3), ('preset', 'standard'), ('steps', 300)]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import typing

from ..cli import OneLineParser, _in_flags, _output_dir
from ..errors import USER_ERRORS, ValidationError
from .config import PRESETS, SACConfig, preset

__all__ = ["build_parser", "config_from_args", "main"]

_TYPES = {int: int, float: float, str: str}


def build_parser(prog: str = "fourier-sac sac") -> argparse.ArgumentParser:
    """The argument parser, generated from the :class:`SACConfig` fields."""
    parser = OneLineParser(
        prog=prog, description="Train SAC (optionally with the paper's band-limiting filter "
        "on the target critics) and write the metrics table.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--allow-no-updates", action="store_true", default=argparse.SUPPRESS,
                        help="run even when --steps does not exceed --learning-starts (no "
                        "gradient update is made: the agent stays as initialised)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="standard",
                        help="hyper-parameter preset for the options not given ('paper': "
                        "Appendix A of the paper; 'fast': a small network for CPU)")
    parser.add_argument("--out", default=argparse.SUPPRESS,
                        help="run directory for metrics.csv, config.json and checkpoints "
                        "(default: none, print the table)")
    hints = typing.get_type_hints(SACConfig)
    defaults = SACConfig()
    for f in dataclasses.fields(SACConfig):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        text = f.metadata.get("help", "") + f" (standard: {getattr(defaults, f.name)!r})"
        text = text.replace("%", "%%")
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction,
                                default=argparse.SUPPRESS, help=text)
        else:
            parser.add_argument(flag, type=_TYPES[kind], default=argparse.SUPPRESS,
                                choices=f.metadata.get("choices"), help=text,
                                metavar=f.name.upper())
    return parser


def config_from_args(ns: argparse.Namespace) -> SACConfig:
    """The config of parsed options: the preset, overridden by the options given."""
    values = dict(vars(ns))
    name = values.pop("preset", "standard")
    values.pop("out", None)
    values.pop("allow_no_updates", None)
    if "progress_every" not in values:
        # A command line run is usually long: report progress unless told otherwise.
        values["progress_every"] = max(1000, values.get("steps", SACConfig().steps) // 20)
    return preset(name, **values)


#: Every config field and its option (``filter_taps`` -> ``--filter-taps``).
_FLAGS = {f.name: "--" + f.name.replace("_", "-") for f in dataclasses.fields(SACConfig)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fourier-sac sac``; returns the exit status.

    ``argv`` excludes the program name; a leading ``"sac"`` is accepted and dropped, so
    the top-level ``fourier-sac`` dispatcher may pass its arguments either way.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["sac"]:
        argv = argv[1:]
    parser = build_parser()
    ns = parser.parse_args(argv)
    out = getattr(ns, "out", None)
    try:
        config = config_from_args(ns)
        from .envs import check_env_id

        check_env_id(config.env)
        if config.steps <= config.learning_starts and not getattr(ns, "allow_no_updates",
                                                                  False):
            raise ValidationError(
                f"--steps {config.steps} does not exceed --learning-starts "
                f"{config.learning_starts}: the run would make no gradient update; raise "
                "--steps, lower --learning-starts, or pass --allow-no-updates")
        if out is not None:
            _output_dir(out)       # creatable and writable before training starts
        from .runner import train

        df = train(config, out)
    except USER_ERRORS as exc:  # one line, no traceback
        print(f"fourier-sac sac: error: {_in_flags(str(exc), _FLAGS)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fourier-sac sac: interrupted (rerun the same command to resume from the last "
              "checkpoint)", file=sys.stderr)
        return 130
    episodes = df[df.event == "train"]
    evals = df[df.event == "eval"]
    last_train = episodes.episode_return.iloc[-1] if len(episodes) else math.nan
    msg = (f"{config.label}: {int(df.step.max()) if len(df) else 0} steps, "
           f"{len(episodes)} episodes, last episode return {last_train:.1f}")
    if len(evals):
        msg += f", last eval return {evals.eval_return.iloc[-1]:.1f}"
    print(msg + (f"; metrics in {out}/metrics.csv" if out else ""))
    if out is None:
        print(df.to_string(index=False))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
