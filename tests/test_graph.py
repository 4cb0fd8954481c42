"""Tests of flatform.graph: the interaction matrices of section 2 (eqs. 1-2, Prop. 1-2, Cor. 1-2)."""

from __future__ import annotations

import math
import pickle

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatform.errors import GraphError
from flatform.graph import Topology

# ----------------------------------------------------------------------------------------------
# strategies
# ----------------------------------------------------------------------------------------------


@st.composite
def connected_graphs(draw, min_n: int = 1, max_n: int = 12):
    """(n, edges, leaders): random spanning tree + random extra edges, random labels, leaders."""
    n = draw(st.integers(min_n, max_n))
    perm = draw(st.permutations(range(n)))
    edges = set()
    for k in range(1, n):
        parent = draw(st.integers(0, k - 1))
        a, b = perm[k], perm[parent]
        edges.add((min(a, b), max(a, b)))
    others = [(i, j) for i in range(n) for j in range(i + 1, n) if (i, j) not in edges]
    if others:
        extra = draw(st.lists(st.sampled_from(others), unique=True, max_size=len(others)))
        edges.update(extra)
    edges = sorted(edges)
    # random orientation and order of the edge list
    flips = draw(st.lists(st.booleans(), min_size=len(edges), max_size=len(edges)))
    edges = [(j, i) if f else (i, j) for (i, j), f in zip(edges, flips)]
    edges = draw(st.permutations(edges))
    leaders = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=n, unique=True))
    return n, list(edges), leaders


@st.composite
def forests_with_leaders(draw):
    """Disconnected graph: s connected blocks on consecutive ids, each with >= 1 leader."""
    s = draw(st.integers(1, 4))
    n_total, edges, leaders = 0, [], []
    for _ in range(s):
        n, e, l = draw(connected_graphs(max_n=5))
        edges += [(i + n_total, j + n_total) for i, j in e]
        leaders += [x + n_total for x in l]
        n_total += n
    return n_total, edges, leaders, s


# ----------------------------------------------------------------------------------------------
# the paper's ring (Figure 1), matrices written out by hand
# ----------------------------------------------------------------------------------------------

# paper agents 1-2-3-4-1, leader 1  ->  0-based ring 0-1-2-3-0, leader 0
G_RING = np.array(
    [
        [3.0, -1.0, 0.0, -1.0],  # |N_1| = 2, l_1 = 1
        [-1.0, 2.0, -1.0, 0.0],
        [0.0, -1.0, 2.0, -1.0],
        [-1.0, 0.0, -1.0, 2.0],
    ]
)
GBAR_RING = np.array(
    [
        [1.0, -1 / 3, 0.0, -1 / 3],  # row divided by |N_1| + l_1 = 3
        [-1 / 2, 1.0, -1 / 2, 0.0],  # rows divided by |N_i| = 2
        [0.0, -1 / 2, 1.0, -1 / 2],
        [-1 / 2, 0.0, -1 / 2, 1.0],
    ]
)


