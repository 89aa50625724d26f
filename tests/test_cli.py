"""The fourier-sac command line: each subcommand end to end, errors as one line."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import run_cli

import fourier_sac as fs
from fourier_sac.cli import main
from fourier_sac.provenance import read_csv, read_provenance

ROOT = Path(__file__).resolve().parents[1]


run = run_cli


def test_generate_solve_round_trip(tmp_path):
    m = tmp_path / "m.npz"
    code, out, _ = run(["generate", "--states", "12", "--actions", "16", "--seed", "3",
                        "--out", str(m)])
    assert code == 0
    mdp = fs.TabularMDP.load(m)
    ref = fs.garnet(12, 16, 5, bandwidth=2, reward="smooth", discount=0.9, rng=3)
    assert np.array_equal(mdp.transitions, ref.transitions)
    printed = json.loads(out)
    # nnz counts the nonzero transitions (5 successors), not the dense size
    assert printed["nnz"] == ref.nonzero_transitions == np.count_nonzero(ref.transitions)
    assert printed["nnz"] < printed["stored_entries"] == 12 * 16 * 12
    record = read_provenance(m)
    assert record["fourier_sac"] == fs.__version__
    assert record["settings"]["generator"] == "garnet" and record["settings"]["seed"] == 3
    out = tmp_path / "r.npz"
    assert run(["solve", str(m), "--max-frequency", "5", "--temperature", "0.3",
                "--targets", "classic,bandlimited,sinc:3", "--out", str(out)])[0] == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert set(summary) == {"classic", "bandlimited", "sinc:3", "provenance"}
    settings = summary["provenance"]["settings"]
    assert settings["mdp_file"] == str(m) and settings["max_frequency"] == 5
    assert settings["temperature"] == 0.3 and settings["targets"] == "classic,bandlimited,sinc:3"
    assert read_provenance(out) == summary["provenance"]
    with np.load(out, allow_pickle=False) as f:
        pi = f["policy"]
        # the targets share the density and the Gram factors: the same as solving apart
        for target in ("classic", "bandlimited"):
            fp = fs.solve_fixed_point(mdp, pi, fs.FourierBasis(16, 2, 5), 0.3, target)
            np.testing.assert_allclose(f[f"{target}__q"], fp.q, rtol=0, atol=1e-12)
            np.testing.assert_allclose(f[f"{target}__omega_lowres"], fp.omega_lowres,
                                       rtol=0, atol=1e-12)
            assert summary[target]["coupling_norm"] == pytest.approx(fp.coupling_norm,
                                                                     rel=1e-10)
            assert summary[target]["radius"] == pytest.approx(fp.radius, rel=1e-10)
    assert summary["classic"]["residual"] < 1e-10


def test_output_keeps_the_name_given(tmp_path):
    out = tmp_path / "mdp.data"
    assert run(["generate", "--states", "4", "--actions", "8", "--successors", "2",
                "--out", str(out)])[0] == 0
    assert out.is_file() and not (tmp_path / "mdp.data.npz").exists()
    assert fs.TabularMDP.load(out).n_states == 4


def test_user_npz_loads(tmp_path):
    mdp = fs.garnet(6, 8, rng=0)
    path = tmp_path / "mine.npz"
    np.savez(path, transitions=mdp.transitions, rewards=mdp.rewards, discount=0.8)
    loaded = fs.TabularMDP.load(path)
    assert loaded.discount == 0.8 and np.array_equal(loaded.transitions, mdp.transitions)
    code, out, err = run(["solve", str(path), "--max-frequency", "3", "--cutoff", "1"])
    assert code == 0 and err == "" and "classic" in out


def test_sweep_csv_and_parquet_record_their_settings(tmp_path):
    args = ["sweep", "--states", "10", "--actions", "16", "--max-frequency", "4",
            "--temperatures", "0.2", "2.0", "--quiet"]
    assert run(args + ["--out", str(tmp_path / "s.csv")])[0] == 0
    df = read_csv(tmp_path / "s.csv")
    assert len(df) == 4 and set(df.target) == {"classic", "bandlimited"}
    assert (df.cutoff == 2).all() and (df.max_frequency == 4).all() and (df.basis == "dft").all()
    assert run(args + ["--out", str(tmp_path / "s.parquet")])[0] == 0
    pq = pd.read_parquet(tmp_path / "s.parquet")
    pd.testing.assert_frame_equal(pq, df, check_exact=False, rtol=1e-12)
    for name in ("s.csv", "s.parquet"):
        settings = read_provenance(tmp_path / name)["settings"]
        assert settings["cutoff"] == 2 and settings["temperatures"] == [0.2, 2.0]
        assert settings["states"] == 10 and settings["density"] == ["on-policy"]
    # the resumable record is removed once the sweep is complete
    assert not (tmp_path / "s.csv.partial.csv").exists()
    # rerunning the finished sweep computes nothing and changes nothing
    before = (tmp_path / "s.csv").read_bytes()
    code, _, err = run(args[:-1] + ["--out", str(tmp_path / "s.csv")])
    assert code == 0 and "complete" in err and (tmp_path / "s.csv").read_bytes() == before


def test_sweep_resumes_an_interrupted_record_only_for_its_configuration(tmp_path):
    args = ["sweep", "--states", "8", "--actions", "8", "--max-frequency", "3", "--cutoff",
            "1", "--temperatures", "0.5", "1.0", "--quiet", "--out", str(tmp_path / "s.csv")]
    # an interrupted run leaves its record: simulate it with the API on the first point
    record = tmp_path / "s.csv.partial.csv"
    mdp, basis = fs.garnet(8, 8, 5, bandwidth=2, reward="smooth", discount=0.9, rng=0), \
        fs.FourierBasis(8, 1, 3)
    fs.coupling_sweep(mdp, basis, temperatures=[0.5], results=record, progress=False)
    other = [a if a != "1" else "2" for a in args]           # another --cutoff
    before = record.read_bytes()
    code, _, err = run(other)
    assert code == 2 and "cutoff: 1 there, 2 here" in err and err.count("\n") == 1
    assert record.read_bytes() == before and not (tmp_path / "s.csv").exists()
    assert run(args)[0] == 0
    fresh = fs.coupling_sweep(mdp, basis, temperatures=[0.5, 1.0], progress=False)
    df = read_csv(tmp_path / "s.csv")
    np.testing.assert_allclose(df.coupling_norm, fresh.coupling_norm, rtol=1e-12)
    assert not record.exists()


@pytest.mark.parametrize("command", ["solve", "sweep"])
def test_generator_options_with_an_mdp_file_are_refused(tmp_path, command):
    path = tmp_path / "m.npz"
    assert run(["generate", "--states", "6", "--actions", "8", "--out", str(path)])[0] == 0
    extra = ["--temperatures", "1", "--out", str(tmp_path / "s.csv")] if command == "sweep" \
        else []
    code, _, err = run([command, str(path), "--discount", "0.5", "--states", "99",
                        "--cutoff", "1", "--max-frequency", "3", *extra])
    assert code == 2 and err.count("\n") == 1
    assert "--discount, --states: the MDP is read from" in err and "ignored" in err
    assert not (tmp_path / "s.csv").exists()


def test_bandwidth_below_minus_one_is_refused(tmp_path):
    code, _, err = run(["generate", "--bandwidth", "-5", "--out", str(tmp_path / "m.npz")])
    assert code == 2 and "--bandwidth: must be >= 0, or -1 for independent logits" in err
    assert not (tmp_path / "m.npz").exists()


def test_a_bad_mdp_file_is_named_not_an_option(tmp_path):
    mdp = fs.garnet(6, 8, rng=0)
    path = tmp_path / "bad.npz"
    np.savez(path, transitions=mdp.transitions, rewards=mdp.rewards, discount=1.5)
    code, _, err = run(["solve", str(path), "--cutoff", "1", "--max-frequency", "3"])
    assert code == 2 and f"mdp: {path}: discount must lie in [0, 1), got 1.5" in err
    assert "--discount" not in err


def test_sweep_keeps_a_record_holding_points_of_another_grid(tmp_path):
    out = tmp_path / "s.csv"
    record = tmp_path / "s.csv.partial.csv"
    mdp, basis = fs.garnet(8, 8, 5, bandwidth=2, reward="smooth", discount=0.9, rng=0), \
        fs.FourierBasis(8, 1, 3)
    # an interrupted sweep over three temperatures left its record
    fs.coupling_sweep(mdp, basis, temperatures=[0.5, 1.0, 2.0], results=record,
                      progress=False)
    args = ["sweep", "--states", "8", "--actions", "8", "--max-frequency", "3", "--cutoff",
            "1", "--temperatures", "0.5", "--out", str(out)]
    code, _, err = run(args + ["--quiet"])
    assert code == 0 and len(read_csv(out)) == 2
    assert record.exists() and "kept, it holds 2 finished point(s) of another" in err
    assert pd.read_csv(record, comment="#").point_key.nunique() == 3


@pytest.mark.parametrize("damage", ["header only", "rows cut"])
def test_a_damaged_finished_sweep_is_refused_not_read(tmp_path, damage):
    out = tmp_path / "s.csv"
    args = ["sweep", "--states", "8", "--actions", "8", "--max-frequency", "3", "--cutoff",
            "1", "--temperatures", "0.5", "1.0", "--quiet", "--out", str(out)]
    assert run(args)[0] == 0
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:1] if damage == "header only" else lines[:-1]))
    before = out.read_bytes()
    code, _, err = run(args)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--force" in err
    assert ("cannot be read" in err) if damage == "header only" else ("3 of its 4 rows" in err)
    assert out.read_bytes() == before
    assert run(args + ["--force"])[0] == 0 and len(read_csv(out)) == 4


def test_filter_response_matches_closed_form_on_grid(tmp_path):
    out = tmp_path / "f.csv"
    # std = 0.25 with A = 32, K = 2: shifts 2 std k / K = 0.25 k land on the grid (spacing 1/16)
    assert run(["filter", "--taps", "2", "--std", "0.25", "--actions", "32", "--raw",
                "--out", str(out)])[0] == 0
    df = read_csv(out)
    assert df.grid_gain.iloc[0] == pytest.approx(1 + 4 / np.pi)
    assert np.allclose(df.grid_gain, df.closed_form, atol=1e-12)
    assert read_provenance(out)["settings"] == dict(command="filter", kind="sinc", taps=2,
                                                    std=0.25, actions=32, grid="periodic",
                                                    normalized=False)


def test_claims_write_merges_rows(tmp_path):
    copy = tmp_path / "appendix.md"
    original = (ROOT / "paper_appendix.md").read_text()
    stale = [ln if not ln.startswith("| C3 |") else ln.replace("fails in all", "STALE")
             for ln in original.splitlines()]
    copy.write_text("\n".join(stale) + "\n")
    assert run(["claims", "--only", "C3", "--from", str(ROOT / "figures" / "atlas.csv"),
                "--write", str(copy), "--quiet"])[0] == 0
    new = copy.read_text()
    old_lines, new_lines = original.splitlines(), new.splitlines()
    assert len(old_lines) == len(new_lines)
    # C3's row is rewritten from the atlas (the stale edit is gone); every other line,
    # the other claims' rows included, is untouched
    assert new_lines == old_lines
    table = new.split("<!-- claims:start -->", 1)[1].split("<!-- claims:end -->", 1)[0]
    rows = [ln for ln in table.splitlines() if ln.startswith("| C")]
    assert [r.split("|")[1].strip() for r in rows] == [c.id for c in fs.claims.CLAIMS]


def test_version_help_and_module_entry_point():
    proc = subprocess.run([sys.executable, "-m", "fourier_sac", "--version"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0 and proc.stdout.strip() == f"fourier-sac {fs.__version__}"
    for cmd in ("generate", "solve", "sweep", "figures", "filter", "claims"):
        code, out, _ = run([cmd, "--help"])
        assert code == 0 and f"usage: fourier-sac {cmd}" in out
        assert "(default:" in out      # every subcommand shows its defaults
    assert "e.g. 2,2,1) (default: 2)" in " ".join(
        run(["solve", "--help"])[1].split())


def test_programming_errors_keep_their_traceback(monkeypatch):
    import fourier_sac.cli as cli

    def broken(args):
        raise TypeError("a bug")

    monkeypatch.setattr(cli, "cmd_filter", broken)
    with pytest.raises(TypeError, match="a bug"):
        cli.main(["filter"])


# ------------------------------------------------------------ bad inputs
@pytest.fixture
def files(tmp_path):
    """A working folder with files a user might pass: each bad-input case gets them."""
    good = fs.garnet(6, 8, rng=0)
    good.save(tmp_path / "good.npz")
    np.savez(tmp_path / "norewards.npz", transitions=good.transitions)
    np.savez(tmp_path / "transposed.npz", transitions=good.transitions,
             rewards=good.rewards.T, discount=0.9)
    (tmp_path / "notes.txt").write_text("not an MDP\n")
    (tmp_path / "existing.npz").write_bytes(b"user data")
    (tmp_path / "existing.csv").write_text("a,b\n1,2\n")
    (tmp_path / "plain.md").write_text("# no claims table here\n")
    shutil.copy(ROOT / "figures" / "atlas.csv", tmp_path / "atlas.csv")
    (tmp_path / "afile").write_text("x")
    (tmp_path / "outdir").mkdir()
    np.savez(tmp_path / "badshape.npz", transitions=good.transitions, rewards=good.rewards,
             discount=0.9, action_shape=np.array([3, 3]))
    np.savez(tmp_path / "objects.npz", transitions=np.array([{}], dtype=object),
             rewards=good.rewards, discount=0.9)
    # a finished sweep of cutoff 1, and a resumable record of a sweep, damaged
    assert main(["sweep", *SMALL, "--temperatures", "1", "--quiet",
                 "--out", str(tmp_path / "done.csv")]) == 0
    record = tmp_path / "damaged.csv.partial.csv"    # what `sweep *SMALL` would resume
    fs.coupling_sweep(fs.garnet(6, 8, 5, bandwidth=2, reward="smooth", discount=0.9, rng=0),
                      fs.FourierBasis(8, 1, 3), temperatures=[1.0], results=record,
                      progress=False)
    record.write_text(record.read_text() + "garbage,x\n")
    return tmp_path


def _snapshot(folder: Path) -> dict:
    """Every file (with its time and bytes) and every folder under ``folder``."""
    return {p.relative_to(folder).as_posix(): (p.stat().st_mtime_ns, p.read_bytes())
            if p.is_file() else "folder" for p in sorted(folder.rglob("*"))}


SMALL = ["--states", "6", "--actions", "8", "--max-frequency", "3", "--cutoff", "1"]

#: (argv with {d} for the working folder, a fragment the one-line message must hold)
BAD_INPUTS = [
    (["solve", "--cutoff", "9", "--max-frequency", "4"],
     "cutoff must be <= max_frequency=4, got 9"),
    (["solve", "{d}/missing.npz"], "no such file"),
    (["solve", "{d}/notes.txt"], "not a fourier_sac MDP file (not an .npz archive)"),
    (["solve", "{d}/norewards.npz"], "not a fourier_sac MDP file: missing key 'rewards'"),
    (["solve", "{d}/transposed.npz"], "(transposed? pass rewards.T)"),
    (["solve", *SMALL, "--density", "on-polcy"], "(did you mean 'on-policy'?)"),
    (["solve", *SMALL, "--temperature", "-1"], "--temperature: must be finite and >= 0"),
    (["solve", *SMALL, "--temperature", "abc"], "--temperature: expected a number"),
    (["solve", *SMALL, "--temperature", "0"], "A hard-greedy policy (temperature 0)"),
    (["solve", *SMALL, "--targets", "sinc:0"], "sinc:TAPS needs an integer TAPS >= 1"),
    (["solve", *SMALL, "--targets", "clasic"], "unknown target 'clasic'"),
    (["solve", *SMALL, "--targets", ","], "at least one target"),
    (["solve", *SMALL, "--out", "{d}/existing.npz"], "exists; pass --force to replace it"),
    (["solve", *SMALL, "--out", "{d}/outdir"], "is a directory"),
    (["solve", *SMALL, "--out", "{d}/afile/r.npz"], "exists and is not a directory"),
    (["solve", *SMALL, "--policy", "greedy"], "invalid choice: 'greedy'"),
    (["solve", *SMALL, "--std", "-0.1", "--policy", "gaussian"], "--std: must be > 0"),
    (["generate", "--states", "0", "--out", "{d}/m.npz"], "--states: must be > 0"),
    (["generate", "--actions", "-3", "--out", "{d}/m.npz"], "--actions: must be > 0"),
    (["generate", "--discount", "1.0", "--out", "{d}/m.npz"], "discount must lie in [0, 1)"),
    (["generate", "--reward", "bumpy", "--out", "{d}/m.npz"], "bumpy"),
    (["generate", "--out", "{d}/existing.npz"], "exists; pass --force to replace it"),
    (["generate", "--kind", "maze", "--out", "{d}/m.npz"], "invalid choice: 'maze'"),
    (["generate", "--states", "5"], "the following arguments are required: --out"),
    (["generate", "--actions", "16x0", "--out", "{d}/m.npz"],
     "--actions: every axis size must be > 0, got 16x0"),
    (["generate", "--actions", "ax3", "--out", "{d}/m.npz"],
     "--actions: expected an integer or axis sizes joined by 'x' such as 16x16, got 'ax3'"),
    (["generate", "--actions", "", "--out", "{d}/m.npz"], "--actions: expected an integer"),
    (["generate", "--actions", "4x-2", "--out", "{d}/m.npz"], "every axis size must be > 0"),
    (["generate", "--kind", "point-mass", "--actions", "4x5", "--out", "{d}/m.npz"],
     "--actions: point-mass has a square force grid, N or NxN, got 4x5"),
    (["generate", "--kind", "ring", "--actions", "4x4", "--out", "{d}/m.npz"],
     "--actions: ring has one action axis, got 4x4"),
    (["solve", "--actions", "16x4", "--max-frequency", "6"],
     "--max-frequency must be <= 2 for a dft basis on 4 actions on axis 1"),
    (["solve", "--actions", "4x4", "--band", "l1", "--max-frequency", "5"],
     "--max-frequency must be <= 4 for a l1 band of a dft basis on (4, 4) actions"),
    (["solve", *SMALL, "--band", "l3"], "invalid choice: 'l3'"),
    (["solve", "{d}/badshape.npz"], "action_shape (3, 3) holds 9 actions but the MDP has 8"),
    (["sweep", "--actions", "8x8", "--temperatures", "1", "--out", "{d}/s.csv"],
     "--max-frequency must be <= 4 for a dft basis on 8 actions on axis 0"),
    (["sweep", "--temperatures", "1", "--out", "{d}/s.txt"],
     "--out must end in .csv or .parquet"),
    (["sweep", *SMALL, "--temperatures", "1", "--density", "on-polcy", "--out", "{d}/s.csv"],
     "(did you mean 'on-policy'?)"),
    (["sweep", *SMALL, "--temperatures", "1", "--targets", "sinc:3", "--out", "{d}/s.csv"],
     "a temperature sweep takes classic and bandlimited"),
    (["sweep", *SMALL, "--temperatures", "1", "--out", "{d}/existing.csv"],
     "holds another sweep; pass --force"),
    (["sweep", *SMALL, "--temperatures", "1", "--workers", "0", "--out", "{d}/s.csv"],
     "--workers: must be > 0"),
    (["figures", "--only", "heatmap", "--out", "{d}/figs"], "(did you mean 'heatmaps'?)"),
    (["figures", "--only", "heatmaps", "--out", "{d}/afile"], "exists and is not a directory"),
    (["claims", "--only", "C99"], "--only: unknown value 'C99'"),
    (["claims", "--only", "C1", "--from", "{d}/atlas.csv", "--write", "{d}/missing.md"],
     "does not exist"),
    (["claims", "--only", "C1", "--from", "{d}/atlas.csv", "--write", "{d}/plain.md"],
     "no claims table"),
    (["claims", "--only", "C1", "--write", "{d}/plain.md"],
     "--write: the appendix's verdicts are regions of an atlas"),
    (["claims", "--atlas", "--out", "{d}/atl", "--axis", "densty=on-policy"],
     "--axis: unknown value 'densty' (did you mean 'density'?)"),
    (["claims", "--atlas", "--out", "{d}/atl", "--axis", "density=onpolicy"],
     "--axis density: unknown value 'onpolicy' (did you mean 'on-policy'?)"),
    (["claims", "--atlas", "--out", "{d}/atl", "--axis", "temperature=hot"],
     "--axis temperature: expected numbers, got 'hot'"),
    (["claims", "--atlas", "--out", "{d}/atl", "--axis", "discount=1.5"],
     "discount must be in [0, 1), got 1.5"),
    (["claims", "--atlas", "--out", "{d}/atl", "--axis", "density"], "expected NAME=V1,V2"),
    (["claims", "--atlas"], "--atlas needs --out DIR"),
    (["claims", "--atlas", "--out", "{d}/afile"], "exists and is not a directory"),
    (["claims", "--out", "{d}/atl"], "--out applies to --atlas only"),
    (["claims", "--from", "{d}/missing.csv"], "does not exist"),
    (["claims", "--from", "{d}/existing.csv"], "is not an atlas"),
    (["crosscheck", "--mdp", "{d}/good.npz", "--cutoff", "9", "--out", "{d}/cc"],
     "--cutoff must be <= 4, the highest frequency of the lift's grid 8, got 9"),
    (["crosscheck", "--mdp", "{d}/good.npz", "--actor-from", "{d}/notes.txt", "--out",
      "{d}/cc"], "notes.txt is not a checkpoint of this runner"),
    (["crosscheck", "--mdp", "{d}/missing.npz", "--out", "{d}/cc"], "--mdp: no such file"),
    (["crosscheck", "--mdp", "{d}/good.npz", "--filter-taps", "7", "--out", "{d}/cc"],
     "--filter-taps must be 0 (plain SAC) or in 2..6"),
    (["crosscheck", "--mdp", "{d}/good.npz", "--steps", "500", "--out", "{d}/cc"],
     "--steps 500 does not exceed --learning-starts 1000"),
    (["sac", "--env", "Pendulum-v1", "--critic", "fourier-linear", "--steps", "10"],
     "--critic must be 'mlp' on a non-tabular environment"),
    (["filter", "--taps", "0"], "--taps: must be > 0"),
    (["filter", "--std", "-0.2"], "--std: must be > 0"),
    (["filter", "--out", "{d}/existing.csv"], "exists; pass --force to replace it"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["sac", "--env", "Pendulm-v1", "--steps", "10"], "unknown environment 'Pendulm-v1' "
                                                      "(close matches: Pendulum-v1"),
    (["sac", "--steps", "-5"], "--steps must be an integer >= 1, got -5"),
    (["sac", "--steps", "100", "--learning-starts", "500"], "pass --allow-no-updates"),
    (["sac", "--env", "tabular:{d}/missing.npz", "--steps", "10"], "names no MDP file"),
    (["sac", "--steps", "20", "--learning-starts", "10", "--out", "{d}/afile"],
     "exists and is not a directory"),
    (["generate", "--seed", "-1", "--out", "{d}/m.npz"], "--seed: must be >= 0"),
    (["generate", "--reward", "smoth", "--out", "{d}/new/m.npz"], "(did you mean 'smooth'?)"),
    (["generate", "--successors", "99", "--states", "6", "--out", "{d}/new/m.npz"],
     "--successors must be <= 6"),
    (["solve", "{d}/outdir"], "is a directory, expected an MDP .npz file"),
    (["solve", "{d}/objects.npz"], "holds Python objects"),
    (["solve", *SMALL, "--targets", "foo", "--out", "{d}/new/x.npz"], "unknown target 'foo'"),
    ([], "choose a command: generate, solve, sweep"),
    (["sweep", *SMALL, "--cutoff", "2", "--temperatures", "1", "--out", "{d}/done.csv"],
     "holds another sweep (cutoff: 1 there, 2 here)"),
    (["sweep", *SMALL, "--temperatures", "1", "--out", "{d}/damaged.csv"],
     "is damaged and cannot be resumed"),
    (["sac", "--env", "tabular:{d}/notes.txt", "--steps", "20", "--learning-starts", "10",
      "--out", "{d}/newrun"], "not a fourier_sac MDP file"),
    (["solve", "--states", "6", "--actions", "16", "--cutoff", "1,1"],
     "--cutoff must be an int or a tuple of 1 ints"),
    (["solve", "--cutoff", "1;2"], "--cutoff: expected an integer or one per axis"),
]


@pytest.mark.parametrize("argv, message", BAD_INPUTS,
                         ids=[f"{i:02d}-{' '.join(a[:3])}" for i, (a, _) in
                              enumerate(BAD_INPUTS)])
def test_bad_input_is_one_line_and_writes_nothing(files, argv, message):
    argv = [a.replace("{d}", str(files)) for a in argv]
    before = _snapshot(files)
    code, out, err = run(argv)
    assert code == 2, (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert message in lines[0], lines[0]
    assert lines[0].startswith("fourier-sac")
    assert "Traceback" not in err and "usage:" not in err
    assert _snapshot(files) == before          # nothing created, altered or removed


def test_at_least_25_bad_inputs():
    assert len({tuple(a) for a, _ in BAD_INPUTS}) >= 25


def test_errors_through_the_console_script_are_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "fourier_sac", "solve", "--cutoff", "9",
                           "--max-frequency", "4"], capture_output=True, text=True,
                          cwd=tmp_path, env=dict(os.environ))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cutoff must be <= max_frequency=4, got 9" in lines[0]
    assert "Traceback" not in proc.stderr


# ------------------------------------------------------------ product grids
def test_actions_option_parses_axis_sizes():
    from fourier_sac.cli import _action_shape

    assert _action_shape("16") == 16 and isinstance(_action_shape("16"), int)
    assert _action_shape("16x16") == (16, 16) and _action_shape("4x4x2") == (4, 4, 2)
    from fourier_sac import cli
    assert cli.BANDS == fs.basis.BANDS


def test_product_grid_generate_solve_sweep(tmp_path):
    m = tmp_path / "m.npz"
    code, out, _ = run(["generate", "--states", "8", "--actions", "4x4", "--successors", "3",
                        "--seed", "2", "--out", str(m)])
    assert code == 0 and json.loads(out)["action_shape"] == [4, 4]
    mdp = fs.TabularMDP.load(m)
    ref = fs.garnet(8, (4, 4), 3, bandwidth=2, reward="smooth", discount=0.9, rng=2)
    assert mdp.action_shape == (4, 4)
    assert np.array_equal(mdp.transitions, ref.transitions)
    assert np.array_equal(mdp.rewards, ref.rewards)
    assert read_provenance(m)["settings"]["actions"] == [4, 4]
    out = tmp_path / "r.npz"
    assert run(["solve", str(m), "--cutoff", "1", "--max-frequency", "2", "--band", "l1",
                "--targets", "classic,bandlimited,sinc:2", "--out", str(out)])[0] == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    settings = summary["provenance"]["settings"]
    assert settings["band"] == "l1" and settings["action_shape"] == [4, 4]
    basis = fs.FourierBasis((4, 4), 1, 2, "dft", "l1")
    with np.load(out, allow_pickle=False) as f:
        fp = fs.solve_fixed_point(mdp, f["policy"], basis, 0.5, "bandlimited")
        assert np.allclose(f["bandlimited__q"], fp.q, atol=1e-12)
        assert f["classic__omega"].shape == (8, basis.n_columns)
    code, _, err = run(["solve", "--states", "6", "--actions", "4x2", "--policy", "gaussian",
                        "--cutoff", "1", "--max-frequency", "1"])
    assert code == 0 and err == ""
    args = ["sweep", "--states", "6", "--actions", "4x4", "--max-frequency", "2", "--cutoff",
            "1", "--temperatures", "0.5", "1.0", "--quiet", "--out", str(tmp_path / "s.csv")]
    assert run(args)[0] == 0
    df = read_csv(tmp_path / "s.csv")
    assert len(df) == 4 and (df.n_actions == 16).all()
    settings = read_provenance(tmp_path / "s.csv")["settings"]
    assert settings["actions"] == [4, 4] and settings["band"] == "max"
    before = (tmp_path / "s.csv").read_bytes()
    code, _, err = run([a for a in args if a != "--quiet"])   # the settings read back equal
    assert code == 0 and "complete" in err and (tmp_path / "s.csv").read_bytes() == before


def test_point_mass_kind(tmp_path):
    for actions in ("3", "3x3"):
        m = tmp_path / f"pm{actions}.npz"
        assert run(["generate", "--kind", "point-mass", "--states", "81", "--actions", actions,
                    "--out", str(m)])[0] == 0
        mdp = fs.TabularMDP.load(m)
        ref = fs.point_mass(3, 3, 3, discount=0.9)
        assert mdp.action_shape == (3, 3) and np.array_equal(mdp.transitions, ref.transitions)
    code, out, err = run(["solve", str(m), "--cutoff", "1", "--max-frequency", "2"])
    assert code == 0 and err == "" and json.loads(out)["classic"]["residual"] < 1e-10


def test_one_axis_records_are_unchanged(tmp_path):
    """--band and product grids add nothing to a one-axis command's settings."""
    out = tmp_path / "r.npz"
    assert run(["solve", *SMALL, "--out", str(out)])[0] == 0
    settings = json.loads(out.with_suffix(".json").read_text())["provenance"]["settings"]
    assert "band" not in settings and "action_shape" not in settings
    assert settings["actions"] == 8 and settings["max_frequency"] == 3
    assert run(["solve", *SMALL, "--band", "l2", "--out", str(out), "--force"])[0] == 0
    settings = json.loads(out.with_suffix(".json").read_text())["provenance"]["settings"]
    assert settings["band"] == "l2"


