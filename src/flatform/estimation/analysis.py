"""Exact sampled-data linear model of the estimator network, and of the team cascade it feeds.

One axis (the axes are decoupled and identical). The estimator network as
:func:`~flatform.estimation.consensus.run_network` (and the simulator) runs it, every message
d periods old::

    state  q(k) = [c(k-1), c(k-2), ..., c(k-d)]     c(k-m): every agent's corrected estimate,
                                                     shape (n, n_o) each; N = d n n_o states
    input  u(k) = [r, r', ..., r^(n_o-1)](k T)
    c_i(k) = (1 - gamma) Phi c_i(k-1) + gamma / |N_i| sum_j M c_j(k-d)     follower
             (M = Phi^d with prediction, I without; the prior xi_i(k) = Phi c_i(k-1))
    c_i(k) = u(k)                                                           leader
    q(k+1) = [c(k), c(k-1), .., c(k-d+1)]

i.e. ``q(k+1) = A q(k) + B u(k)``, ``c(k) = C q(k) + D u(k)``.

Per-mode decomposition (module docstring of :mod:`.consensus`): the eigenvalues of A are
the roots of ``chi_h(z) = z^{d-1} (z - (1 - gamma)) - gamma (1 - h)`` for every eigenvalue h of
``G-bar[F, F]`` (each with multiplicity n_o), and ``n_L d n_o`` zeros (the leaders' delay
line). Eigenvalues of unipotent chains are defective (Jordan blocks of size n_o), so a
numerical ``eig`` of A is perturbed by ~ eps^(1/n_o); the spectral radius is therefore taken
from the modes, and the tests compare characteristic polynomials (determinants), not
eigenvalue lists.

The team cascade: each agent's small-angle X chain (16)-(18) ``p = [X, X', X'', X''']``,
``X'''' = v`` held over a period (zero-order hold, exact ``Phi_4, Gamma_4``), with the law
(17) fed by its own estimate (orders 0..4 of ``c_i(k)``, offsets cancel in error
coordinates)::

    v_i = c_i^(4) - k4 (X_i''' - c_i^(3)) - k3 (X_i'' - c_i^(2)) - k2 (X_i' - c_i^(1)) - k1 (X_i - c_i^(0))

The estimator never reads p, so the team matrix is block lower triangular
``[[A, 0], [Gamma Kff C, I x (Phi_4 - Gamma_4 K)]]`` and its spectrum is the union of the
network's and the agents' chains'. Formation error ``e_i = X_i - r - d_i0``.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import scipy.linalg

from ..errors import ParameterError
from ..graph import Topology
from .consensus import HOLD_MEAN, HOLD_SAMPLE, EstimatorConfig, feedforward_orders, follower_matrix, hold_weights, message_sources, phi_matrix

__all__ = [
    "network_model",
    "mode_polynomial",
    "modal_decomposition",
    "spectral_radius",
    "stability",
    "frequency_response",
    "circle_error",
    "chain_model",
    "team_model",
    "team_frequency_response",
    "team_disturbance_response",
    "team_stability",
    "run_chains",
    "top_order_table",
]


def network_model(topology: Topology, config: EstimatorConfig) -> dict[str, Any]:
    """State-space matrices of the estimator network along one axis (module docstring).

    Parameters
    ----------
    topology : Topology
        The interaction graph and leaders.
    config : EstimatorConfig
        Estimator settings (gain, delay d, prediction, discretization, period).

    Returns
    -------
    dict
        ``A`` (N, N), ``B`` (N, n_o), ``C`` (n n_o, N), ``D`` (n n_o, n_o) with
        ``N = d n n_o``; state index ``((m - 1) n + i) n_o + o`` for ``c_i^(o)(k - m)``,
        output index ``i n_o + o`` for ``c_i^(o)(k)``; ``n_agents``, ``n_orders``, ``delay``.
    """
    n = topology.n_agents
    n_o = config.n_orders
    d = config.delay
    g = config.gamma
    Phi = config.phi()
    M = np.linalg.matrix_power(Phi, d) if config.discretization == "euler" else phi_matrix(n_o, d * config.period)
    if not config.prediction:
        M = np.eye(n_o)
    N = d * n * n_o
    C = np.zeros((n * n_o, N))
    D = np.zeros((n * n_o, n_o))
    lead = topology.is_leader
    sources = message_sources(topology, config.weighting)

    def blk(m: int, j: int) -> slice:
        s = ((m - 1) * n + j) * n_o
        return slice(s, s + n_o)

    for i in range(n):
        rows = slice(i * n_o, (i + 1) * n_o)
        if lead[i]:
            D[rows] = np.eye(n_o)  # leaders: c_i = r
            continue
        nb = sources[i]
        C[rows, blk(1, i)] += (1.0 - g) * Phi  # (1 - gamma) xi_i(k), xi_i(k) = Phi c_i(k-1)
        for j in nb:
            C[rows, blk(d, j)] += (g / len(nb)) * M  # gamma/|N_i| Phi^d c_j(k-d)
    A = np.zeros((N, N))
    B = np.zeros((N, n_o))
    A[: n * n_o] = C
    B[: n * n_o] = D
    if d > 1:
        A[n * n_o :, : (d - 1) * n * n_o] = np.eye((d - 1) * n * n_o)  # delay line
    return {"A": A, "B": B, "C": C, "D": D, "n_agents": n, "n_orders": n_o, "delay": d}


def mode_polynomial(h: float, gamma: float, delay: int) -> np.ndarray:
    """Coefficients (highest first) of ``chi_h(z) = z^{d-1} (z - (1-gamma)) - gamma (1 - h)``.

    Parameters
    ----------
    h : float
        An eigenvalue of ``G-bar[F, F]`` (in (0, 2) on a valid graph).
    gamma : float
        Consensus gain.
    delay : int
        Message delay d >= 1, periods.

    Returns
    -------
    ndarray, shape (delay + 1,)
    """
    c = np.zeros(delay + 1)
    c[0] = 1.0
    c[1] = -(1.0 - gamma)
    c[delay] += -gamma * (1.0 - h)
    return c


def modal_decomposition(topology: Topology, config: EstimatorConfig) -> list[dict[str, Any]]:
    """One entry per eigenvalue h of ``G-bar[F, F]``: its mode's roots and radius.

    Parameters
    ----------
    topology : Topology
        The graph.
    config : EstimatorConfig
        Gain and delay (the only settings the eigenvalues depend on).

    Returns
    -------
    list of dict
        ``h``, ``p = 1 - h`` (eigenvalue of the neighbour-averaging matrix P), ``roots``
        (ndarray, shape (d,), complex, each with multiplicity n_o in A), ``radius``
        (max |root|), ascending in h.
    """
    _, _, h = follower_matrix(topology, config.weighting)
    out = []
    for hv in h:
        roots = np.roots(mode_polynomial(float(hv), config.gamma, config.delay))
        out.append({"h": float(hv), "p": float(1.0 - hv), "roots": roots, "radius": float(np.max(np.abs(roots)))})
    return out


def spectral_radius(topology: Topology, config: EstimatorConfig) -> float:
    """Spectral radius of the estimator network (from the modes; 0 if every agent leads).

    Parameters
    ----------
    topology : Topology
        The graph.
    config : EstimatorConfig
        Settings.

    Returns
    -------
    float
        ``max_h max |roots of chi_h|``; stable iff < 1.
    """
    modes = modal_decomposition(topology, config)
    return max((m["radius"] for m in modes), default=0.0)


def stability(topology: Topology, config: EstimatorConfig) -> dict[str, Any]:
    """Stability verdict of the estimator network.

    Parameters
    ----------
    topology : Topology
        The graph.
    config : EstimatorConfig
        Settings.

    Returns
    -------
    dict
        ``stable`` (bool), ``spectral_radius``, ``time_constant`` (s, ``-T / ln rho``, the
        slowest decay; 0 when rho = 0, inf when unstable), ``h`` (eigenvalues of G-bar[F, F]),
        ``modes`` (:func:`modal_decomposition`), ``proof`` (True when ``gamma <= 1``: stable by
        the theorem of :mod:`.consensus` whatever the graph).
    """
    modes = modal_decomposition(topology, config)
    rho = max((m["radius"] for m in modes), default=0.0)
    tc = 0.0 if rho == 0.0 else (math.inf if rho >= 1.0 else -config.period / math.log(rho))
    return {
        "stable": bool(rho < 1.0),
        "spectral_radius": float(rho),
        "time_constant": float(tc),
        "h": np.array([m["h"] for m in modes]),
        "modes": modes,
        "proof": bool(config.gamma <= 1.0),
    }


def _derivative_vector(omega: float, n: int) -> np.ndarray:
    return (1j * omega) ** np.arange(n)


def frequency_response(topology: Topology, config: EstimatorConfig, omega: float) -> np.ndarray:
    """Steady estimation error for ``r(t) = exp(j omega t)`` (per unit amplitude), per agent and order.

    Parameters
    ----------
    topology : Topology
        The graph.
    config : EstimatorConfig
        Settings.
    omega : float
        Angular frequency, rad/s.

    Returns
    -------
    ndarray, complex, shape (n_agents, n_orders)
        ``E[i, o]``: ``c_i^(o)(k) - r^(o)(kT) = E[i, o] exp(j omega k T)`` in steady state (at
        the sample instants). For the circle ``r = R [cos wt, sin wt]`` the error vector of
        order o of agent i has the constant norm ``R |E[i, o]|`` (X and Y respond to the real
        and imaginary parts). A steady state exists only if the network is stable
        (:func:`stability`); this function does not check.
    """
    sysm = network_model(topology, config)
    A, B, C, D = sysm["A"], sysm["B"], sysm["C"], sysm["D"]
    n, n_o = sysm["n_agents"], sysm["n_orders"]
    s = _derivative_vector(omega, n_o)
    z = np.exp(1j * omega * config.period)
    q = np.linalg.solve(z * np.eye(A.shape[0]) - A, B @ s)
    c = (C @ q + D @ s).reshape(n, n_o)
    return c - s[None, :]


def circle_error(topology: Topology, config: EstimatorConfig, radius: float, omega: float) -> np.ndarray:
    """Steady estimation error amplitude on the circle ``r = R [cos wt, sin wt]``.

    Parameters
    ----------
    topology : Topology
        The graph.
    config : EstimatorConfig
        Settings.
    radius : float
        R, m.
    omega : float
        Angular rate, rad/s.

    Returns
    -------
    ndarray, shape (n_agents, n_orders)
        Norm of the (X, Y) error of order o of each agent, ``m/s^o`` (0 for leaders).
    """
    return radius * np.abs(frequency_response(topology, config, omega))


def chain_model(gains: Sequence[float], period: float) -> dict[str, np.ndarray]:
    """Zero-order-hold model of one agent's 4-integrator chain with the law (17).

    Parameters
    ----------
    gains : sequence of 4 floats
        ``(k1, k2, k3, k4)`` (lowest order first), Hurwitz.
    period : float
        Control period T, s.

    Returns
    -------
    dict
        ``Phi`` (4, 4) and ``Gamma`` (4, 1): exact ZOH of ``p' = A4 p + e4 v``; ``K`` (1, 4)
        feedback; ``Kff`` (1, 5) feedforward of orders 0..4 ``[k1, k2, k3, k4, 1]``;
        ``Acl = Phi - Gamma K`` (4, 4).
    """
    k = np.asarray(gains, dtype=float).reshape(-1)
    if k.size != 4 or not np.all(np.isfinite(k)):
        raise ParameterError(f"gains = {list(k)} must be 4 finite numbers (k1, k2, k3, k4)")
    aug = np.zeros((5, 5))
    aug[np.arange(3), np.arange(1, 4)] = 1.0
    aug[3, 4] = 1.0
    E = scipy.linalg.expm(aug * period)
    Phi, Gam = E[:4, :4].copy(), E[:4, 4:].copy()
    K = k[None, :]
    Kff = np.concatenate([k, [1.0]])[None, :]
    return {"Phi": Phi, "Gamma": Gam, "K": K, "Kff": Kff, "Acl": Phi - Gam @ K}


def team_model(topology: Topology, config: EstimatorConfig, gains: Sequence[float], hold: str = "sample", guidance: str = "estimate") -> dict[str, Any]:
    """Block-triangular team matrix: estimator network -> each agent's chain (module docstring).

    Parameters
    ----------
    topology : Topology
        The graph.
    config : EstimatorConfig
        Estimator settings (orders beyond n_o are fed forward as 0 when n_o < 5).
    gains : sequence of 4 floats
        Chain gains ``(k1, k2, k3, k4)``.
    hold : {"sample", "mean"}
        Fed-forward 4th order: the sampled estimate or its mean over the period
        (:func:`~flatform.estimation.consensus.feedforward_orders`).
    guidance : {"estimate", "neighbors"}
        What the position feedback ``k1 (X_i - X_i^d)`` tracks: the agent's own estimate
        ``c_i^(0) + d_i0`` (default: the cascade) or the paper's neighbour-based guidance (30)
        ``X_i^d = (sum_j (X_j + d_ij) + l_i (r + d_i0)) / (|N_i| + l_i)`` with the estimate's
        orders 1..4 still fed forward. Then the chains are coupled through
        ``W = I - G-bar``: the estimator is still upstream (block triangular), but the chain
        block has one mode per eigenvalue mu of G-bar, ``Acl + w Gamma k1 e_0^T`` with
        ``w = 1 - mu`` (the paper's ``s^4 + k4 s^3 + k3 s^2 + k2 s + k1 mu``), so Hurwitz
        gains no longer suffice.

    Returns
    -------
    dict
        ``A`` (N + 4n, N + 4n), ``B`` (N + 4n, n_o), ``Ce`` (n, N + 4n), ``De`` (n, n_o) with
        the formation error ``e(k) = Ce x(k) + De u(k)``; ``n_est`` = N, ``chain`` (the
        :func:`chain_model` dict), ``network`` (the :func:`network_model` dict).
    """
    net = network_model(topology, config)
    ch = chain_model(gains, config.period)
    n, n_o = net["n_agents"], net["n_orders"]
    N = net["A"].shape[0]
    if guidance not in ("estimate", "neighbors"):
        raise ParameterError(f"guidance = {guidance!r} must be 'estimate' or 'neighbors'")
    Kf = ch["Kff"] @ hold_weights(n_o, config.period, hold)  # (1, n_o): ff = S c_i, v = Kff ff - K p
    k1 = float(ch["K"][0, 0])
    if guidance == "neighbors":
        Kf = Kf.copy()
        Kf[0, 0] -= k1  # the k1 term tracks X_i^d of eq. (30) instead of c_i^(0)
        dl = topology.degrees().astype(float) + topology.is_leader.astype(float)
        Wn = topology.adjacency_matrix() / dl[:, None]  # X^d = W X + b r  (eq. 30, offsets cancel)
        bn = topology.is_leader.astype(float) / dl
    A = np.zeros((N + 4 * n, N + 4 * n))
    B = np.zeros((N + 4 * n, n_o))
    A[:N, :N] = net["A"]
    B[:N] = net["B"]
    for i in range(n):
        r = slice(N + 4 * i, N + 4 * i + 4)
        Ci = net["C"][i * n_o : (i + 1) * n_o]
        Di = net["D"][i * n_o : (i + 1) * n_o]
        A[r, :N] = ch["Gamma"] @ (Kf @ Ci)  # v_i = Kff c_i(k) - K p_i
        B[r] = ch["Gamma"] @ (Kf @ Di)
        A[r, r] = ch["Acl"]
        if guidance == "neighbors":
            for j in topology.neighbors(i):
                A[r, N + 4 * j] += ch["Gamma"][:, 0] * (k1 * Wn[i, j])  # + k1 X_i^d
            B[r, 0] += ch["Gamma"][:, 0] * (k1 * bn[i])
    Ce = np.zeros((n, N + 4 * n))
    De = np.zeros((n, n_o))
    for i in range(n):
        Ce[i, N + 4 * i] = 1.0
    De[:, 0] = -1.0  # e_i = X_i - r
    return {"A": A, "B": B, "Ce": Ce, "De": De, "n_est": N, "chain": ch, "network": net}


def team_stability(topology: Topology, config: EstimatorConfig, gains: Sequence[float], hold: str = "sample", guidance: str = "estimate") -> dict[str, Any]:
    """Stability verdict of the sampled team (estimator network + chains).

    Parameters
    ----------
    topology, config, gains, hold, guidance
        As in :func:`team_model`.

    Returns
    -------
    dict
        ``estimator_radius`` (from the modes, :func:`spectral_radius`), ``chain_radius``
        (eigenvalues of the chains' block: ``Acl`` per agent for ``"estimate"``, the coupled
        block for ``"neighbors"``), ``spectral_radius`` (the larger: the block-triangular
        team's), ``stable`` (bool).
    """
    tm = team_model(topology, config, gains, hold, guidance)
    N = tm["n_est"]
    if guidance == "estimate":
        rc = float(np.max(np.abs(np.linalg.eigvals(tm["chain"]["Acl"]))))
    else:
        rc = float(np.max(np.abs(np.linalg.eigvals(tm["A"][N:, N:]))))
    re_ = spectral_radius(topology, config)
    rho = max(re_, rc)
    return {"estimator_radius": re_, "chain_radius": rc, "spectral_radius": rho, "stable": bool(rho < 1.0)}


def team_frequency_response(
    topology: Topology, config: EstimatorConfig, gains: Sequence[float], omega: float, hold: str = "sample", guidance: str = "estimate"
) -> np.ndarray:
    """Steady formation error for ``r = exp(j omega t)``, per agent (per unit amplitude).

    Parameters
    ----------
    topology : Topology
        The graph.
    config : EstimatorConfig
        Estimator settings.
    gains : sequence of 4 floats
        Chain gains ``(k1, k2, k3, k4)``.
    omega : float
        rad/s.
    hold : {"sample", "mean"}
        As in :func:`team_model`.
    guidance : {"estimate", "neighbors"}
        As in :func:`team_model`.

    Returns
    -------
    ndarray, complex, shape (n_agents,)
        ``e_i(k) = X_i - r - d_i0 = E_i exp(j omega k T)`` at the samples; on the circle of
        radius R the formation error norm is ``R |E_i|``. Leaders' entries are the floor set
        by the zero-order hold alone (their feedforward is exact). Meaningful only if the team is stable
        (:func:`team_stability`); this function does not check.
    """
    tm = team_model(topology, config, gains, hold, guidance)
    A, B, Ce, De = tm["A"], tm["B"], tm["Ce"], tm["De"]
    s = _derivative_vector(omega, config.n_orders)
    z = np.exp(1j * omega * config.period)
    x = np.linalg.solve(z * np.eye(A.shape[0]) - A, B @ s)
    return Ce @ x + De @ s


def team_disturbance_response(
    topology: Topology,
    config: EstimatorConfig,
    gains: Sequence[float],
    omega: float,
    disturbance: np.ndarray,
    hold: str = "sample",
    guidance: str = "estimate",
) -> np.ndarray:
    """Steady formation error for an additive disturbance of every agent's chain state.

    ``p_i(k+1) = ... + w_i exp(j omega k T)``: what the linear chain misses of one held period
    (:mod:`flatform.analysis.hold`) enters here. The estimator does not see it (block
    triangular team), so only the chain block of :func:`team_model` responds.

    Parameters
    ----------
    topology, config, gains, hold, guidance
        As in :func:`team_model`.
    omega : float
        rad/s (any sign).
    disturbance : ndarray, complex, shape (n_agents, 4) or (4,)
        ``w_i`` per agent (one row for all), in the units of ``p = [X, X', X'', X''']``
        (m, m/s, m/s^2, m/s^3).

    Returns
    -------
    ndarray, complex, shape (n_agents,)
        ``e_i(k) = E_i exp(j omega k T)`` at the samples, m (per unit of ``w``).
    """
    tm = team_model(topology, config, gains, hold, guidance)
    N, n = tm["n_est"], topology.n_agents
    w = np.broadcast_to(np.asarray(disturbance, dtype=complex), (n, 4)).reshape(-1)
    Ach = tm["A"][N:, N:]
    z = np.exp(1j * omega * config.period)
    x = np.linalg.solve(z * np.eye(4 * n) - Ach, w)
    return x.reshape(n, 4)[:, 0]


def run_chains(est: np.ndarray, ref: np.ndarray, gains: Sequence[float], period: float, p0: np.ndarray | None = None, hold: str = "sample") -> np.ndarray:
    """Simulate every agent's ZOH chain fed by its estimate (the cascade's second stage).

    Parameters
    ----------
    est : ndarray, shape (n_steps, n_agents, n_axes, n_o)
        ``c_i(k)`` from :func:`~flatform.estimation.consensus.run_network`.
    ref : ndarray, shape (n_steps, >= 1, n_axes)
        Reference samples (order-major); order 0 is used for the error.
    gains : sequence of 4 floats
        ``(k1, k2, k3, k4)``.
    period : float
        T, s.
    p0 : ndarray, shape (n_agents, n_axes, 4), optional
        Initial chain states ``[X, X', X'', X''']`` (default: at the true reference).
    hold : {"sample", "mean"}
        As in :func:`team_model`; the feedforward is taken with the compiled
        :func:`~flatform.estimation.consensus.feedforward_orders`.

    Returns
    -------
    ndarray, shape (n_steps, n_agents, n_axes)
        Formation error ``X_i(kT) - r(kT)`` (offsets cancel), m.
    """
    ch = chain_model(gains, period)
    n_steps, n, n_axes, n_o = est.shape
    ff = np.zeros((n_steps, n, n_axes, 5))
    hold_weights(n_o, period, hold)  # validates hold
    hflag = HOLD_MEAN if hold == "mean" else HOLD_SAMPLE
    for k in range(n_steps):
        for i in range(n):
            feedforward_orders(est[k, i], period, hflag, ff[k, i])
    if p0 is None:
        p = np.zeros((n, n_axes, 4))
        m = min(4, ref.shape[1])
        p[..., :m] = np.broadcast_to(ref[0, :m, :].T, (n, n_axes, m))
    else:
        p = np.array(p0, dtype=float)
    K, Kf = ch["K"][0], ch["Kff"][0]
    err = np.empty((n_steps, n, n_axes))
    for k in range(n_steps):
        err[k] = p[..., 0] - ref[k, 0, :][None, :]
        v = ff[k] @ Kf - p @ K  # eq. (17) with the estimate as feedforward
        p = p @ ch["Phi"].T + v[..., None] * ch["Gamma"][:, 0]
    return err


def top_order_table(
    topology: Topology | None = None,
    gains: Sequence[float] = (16.0, 32.0, 24.0, 8.0),
    n_orders: Sequence[int] = (5, 6, 7),
    delays: Sequence[int] = (1, 2, 5),
    radius: float = 2.0,
    omega: float = 0.65,
    period: float = 0.02,
    hold: str = "sample",
    weighting: str = "upstream",
) -> list[dict[str, Any]]:
    """The effect of the top order and of the message delay on the circle (docs/ESTIMATION.md).

    Parameters
    ----------
    topology : Topology, optional
        Default: the paper's ring 0-1-2-3-0 with leader 0 (``Topology.preset("paper-ring")``).
    gains : sequence of 4 floats
        Chain gains ``(k1, k2, k3, k4)``; default all poles at -2 rad/s.
    n_orders, delays : sequences of int
        Rows: every pair.
    radius, omega : float
        Circle ``R [cos wt, sin wt]``, m and rad/s (default sec. 5.3: 2 m at 1.3 m/s).
    period : float
        Control period T, s.
    hold : {"sample", "mean"}
        Fed-forward 4th order (:func:`team_model`).
    weighting : {"uniform", "upstream"}
        The estimator's averaging (:func:`~flatform.estimation.consensus.message_sources`).

    Returns
    -------
    list of dict
        Per (n_orders, delay): ``spectral_radius``; ``estimation_error_max`` (ndarray,
        shape (min(n_o, 5),): worst follower's error of orders 0..4, m/s^o);
        ``formation_error_max`` (worst agent, m); ``formation_error_floor`` (a leader's
        error: exact feedforward, only the zero-order hold, m).
    """
    topo = Topology.preset("paper-ring") if topology is None else topology
    lead = list(topo.leaders)
    rows = []
    for n_o in n_orders:
        for d in delays:
            cfg = EstimatorConfig(n_orders=int(n_o), delay=int(d), period=period, weighting=weighting)
            est = circle_error(topo, cfg, radius, omega)
            form = radius * np.abs(team_frequency_response(topo, cfg, gains, omega, hold))
            rows.append(
                {
                    "n_orders": int(n_o),
                    "delay": int(d),
                    "spectral_radius": spectral_radius(topo, cfg),
                    "estimation_error_max": est.max(axis=0)[:5],
                    "formation_error_max": float(form.max()),
                    "formation_error_floor": float(form[lead].max()),
                }
            )
    return rows


def _markdown(rows: list[dict[str, Any]], title: str) -> str:
    lines = [
        title,
        "",
        "| n_o | d | rho | e0 (m) | e1 (m/s) | e2 (m/s^2) | e3 (m/s^3) | e4 (m/s^4) | formation, worst (mm) | hold floor (mm) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        e = r["estimation_error_max"]
        lines.append(
            f"| {r['n_orders']} | {r['delay']} | {r['spectral_radius']:.4f} | "
            + " | ".join(f"{v:.2e}" for v in e)
            + f" | {1e3 * r['formation_error_max']:.3f} | {1e3 * r['formation_error_floor']:.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    """Print the tables of docs/ESTIMATION.md (``python -m flatform.estimation``, about 30 s).

    Returns
    -------
    None
        Markdown on standard output.
    """
    from .consensus import hop_distance

    fast = (16.0, 32.0, 24.0, 8.0)
    w = 0.45
    slow = (w**4, 4 * w**3, 6 * w**2, 4 * w)
    print(
        "Gain gamma = 1 on valid graphs (T = 0.02 s, n_o = 7). h: eigenvalues of G-bar[F, F]; rho: spectral "
        "radius of the uniform consensus per delay d (upstream: 0); circle of sec. 5.3 (2 m, 0.65 rad/s), "
        "chains at -2 rad/s, hold = mean: worst formation error, mm"
    )
    print()
    print("| graph | n | depth | h_min | h_max | rho d=1 | rho d=2 | rho d=5 | uniform d=1 | uniform d=2 | upstream d=1 | upstream d=2 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    graphs = [
        ("paper ring, leader 0", Topology.preset("paper-ring")),
        ("line, leader at an end", Topology.line(20)),
        ("ring, 1 leader", Topology.ring(30)),
        ("star, leader = hub", Topology.star(30)),
        ("grid 6x6, corner leader", Topology.grid(6, 6)),
        ("complete", Topology.complete(30)),
    ]
    graphs += [(f"random geometric, mean degree 4, seed {k}", Topology.random_geometric(50, 4.0, seed=k)) for k in range(2)]
    for name, topo in graphs:
        _, _, h = follower_matrix(topo)
        rhos = [spectral_radius(topo, EstimatorConfig(delay=d, weighting="uniform")) for d in (1, 2, 5)]
        errs = [
            2.0e3 * np.abs(team_frequency_response(topo, EstimatorConfig(delay=d, weighting=wt), fast, 0.65, "mean")).max()
            for wt in ("uniform", "upstream")
            for d in (1, 2)
        ]
        print(
            f"| {name} | {topo.n_agents} | {int(hop_distance(topo).max())} | {h.min():.4f} | {h.max():.4f} | "
            + " | ".join(f"{r:.4f}" for r in rhos)
            + " | "
            + " | ".join(f"{e:.3g}" for e in errs)
            + " |"
        )
    print()
    for wt, holds in (("uniform", ("sample", "mean")), ("upstream", ("mean",))):
        for hold in holds:
            for gains, gname in ((fast, "all poles at -2 rad/s (k = 16, 32, 24, 8)"), (slow, "of paper-experiment-stable (all poles at -0.45 rad/s)")):
                rows = top_order_table(gains=gains, hold=hold, weighting=wt)
                print(_markdown(rows, f"Paper ring, weighting = {wt}, hold = {hold}, chains {gname}"))
                print()
    print("Paper ring, defaults, hold = mean, sec. 5.3 circle: own-estimate guidance vs the paper's (30)")
    print()
    print("| chain gains | estimate: rho | tau (s) | formation (mm) | neighbours (30): rho | tau (s) | formation (mm) |")
    print("|---|---|---|---|---|---|---|")
    topo = Topology.preset("paper-ring")
    cfg = EstimatorConfig()
    for name, gains in (("Table 2, k1<->k4 (1.0, 1.8, 2.5, 1.3)", (1.0, 1.8, 2.5, 1.3)), ("-2 rad/s", fast), ("-0.45 rad/s", slow)):
        row = [name]
        for g in ("estimate", "neighbors"):
            rho = team_stability(topo, cfg, gains, "mean", g)["spectral_radius"]
            if rho < 1.0:
                e = 2.0e3 * np.abs(team_frequency_response(topo, cfg, gains, 0.65, "mean", g)).max()
                row += [f"{rho:.5f}", f"{-cfg.period / math.log(rho):.2f}", f"{e:.4f}"]
            else:
                row += [f"{rho:.5f}", "unstable", "-"]
        print("| " + " | ".join(row) + " |")