def test_paper_ring_matrices_by_hand():
    t = Topology.preset("paper-ring")
    assert t.n_agents == 4
    assert t.edges == ((0, 1), (0, 3), (1, 2), (2, 3))
    assert t.leaders == (0,)
    np.testing.assert_array_equal(t.is_leader, [True, False, False, False])
    A = np.array([[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]], dtype=float)
    np.testing.assert_array_equal(t.adjacency_matrix(), A)
    np.testing.assert_array_equal(t.degree_matrix(), np.diag([2.0, 2.0, 2.0, 2.0]))
    np.testing.assert_array_equal(t.leader_matrix(), np.diag([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(t.laplacian(), np.diag([2.0] * 4) - A)
    np.testing.assert_array_equal(t.interaction_matrix(), G_RING)  # eq. (1)
    np.testing.assert_allclose(t.normalized_interaction_matrix(), GBAR_RING, rtol=0, atol=1e-15)  # eq. (2)
    assert t.neighbors(2) == (1, 3)  # "quadrotor 3 has two neighbors, 2 and 4" (sec. 5.1)


def test_paper_ring_eigenvalues_closed_form():
    # By the symmetry 1 <-> 3: the antisymmetric mode (0, 1, 0, -1) has eigenvalue 1; on symmetric
    # vectors (a, b, c, b) G-bar acts as 1 + N, N = [[0,-2/3,0],[-1/2,0,-1/2],[0,-1,0]],
    # det(N - mu) = -mu (mu^2 - 5/6)  ->  eigenvalues 1, 1 +- sqrt(5/6).
    t = Topology.preset("paper-ring")
    q = math.sqrt(5.0 / 6.0)
    np.testing.assert_allclose(t.normalized_eigenvalues(), [1 - q, 1.0, 1.0, 1 + q], rtol=0, atol=1e-14)
    # and G itself is positive definite (Prop. 1)
    assert np.linalg.eigvalsh(t.interaction_matrix()).min() > 0.1


def test_gbar_not_symmetric_and_not_pd_as_quadratic_form():
    # NOTES item 19: Cor. 2 calls G-bar positive-definite, but G-bar is not symmetric.
    gb = Topology.preset("paper-ring").normalized_interaction_matrix()
    assert gb[0, 1] == pytest.approx(-1 / 3) and gb[1, 0] == pytest.approx(-1 / 2)
    assert np.abs(gb - gb.T).max() > 0.1
    # It is not even positive definite as a quadratic form: star with hub 0 and leader leaf 1.
    t = Topology.star(6, leaders=(1,))
    gb = t.normalized_interaction_matrix()
    x = np.array([1.0, 0.0, 1.0, 1.0, 1.0, 1.0]) * np.array([1.0, 0, 0.5, 0.5, 0.5, 0.5])
    # x^T G-bar x by hand: hub row (1, -1/5 each leaf), leaf rows (-1, 1): = 1 - 4*0.5/5 - 4*0.5 + 4*0.25
    assert x @ gb @ x == pytest.approx(1 - 0.4 - 2.0 + 1.0)
    assert x @ gb @ x < 0
    # ...while its eigenvalues are real and positive (Prop. 2), which is what holds.
    assert t.normalized_eigenvalues().min() > 0


# ----------------------------------------------------------------------------------------------
# Prop. 1, Cor. 1, Prop. 2 on random graphs
# ----------------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(connected_graphs())
def test_random_connected_graph_properties(data):
    n, edges, leaders = data
    t = Topology(n, edges, leaders)
    G = t.interaction_matrix()
    np.testing.assert_array_equal(G, G.T)
    # Prop. 1: G positive definite -> Cholesky succeeds, min eigenvalue > 0
    np.linalg.cholesky(G)
    assert np.linalg.eigvalsh(G).min() > 1e-9
    # Remark 1: networkx's Laplacian agrees with G^D - G^A
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    np.testing.assert_array_equal(nx.laplacian_matrix(g, nodelist=range(n)).toarray(), t.laplacian())
    # G-bar built independently: solve (G^D + G^L) Gbar = G
    DL = np.diag([g.degree[i] + (1.0 if i in leaders else 0.0) for i in range(n)])
    gbar = t.normalized_interaction_matrix()
    np.testing.assert_allclose(gbar, np.linalg.solve(DL, G), rtol=0, atol=1e-14)
    # Prop. 2: eig(G-bar) by the general (non-symmetric) solver are real and equal to eigh route
    lam = np.linalg.eigvals(gbar)
    assert np.abs(lam.imag).max() < 1e-12
    np.testing.assert_allclose(np.sort(lam.real), t.normalized_eigenvalues(), rtol=0, atol=1e-12)
    # similarity transform of the proof of Prop. 2
    s = np.sqrt(np.diag(DL))
    S = (s[:, None] * gbar) / s[None, :]
    np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-14)
    # Cor. 2 (as NOTES 19 reads it): eigenvalues real and in (0, 2)
    ev = t.normalized_eigenvalues()
    assert ev.min() > 0 and ev.max() < 2
    assert np.all(np.diff(ev) >= 0)
    # csr neighbour lists match neighbors(i)
    indptr, indices = t.csr()
    assert indptr.dtype == np.int64 and indices.dtype == np.int64
    assert indptr.shape == (n + 1,) and indices.shape == (2 * len(t.edges),)
    for i in range(n):
        assert tuple(indices[indptr[i] : indptr[i + 1]].tolist()) == t.neighbors(i)
        assert t.neighbors(i) == tuple(sorted(g.neighbors(i)))
    # guidance gain bound ||G-bar^{-1}||_2
    assert t.guidance_gain_bound() == pytest.approx(np.linalg.norm(np.linalg.inv(gbar), 2), rel=1e-10)
    # round trips
    assert Topology.from_dict(t.to_dict()) == t
    assert Topology.from_networkx(t.to_networkx(), t.leaders) == t
    assert t.components() == [tuple(range(n))]


@settings(max_examples=100, deadline=None)
@given(forests_with_leaders())
def test_corollary1_block_diagonal(data):
    n, edges, leaders, s = data
    t = Topology(n, edges, leaders)
    comps = t.components()
    assert len(comps) == s  # blocks on consecutive ids; each block is connected
    G = t.interaction_matrix()
    # block diagonal: no entry couples two components
    label = np.empty(n, dtype=int)
    for k, c in enumerate(comps):
        label[list(c)] = k
    assert np.all(G[label[:, None] != label[None, :]] == 0)
    np.linalg.cholesky(G)  # Cor. 1: positive definite
    for c in comps:
        blk = G[np.ix_(c, c)]
        assert np.linalg.eigvalsh(blk).min() > 0
    ev = t.normalized_eigenvalues()
    assert ev.min() > 0 and ev.max() < 2


def test_laplacian_alone_is_singular():
    # without G^L the matrix is only semi-definite: the test of Prop. 1 can fail
    t = Topology.ring(5)
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(t.laplacian())
    np.testing.assert_allclose(t.laplacian() @ np.ones(5), 0.0)
    np.linalg.cholesky(t.interaction_matrix())


def test_isolated_leader_allowed():
    t = Topology(3, [(1, 2)], leaders=(0, 2))
    assert t.components() == [(0,), (1, 2)]
    assert t.neighbors(0) == ()
    np.testing.assert_array_equal(t.normalized_interaction_matrix()[0], [1.0, 0.0, 0.0])
    np.linalg.cholesky(t.interaction_matrix())


def test_guidance_gain_bound_relates_errors():
    t = Topology.preset("paper-ring")
    gbar = t.normalized_interaction_matrix()
    b = t.guidance_gain_bound()
    sv = np.linalg.svd(gbar, compute_uv=False)
    assert b == pytest.approx(1.0 / sv.min(), rel=1e-12)
    rng = np.random.default_rng(3)
    e = rng.normal(size=(200, 4))
    ratio = np.linalg.norm(e, axis=1) / np.linalg.norm(e @ gbar.T, axis=1)
    assert ratio.max() <= b * (1 + 1e-12)
    # attained by the right singular vector of the smallest singular value
    _, _, vt = np.linalg.svd(gbar)
    v = vt[-1]
    assert np.linalg.norm(v) / np.linalg.norm(gbar @ v) == pytest.approx(b, rel=1e-10)


# ----------------------------------------------------------------------------------------------
# validation messages
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        ((0, [], [0]), ["n_agents", "0", "positive"]),
        ((-3, [], [0]), ["n_agents", "-3"]),
        ((2.5, [], [0]), ["n_agents", "2.5"]),
        ((True, [], [0]), ["n_agents", "True"]),
        ((4, [(0, 1), (1, 7)], [0]), ["edges[1]", "(1, 7)", "7", "n_agents = 4", "0..3"]),
        ((4, [(0, 1), (-1, 2)], [0]), ["edges[1]", "-1"]),
        ((4, [(0, 1), (2, 2)], [0]), ["edges[1] = (2, 2)", "self-loop", "simple (section 2)"]),
        ((4, [(0, 1), (1, 2), (0, 1)], [0]), ["edges[2] = (0, 1)", "duplicates edges[0]", "simple"]),
        ((4, [(0, 1), (1, 2), (1, 0)], [0]), ["edges[2] = (1, 0)", "duplicates edges[0] = (0, 1)"]),
        ((4, [(0, 1, 2)], [0]), ["edges[0]", "pair"]),
        ((4, [(0, "a")], [0]), ["edges[0][1]", "'a'", "integer"]),
        ((4, [(0, 1), (1, 2), (2, 3)], []), ["leaders", "empty", "Proposition 1", "leaders=(0,)"]),
        ((4, [(0, 1), (1, 2), (2, 3)], [0, 4]), ["leaders[1] = 4", "out of range", "n_agents = 4"]),
        ((4, [(0, 1), (1, 2), (2, 3)], [2, 0, 2]), ["leaders[2] = 2", "duplicates leaders[0]"]),
        (
            (7, [(0, 1), (1, 2), (2, 3), (4, 5), (5, 6)], [0]),
            ["agents [4, 5, 6] form a connected component with no leader", "`leaders`", "Corollary 1"],
        ),
        ((3, [(0, 1)], [0]), ["agents [2]", "no leader"]),
    ],
)
def test_graph_errors(args, fragments):
    with pytest.raises(GraphError) as exc:
        Topology(*args)
    assert isinstance(exc.value, ValueError)
    msg = str(exc.value)
    for f in fragments:
        assert f in msg, (f, msg)