def test_hard_greedy_policy_solves_with_the_suggested_density():
    code, out, err = run(["solve", *SMALL, "--temperature", "0", "--density", "mixed"])
    assert code == 0 and err == ""
    assert json.loads(out)["classic"]["residual"] < 1e-10


def test_per_axis_frequency_limits_on_a_product_grid():
    code, out, err = run(["solve", "--states", "8", "--actions", "4x4x2", "--max-frequency",
                          "2,2,1", "--cutoff", "1,1,0", "--targets", "classic"])
    assert code == 0 and err == ""
    mdp = fs.garnet(8, (4, 4, 2), 5, bandwidth=2, reward="smooth", discount=0.9, rng=0)
    basis = fs.FourierBasis((4, 4, 2), (1, 1, 0), (2, 2, 1))
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, "classic")
    assert json.loads(out)["classic"]["coupling_norm"] == pytest.approx(fp.coupling_norm,
                                                                       rel=1e-9)


def test_claims_atlas_merges_and_refuses_other_settings(tmp_path):
    out = tmp_path / "atl"
    assert run(["claims", "--atlas", "--small", "--only", "C3", "--out", str(out),
                "--quiet"])[0] == 0
    assert not (out / "atlas.partial.csv").exists()
    assert run(["claims", "--atlas", "--small", "--only", "C11", "--out", str(out),
                "--quiet"])[0] == 0
    df = read_csv(out / "atlas.csv")
    assert set(df.claim) == {"C3", "C11"}          # merged: C3 was kept
    code, _, err = run(["claims", "--atlas", "--small", "--seeds", "2", "--only", "C3",
                        "--out", str(out)])
    assert code == 2 and "holds another atlas (n_seeds: 3 there, 2 here)" in err
    code, table, _ = run(["claims", "--from", str(out / "atlas.csv"), "--only", "C11"])
    assert code == 0 and "fails in all" in table


