"""TabularMDP: validation, dense/sparse equivalence, converters and .npz round trips."""

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import random_mdp

import fourier_sac as fs


def test_dense_and_sparse_operations_agree():
    d = random_mdp(9, 5, rng=0, sparsity=3)
    s = d.to_sparse()
    assert s.is_sparse and not d.is_sparse
    v = np.random.default_rng(1).standard_normal((9, 2))
    assert np.allclose(d.expect_next(v), s.expect_next(v), atol=1e-14)
    w = np.random.default_rng(2).random((3, 9, 5))
    Kd, Ks = d.state_matrix(w), s.state_matrix(w)
    assert sp.issparse(Ks)
    assert np.allclose(Kd, Ks.toarray(), atol=1e-14)
    # state_matrix with the policy is the state chain; its rows sum to 1
    pi = np.full((9, 5), 0.2)
    assert np.allclose(np.asarray(s.state_matrix(pi).sum(1)).ravel(), 1)
    assert np.allclose(s.to_dense().transitions, d.transitions)


def test_validation_messages():
    P = np.full((3, 4, 3), 1 / 3)
    R = np.zeros((3, 4))
    bad = P.copy()
    bad[1, 2, 0] -= 0.07
    with pytest.raises(ValueError, match=r"transitions\[1, 2\] sums to 0.93, expected 1"):
        fs.TabularMDP(bad, R, 0.9)
    neg = P.copy()
    neg[0, 1, 0], neg[0, 1, 1] = -0.1, 1 / 3 + 0.1
    with pytest.raises(ValueError, match=r"transitions\[0, 1, 0\] is -0.1, expected >= 0"):
        fs.TabularMDP(neg, R, 0.9)
    nan = P.copy()
    nan[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"transitions\[2, 3, 1\] is nan"):
        fs.TabularMDP(nan, R, 0.9)
    with pytest.raises(ValueError, match=r"transitions must have shape \(3, 4, 3\)"):
        fs.TabularMDP(P[:, :3], R, 0.9)
    Rn = R.copy()
    Rn[1, 1] = np.inf
    with pytest.raises(ValueError, match=r"rewards\[1, 1\] is inf"):
        fs.TabularMDP(P, Rn, 0.9)
    for g in (1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match=rf"discount must lie in \[0, 1\), got {g}"):
            fs.TabularMDP(P, R, g)
    with pytest.raises(ValueError, match=r"initial sums to 2"):
        fs.TabularMDP(P, R, 0.9, initial=np.array([1.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match=r"grid must be one of"):
        fs.TabularMDP(P, R, 0.9, grid="circle")
    Ps = sp.csr_matrix(bad.reshape(12, 3))
    with pytest.raises(ValueError, match=r"transitions\[1, 2\] sums to 0.93"):
        fs.TabularMDP(Ps, R, 0.9)
    Pn = sp.csr_matrix(neg.reshape(12, 3))
    with pytest.raises(ValueError, match=r"transitions\[0, 1, 0\] is -0.1"):
        fs.TabularMDP(Pn, R, 0.9)
    with pytest.raises(ValueError, match=r"shape \(12, 3\)"):
        fs.TabularMDP(sp.csr_matrix(np.ones((4, 3)) / 3), R, 0.9)


def test_mdptoolbox_layout_round_trip():
    mdp = random_mdp(5, 3, rng=4)
    P, R = mdp.to_mdptoolbox()
    assert P.shape == (3, 5, 5)
    back = fs.TabularMDP.from_mdptoolbox(P, R, 0.9)
    assert np.array_equal(back.transitions, mdp.transitions)
    sparse = fs.TabularMDP.from_mdptoolbox([sp.csr_matrix(p) for p in P], R, 0.9)
    assert np.allclose(sparse.flat_transitions.toarray(), mdp.flat_transitions)
    # (A, S, S) rewards reduce to their expectation under the transitions
    Rass = np.random.default_rng(0).standard_normal((3, 5, 5))
    m = fs.TabularMDP.from_mdptoolbox(P, Rass, 0.9)
    assert np.allclose(m.rewards, np.einsum("ast,ast->sa", Rass, P))
    ms = fs.TabularMDP.from_mdptoolbox([sp.csr_matrix(p) for p in P], Rass, 0.9)
    assert np.allclose(ms.rewards, m.rewards)
    m1 = fs.TabularMDP.from_mdptoolbox(P, np.arange(5.0), 0.9)
    assert np.array_equal(m1.rewards[:, 2], np.arange(5.0))


@pytest.mark.parametrize("sparse", [False, True])
def test_npz_round_trip_without_pickles(tmp_path, sparse):
    mdp = random_mdp(6, 4, rng=1, sparse=sparse, sparsity=2, grid="interval")
    path = tmp_path / "m.npz"
    mdp.save(path)
    with np.load(path, allow_pickle=False) as f:  # loads without pickles
        assert "rewards" in f.files
    back = fs.TabularMDP.load(path)
    assert back.is_sparse == sparse and back.grid == "interval"
    assert back.discount == mdp.discount
    a = back.flat_transitions.toarray() if sparse else back.flat_transitions
    b = mdp.flat_transitions.toarray() if sparse else mdp.flat_transitions
    assert np.array_equal(a, b) and np.array_equal(back.rewards, mdp.rewards)


@pytest.mark.parametrize("sparse", [False, True])
def test_sampling_matches_transition_probabilities(sparse):
    mdp = random_mdp(4, 3, rng=2, sparse=sparse)
    n = 40_000
    nxt = mdp.sample_next(np.full(n, 2), np.full(n, 1), rng=0)
    freq = np.bincount(nxt, minlength=4) / n
    p = (mdp.flat_transitions[2 * 3 + 1].toarray().ravel() if sparse
         else mdp.transitions[2, 1])
    # 5 standard errors of a binomial proportion
    assert np.all(np.abs(freq - p) < 5 * np.sqrt(p * (1 - p) / n) + 1e-12)
    assert np.array_equal(nxt, mdp.sample_next(np.full(n, 2), np.full(n, 1), rng=0))


def test_to_dense_refuses_huge_problems():
    S, A = 3000, 64
    rows = np.arange(S * A)
    P = sp.csr_matrix((np.ones(S * A), rows // A, np.arange(S * A + 1)), shape=(S * A, S))
    mdp = fs.TabularMDP(P, np.zeros((S, A)), 0.9)
    with pytest.raises(ValueError, match=r"dense transitions would need 4.6 GB"):
        mdp.to_dense()


def test_repr_is_one_line_with_sizes():
    from conftest import assert_one_line_repr

    mdp = random_mdp(7, 12, rng=3)
    assert_one_line_repr(mdp, "n_states=7", "n_actions=12", "dense", "nnz=588",
                         "discount=0.9", "grid='periodic'")
    big = fs.garnet(200, 64, 5, rng=0, discount=0.99).to_sparse()
    assert_one_line_repr(big, "n_states=200", "n_actions=64", "sparse",
                         f"nnz={big.nnz}", "discount=0.99")


def test_from_quantecon_both_forms_agree_with_its_policy_evaluation():
    from quantecon.markov import DiscreteDP

    mdp = fs.garnet(9, 4, 3, rng=5)
    P, R = mdp.to_dense().transitions, mdp.rewards
    sigma = np.argmax(R, axis=1)
    ref = DiscreteDP(R, P, mdp.discount).evaluate_policy(sigma)
    greedy = np.eye(4)[sigma]
    for ddp in (DiscreteDP(R, P, mdp.discount),
                # pair form, sparse Q, pairs deliberately out of order
                DiscreteDP(R.ravel()[::-1], sp.csr_matrix(P.reshape(36, 9)[::-1]),
                           mdp.discount, np.repeat(np.arange(9), 4)[::-1],
                           np.tile(np.arange(4), 9)[::-1])):
        got = fs.TabularMDP.from_quantecon(ddp)
        assert got.n_states == 9 and got.n_actions == 4 and got.discount == mdp.discount
        np.testing.assert_allclose(got.to_dense().transitions, P, atol=0)
        np.testing.assert_allclose(fs.exact_soft_v(got, greedy, 0.0), ref, rtol=1e-12)


def test_from_quantecon_rejects_what_the_grid_cannot_hold():
    from quantecon.markov import DiscreteDP

    R = np.array([[1.0, -np.inf], [0.0, 2.0]])
    with pytest.raises(fs.ValidationError, match=r"R\[0, 1\] is -inf"):
        fs.TabularMDP.from_quantecon(DiscreteDP(R, np.full((2, 2, 2), 0.5), 0.9))
    # state 1 has only one action: not a product grid
    ddp = DiscreteDP(np.zeros(3), np.full((3, 2), 0.5), 0.9, [0, 0, 1], [0, 1, 0])
    with pytest.raises(fs.ValidationError, match="every state must have all 2 actions"):
        fs.TabularMDP.from_quantecon(ddp)


@pytest.mark.parametrize("sparse", [False, True])
def test_propagate_is_the_adjoint_of_expect_next(sparse):
    mdp = random_mdp(7, 5, rng=2, sparse=sparse)
    rng = np.random.default_rng(0)
    w, v = rng.standard_normal((7, 5, 3)), rng.standard_normal((7, 3))
    lhs = np.einsum("sam,sam->m", w, mdp.expect_next(v))
    rhs = np.einsum("sm,sm->m", mdp.propagate(w), v)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12)
    # a state-action distribution goes to the next-state distribution
    pi = np.full((7, 5), 1 / 5)
    d = np.full(7, 1 / 7)
    np.testing.assert_allclose(mdp.propagate(d[:, None] * pi),
                               d @ mdp.state_matrix(pi), rtol=1e-12)


def test_files_that_could_run_code_or_are_malformed_are_named(tmp_path):
    good = random_mdp(3, 2)
    cases = {
        "obj.npz": dict(transitions=np.array([{}], dtype=object), rewards=good.rewards,
                        discount=0.9),
        "disc.npz": dict(transitions=good.transitions, rewards=good.rewards, discount="x"),
        "csr.npz": dict(format="csr", data=np.ones(2), indices=np.zeros(2, int),
                        indptr=np.array([0, 5]), shape=np.array([6, 3]),
                        rewards=good.rewards, discount=0.9),
    }
    messages = {"obj.npz": "holds Python objects", "disc.npz": "discount must be a number",
                "csr.npz": "CSR transitions are malformed"}
    for name, arrays in cases.items():
        np.savez(tmp_path / name, **arrays)
        with pytest.raises(fs.ValidationError, match=messages[name]) as exc:
            fs.TabularMDP.load(tmp_path / name)
        assert "allow_pickle" not in str(exc.value)


@pytest.mark.parametrize("sparse", [False, True])
def test_action_shape_is_validated_saved_and_loaded(tmp_path, sparse):
    base = random_mdp(4, 12, rng=1, sparse=sparse)
    mdp = fs.TabularMDP(base.transitions, base.rewards, 0.9, action_shape=(3, 4))
    assert mdp.action_shape == (3, 4) and mdp.n_action_dims == 2
    np.testing.assert_array_equal(mdp.actions, fs.action_grid((3, 4)))
    assert mdp.actions.shape == (12, 2)
    assert base.action_shape == (12,) and base.actions.shape == (12,)
    mdp.save(tmp_path / "m.npz")
    back = fs.TabularMDP.load(tmp_path / "m.npz")
    assert back.action_shape == (3, 4)
    assert mdp.to_sparse().action_shape == mdp.to_dense().action_shape == (3, 4)
    with pytest.raises(fs.ValidationError, match=r"action_shape \(4, 4\) holds 16 actions but "
                                                 r"the MDP has 12"):
        fs.TabularMDP(base.transitions, base.rewards, 0.9, action_shape=(4, 4))
    with pytest.raises(fs.ValidationError, match=r"action_shape\[1\] must be >= 1"):
        fs.TabularMDP(base.transitions, base.rewards, 0.9, action_shape=(12, 0))


def test_a_malformed_action_shape_entry_is_named(tmp_path):
    good = random_mdp(2, 4)
    np.savez(tmp_path / "m.npz", transitions=good.transitions, rewards=good.rewards,
             discount=0.9, action_shape=np.array([[2, 2]]))
    with pytest.raises(fs.ValidationError, match="action_shape must be a 1-D array"):
        fs.TabularMDP.load(tmp_path / "m.npz")