def test_two_leaderless_components_both_named():
    with pytest.raises(GraphError) as exc:
        Topology(6, [(0, 1), (2, 3), (4, 5)], [2])
    msg = str(exc.value)
    assert "agents [0, 1]" in msg and "agents [4, 5]" in msg and "[2, 3]" not in msg


def test_factory_and_dict_errors():
    with pytest.raises(GraphError, match=r"n = 2.*ring needs n >= 3"):
        Topology.ring(2)
    with pytest.raises(GraphError, match=r"preset name = 'nope'.*paper-ring"):
        Topology.preset("nope")
    with pytest.raises(GraphError, match=r"missing key\(s\) \['leaders'\]"):
        Topology.from_dict({"n_agents": 2, "edges": [[0, 1]]})
    with pytest.raises(GraphError, match=r"unknown key\(s\) \['extra'\]"):
        Topology.from_dict({"n_agents": 2, "edges": [[0, 1]], "leaders": [0], "extra": 1})
    with pytest.raises(GraphError, match="directed"):
        Topology.from_networkx(nx.DiGraph([(0, 1)]), [0])
    with pytest.raises(GraphError, match=r"mean_degree = 0"):
        Topology.random_geometric(10, mean_degree=0)
    with pytest.raises(GraphError, match=r"i = 9 is out of range"):
        Topology.ring(4).neighbors(9)