def test_crosscheck_rerun_force_and_changed_mdp(tmp_path):
    pytest.importorskip("torch")
    mdp_file = tmp_path / "g.npz"
    fs.garnet(4, 8, 3, discount=0.8, rng=0).save(mdp_file)
    cmd = ["crosscheck", "--mdp", str(mdp_file), "--steps", "1400", "--every", "200",
           "--learning-starts", "600", "--out", str(tmp_path / "cc"), "--quiet"]
    assert run(cmd)[0] == 0
    first = read_csv(tmp_path / "cc" / "crosscheck.csv")
    assert list(first.step) == [800, 1000, 1200, 1400]
    # the table deleted: the same command rebuilds every row from the run
    (tmp_path / "cc" / "crosscheck.csv").unlink()
    assert run(cmd)[0] == 0
    again = read_csv(tmp_path / "cc" / "crosscheck.csv")
    pd.testing.assert_frame_equal(again, first)
    # --force replaces the run and its table (not an empty table)
    assert run(cmd + ["--force"])[0] == 0
    forced = read_csv(tmp_path / "cc" / "crosscheck.csv")
    np.testing.assert_allclose(forced.rel_error, first.rel_error, rtol=1e-9)
    # another MDP at the same path: the run is refused, not resumed onto it
    fs.garnet(4, 8, 3, discount=0.8, rng=7).save(mdp_file)
    (tmp_path / "cc" / "crosscheck.csv").unlink()
    code, _, err = run(cmd)
    assert code == 2 and "holds a run on another MDP file" in err


