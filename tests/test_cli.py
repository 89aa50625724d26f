"""The fourier-sac command line: each subcommand end to end, errors as one line."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import fourier_sac as fs
from fourier_sac.cli import main


def test_generate_solve_round_trip(tmp_path, capsys):
    m = tmp_path / "m.npz"
    assert main(["generate", "--states", "12", "--actions", "16", "--seed", "3",
                 "--out", str(m)]) == 0
    mdp = fs.TabularMDP.load(m)
    ref = fs.garnet(12, 16, 5, bandwidth=2, reward="smooth", discount=0.9, rng=3)
    assert np.array_equal(mdp.transitions, ref.transitions)
    out = tmp_path / "r.npz"
    assert main(["solve", str(m), "--max-frequency", "5", "--temperature", "0.3",
                 "--targets", "classic,bandlimited,sinc:3", "--out", str(out)]) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert set(summary) == {"classic", "bandlimited", "sinc:3"}
    with np.load(out, allow_pickle=False) as f:
        pi = f["policy"]
        fp = fs.solve_fixed_point(mdp, pi, fs.FourierBasis(16, 2, 5), 0.3, "bandlimited")
        assert np.allclose(f["bandlimited__q"], fp.q, atol=1e-12)
    assert summary["classic"]["residual"] < 1e-10


def test_sweep_csv_and_parquet(tmp_path):
    args = ["sweep", "--states", "10", "--actions", "16", "--max-frequency", "4",
            "--temperatures", "0.2", "2.0", "--quiet"]
    assert main(args + ["--out", str(tmp_path / "s.csv")]) == 0
    df = pd.read_csv(tmp_path / "s.csv")
    assert len(df) == 4 and set(df.target) == {"classic", "bandlimited"}
    assert main(args + ["--out", str(tmp_path / "s.parquet")]) == 0
    pq = pd.read_parquet(tmp_path / "s.parquet")
    pd.testing.assert_frame_equal(pq, df, check_exact=False, rtol=1e-12)
    assert (tmp_path / "s.csv.partial.csv").exists()  # the resumable record


def test_filter_response_matches_closed_form_on_grid(tmp_path):
    out = tmp_path / "f.csv"
    # std = 0.25 with A = 32, K = 2: shifts 2 std k / K = 0.25 k land on the grid (spacing 1/16)
    assert main(["filter", "--taps", "2", "--std", "0.25", "--actions", "32", "--raw",
                 "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert df.grid_gain.iloc[0] == pytest.approx(1 + 4 / np.pi)
    assert np.allclose(df.grid_gain, df.closed_form, atol=1e-12)


def test_errors_are_one_line_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "fourier_sac.cli", "solve", "--cutoff", "9",
                           "--max-frequency", "4"], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cutoff must be <= max_frequency=4, got 9" in lines[0]
    assert "Traceback" not in proc.stderr
    bad = subprocess.run([sys.executable, "-m", "fourier_sac.cli", "sweep", "--temperatures",
                          "1", "--targets", "sinc:3", "--out", "x.csv"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--targets" in bad.stderr


def test_help_on_each_subcommand(capsys):
    for cmd in ("generate", "solve", "sweep", "figures", "filter"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        assert f"usage: fourier-sac {cmd}" in capsys.readouterr().out