# ----------------------------------------------------------------------------------------------
# factories, conversions, immutability
# ----------------------------------------------------------------------------------------------


def test_factories_match_networkx_generators():
    for topo, g in [
        (Topology.ring(6), nx.cycle_graph(6)),
        (Topology.line(5), nx.path_graph(5)),
        (Topology.star(5), nx.star_graph(4)),
        (Topology.complete(5), nx.complete_graph(5)),
    ]:
        assert set(topo.edges) == {(min(a, b), max(a, b)) for a, b in g.edges}
        assert topo.leaders == (0,)
    s = Topology.star(5)
    assert s.neighbors(0) == (1, 2, 3, 4) and s.neighbors(3) == (0,)
    gr = Topology.grid(2, 3)
    # agent r*cols + c: 0 1 2 / 3 4 5
    assert gr.edges == ((0, 1), (0, 3), (1, 2), (1, 4), (2, 5), (3, 4), (4, 5))
    assert Topology.complete(1).n_agents == 1 and Topology.line(1).edges == ()
    assert Topology.ring(4, leaders=(1, 3)).leaders == (1, 3)


def test_from_networkx_relabels_sorted():
    g = nx.Graph([(1, 2), (2, 3), (3, 4), (4, 1)])  # the paper's labels 1..4
    t = Topology.from_networkx(g, leaders=[1])
    assert t == Topology.preset("paper-ring")
    g2 = nx.Graph([("c", "a"), ("a", "b")])
    t2 = Topology.from_networkx(g2, leaders=["b"])  # a->0, b->1, c->2
    assert t2.edges == ((0, 1), (0, 2)) and t2.leaders == (1,)


def test_random_geometric_mean_degree_and_determinism():
    t, xy = Topology.random_geometric(500, mean_degree=6.0, seed=0, return_positions=True)
    mean_deg = 2 * len(t.edges) / t.n_agents
    assert abs(mean_deg - 6.0) < 0.3 * 6.0
    # the boundary-corrected radius gives the requested degree on average over seeds
    avg = np.mean([2 * len(Topology.random_geometric(500, 6.0, seed=s).edges) / 500 for s in range(10)])
    assert abs(avg - 6.0) < 0.05 * 6.0
    # edges are exactly the pairs closer than the radius used; check with positions by brute force
    d = np.linalg.norm(xy[:, None] - xy[None, :], axis=-1)
    iu = np.triu_indices(500, 1)
    dist_edges = np.array([d[i, j] for i, j in t.edges])
    non_edges = np.ones((500, 500), dtype=bool)
    for i, j in t.edges:
        non_edges[i, j] = False
    d_non = d[iu][non_edges[iu]]
    assert dist_edges.max() < d_non.min()
    # one leader (the lowest id) per component
    comps = t.components()
    assert t.leaders == tuple(sorted(min(c) for c in comps))
    # same seed -> same graph; other seed -> other graph
    assert Topology.random_geometric(500, 6.0, seed=0) == t
    assert Topology.random_geometric(500, 6.0, seed=1) != t
    assert Topology.random_geometric(500, 6.0, seed=np.random.default_rng(0)) == t


def test_dict_roundtrip_immutability_repr_pickle():
    t = Topology.preset("paper-ring")
    d = t.to_dict()
    assert d == {"n_agents": 4, "edges": [[0, 1], [0, 3], [1, 2], [2, 3]], "leaders": [0]}
    assert Topology.from_dict(d) == t
    assert eval(repr(t), {"Topology": Topology}) == t
    assert pickle.loads(pickle.dumps(t)) == t
    assert hash(Topology(4, [(3, 0), (2, 1), (1, 0), (3, 2)], [0])) == hash(t)
    with pytest.raises(AttributeError):
        t.n_agents = 5
    with pytest.raises(AttributeError):
        t._edges = ()
    with pytest.raises(ValueError):
        t.is_leader[1] = True
    with pytest.raises(ValueError):
        t.interaction_matrix()[0, 0] = 7.0
    assert t.interaction_matrix()[0, 0] == 3.0
    assert Topology.preset_names() == ("paper-ring",)
    g = t.to_networkx()
    assert nx.get_node_attributes(g, "leader") == {0: True, 1: False, 2: False, 3: False}