def test_sweep_metrics_option(tmp_path):
    args = ["sweep", "--states", "10", "--actions", "16", "--max-frequency", "4",
            "--temperatures", "0.2", "2.0", "--quiet"]
    assert run(args + ["--metrics", "coupling_norm, radius", "--out",
                       str(tmp_path / "m.csv")])[0] == 0
    df = read_csv(tmp_path / "m.csv")
    assert {"coupling_norm", "radius"} <= set(df.columns)
    assert "mll_condition" not in df.columns and "error" not in df.columns
    assert read_provenance(tmp_path / "m.csv")["settings"]["metrics"] == [
        "entropy", "coupling_norm", "radius", "singular"]
    code, _, err = run(args + ["--metrics", "coupling", "--out", str(tmp_path / "x.csv")])
    assert code == 2 and "--metrics" in err and "unknown: 'coupling'" in err
    assert "Traceback" not in err
    # without --quiet the summary shows the columns there are
    code, out, err = run(args[:-1] + ["--metrics", "coupling_norm", "--out",
                                      str(tmp_path / "v.csv")])
    assert code == 0 and "coupling_norm" in out and "Traceback" not in err


def test_npz_writer_replaces_a_file_only_once_whole(tmp_path):
    """fourier-sac solve writes its arrays one at a time into a temporary file: a failure
    (here a block of the wrong width) leaves the old file as it was and no partial one."""
    from fourier_sac.cli import _NpzWriter

    out = tmp_path / "r.npz"
    with _NpzWriter(out) as writer:
        writer.add("a", np.arange(3.0))
        writer.add_rows("q", (3, 2), iter([np.ones((2, 2)), np.zeros((1, 2))]))
    with np.load(out, allow_pickle=False) as z:
        assert z["q"].tolist() == [[1, 1], [1, 1], [0, 0]] and z["a"].tolist() == [0, 1, 2]
    before = out.read_bytes()
    with pytest.raises(RuntimeError, match=r"a block of shape \(1, 3\), expected \(k, 2\)"):
        with _NpzWriter(out) as writer:
            writer.add_rows("q", (3, 2), iter([np.ones((1, 3))]))
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]
