"""``flatform world SCENARIO``: the plant in real time, standing in for the vehicles and the motion capture.

The team's state is integrated at the physics rate with the simulator's compiled RK4
(:func:`flatform.sim._physics.rk4_scalar`, no copy), one physics step per ``dt_physics`` of
wall-clock time, each agent's latest command held (zero-order hold). At every control period
k it publishes each agent's measurement ``meas/<i>`` (the state plus the scenario's sensor
noise, drawn as the simulator draws it: ``default_rng([sim.seed, 2])``, one (n, 12) normal
block per period) and records the ground truth. A command of period k that has not arrived
by the end of period k is counted missing. An agent whose liveliness token disappears is
removed from the flight (its state is frozen from then on; the event is recorded). The
world starts once every agent declared ``ready/<i>`` (the barrier), bounded by a timeout.
"""

from __future__ import annotations

import collections
import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import agent as A
from ..errors import FlatformError
from . import wire
from .net import open_session

__all__ = ["WorldNode"]


class WorldNode:
    """The world of a scenario's plan as a Zenoh participant.

    Parameters
    ----------
    plan : BuiltScenario
        The scenario's plan.
    team : str
        The key-space word.
    listen, connect : list of str
        Zenoh endpoints.
    """

    def __init__(self, plan: Any, team: str, listen: list[str], connect: list[str]) -> None:
        from ..sim.setup import noise_std, team_arrays

        self.plan, self.sc, self.team = plan, plan.scenario, team
        self.listen, self.connect = list(listen), list(connect)
        s = self.sc.sim
        self.n = plan.n_agents
        self.T, self.nsub, self.n_steps = s.control_period, s.n_sub, s.n_steps
        self.dt = self.T / self.nsub
        ta = team_arrays([plan], self.n_steps, self.T)
        self.P = ta.P
        self.X = ta.X0.copy()
        self.U = np.zeros((self.n, 4))
        self.U[:, 0] = self.P[:, A.P_M] * self.P[:, A.P_G]  # hover, as the simulator starts
        self.std = noise_std(self.sc)
        self.noisy = bool(np.any(self.std > 0))
        self.rng = np.random.default_rng([s.seed, 2])
        self.tilt_cos = math.cos(math.radians(s.tilt_limit_deg))
        self.cmd_q: collections.deque = collections.deque(maxlen=64 * self.n)
        self.alive_q: collections.deque = collections.deque(maxlen=64 * self.n)
        self.ready: set[int] = set()
        self.ready_ev = threading.Event()
        self.v_cmd = wire.Validator(self.n, {wire.CMD: 4}, {wire.CMD: set(range(self.n))})
        self.last_cmd = np.full(self.n, -1, dtype=np.int64)
        self.missing = np.zeros(self.n, dtype=np.int64)
        self.dead = np.zeros(self.n, dtype=bool)
        self.events: list[dict[str, Any]] = []
        self.rec_x = np.full((self.n_steps + 1, self.n, 12), np.nan)
        self.rec_u = np.full((self.n_steps + 1, self.n, 4), np.nan)
        self.late_steps = 0
        self.max_lag = 0.0
        self.status, self.reason, self.k_end = "completed", "", self.n_steps
        self.stop = threading.Event()

    def _on_cmd(self, sample: Any) -> None:
        try:
            j = int(str(sample.key_expr).rsplit("/", 1)[-1])
        except ValueError:
            return
        m = self.v_cmd.check(sample.payload.to_bytes(), j)
        if m is not None:
            self.cmd_q.append(m)

    def _on_ready(self, sample: Any) -> None:
        key = str(sample.key_expr).rsplit("/", 1)[-1]
        if "DELETE" not in str(sample.kind) and key.isdigit():
            self.ready.add(int(key))
            if len(self.ready) >= self.n:
                self.ready_ev.set()

    def _on_alive(self, sample: Any) -> None:
        key = str(sample.key_expr).rsplit("/", 1)[-1]
        if key.isdigit():
            self.alive_q.append((int(key), str(sample.kind), time.time()))

    def _drain(self, k: int) -> None:
        while self.cmd_q:
            m = self.cmd_q.popleft()
            j = m.sender
            if m.seq > self.last_cmd[j] and not self.dead[j]:
                self.last_cmd[j] = m.seq
                self.U[j] = m.data
                if m.seq <= self.n_steps:
                    self.rec_u[m.seq, j] = m.data
        while self.alive_q:
            j, kind, tw = self.alive_q.popleft()
            if not 0 <= j < self.n:
                continue
            if "DELETE" in kind and not self.dead[j]:
                self.dead[j] = True
                self.events.append({"event": "agent_lost", "agent": j, "wall": tw, "t": k * self.T})
            elif "DELETE" not in kind and self.dead[j]:  # back: its link's lease had expired under load
                self.dead[j] = False
                self.events.append({"event": "agent_back", "agent": j, "wall": tw, "t": k * self.T})

    def run(self, truth_path: str | os.PathLike | None = None, barrier_timeout: float = 120.0, started_path: str | os.PathLike | None = None) -> dict[str, Any]:
        """Wait for the barrier, fly the scenario's duration in real time, write the ground truth.

        Parameters
        ----------
        truth_path : path, optional
            Where to write the ground truth (``.npz``) and the statistics (``.json``).
        barrier_timeout : float
            Seconds to wait for every agent's ``ready`` token.
        started_path : path, optional
            A file written with the wall-clock start time (``time.time()``) once flying.

        Returns
        -------
        dict
            Statistics: ``status``, ``reason``, ``missing_commands`` per agent,
            ``late_physics_steps``, ``max_lag_s``, ``events``, ``validator``.
        """
        from ..sim._physics import check_agent, rk4_scalar

        Xw, Fw = self.X.copy(), np.zeros(self.n, dtype=np.int64)  # compile (or load) the physics before the barrier
        rk4_scalar(Xw, self.U, 0, self.P[0, A.P_M], self.P[0, A.P_IXX], self.P[0, A.P_IYY], self.P[0, A.P_IZZ], self.P[0, A.P_G], self.dt, 1)
        check_agent(Xw, 0, self.tilt_cos, Fw)
        ns = f"flatform/{self.team}"
        sess = open_session(self.listen, self.connect)
        keep: list[Any] = []
        try:
            live = sess.liveliness()
            keep.append(live.declare_token(f"{ns}/alive/world"))
            keep.append(sess.declare_subscriber(f"{ns}/cmd/*", self._on_cmd))
            keep.append(live.declare_subscriber(f"{ns}/ready/*", self._on_ready, history=True))
            keep.append(live.declare_subscriber(f"{ns}/alive/*", self._on_alive, history=True))
            pubs = [sess.declare_publisher(f"{ns}/meas/{i}") for i in range(self.n)]
            keep += pubs
            if not self.ready_ev.wait(barrier_timeout):
                raise FlatformError(f"launch: only {len(self.ready)} of {self.n} agents heard all their neighbours within {barrier_timeout:g} s")
            while self.alive_q:  # the history of the tokens: every agent is alive now
                self.alive_q.popleft()
            FAIL = np.zeros(self.n, dtype=np.int64)
            meas = np.empty(12)
            t_start = time.time()
            p0 = time.perf_counter()
            if started_path is not None:
                Path(started_path).write_text(repr(t_start))
            for s in range(self.n_steps * self.nsub):
                if self.stop.is_set():
                    self.status, self.reason, self.k_end = "interrupted", f"interrupted at t = {s * self.dt:.3f} s", s // self.nsub
                    break
                if s % self.nsub == 0:
                    k = s // self.nsub
                    if k > 0:
                        self._drain(k)
                        late = (self.last_cmd < k - 1) & ~self.dead
                        self.missing += late
                    self.rec_x[k] = self.X
                    noise = self.rng.standard_normal((self.n, 12)) * self.std if self.noisy else None
                    stamp = time.time()
                    for i in range(self.n):
                        if self.dead[i]:
                            continue
                        meas[:] = self.X[i] if noise is None else self.X[i] + noise[i]
                        pubs[i].put(wire.encode(wire.MEAS, wire.WORLD_ID, i, k, stamp, meas))
                # real time: physics step s is integrated at wall time s dt
                lag = time.perf_counter() - p0 - s * self.dt
                if lag < 0:
                    time.sleep(-lag)
                else:
                    self.max_lag = max(self.max_lag, lag)
                    if lag > self.dt:
                        self.late_steps += 1
                self._drain(s // self.nsub)
                for i in range(self.n):
                    if not self.dead[i]:
                        rk4_scalar(
                            self.X, self.U, i, self.P[i, A.P_M], self.P[i, A.P_IXX], self.P[i, A.P_IYY], self.P[i, A.P_IZZ], self.P[i, A.P_G], self.dt, 1
                        )
                        check_agent(self.X, i, self.tilt_cos, FAIL)
                if FAIL.any():
                    bad = np.flatnonzero(FAIL)
                    why = "non-finite state" if FAIL[bad[0]] == 1 else f"tilt beyond {self.sc.sim.tilt_limit_deg} deg"
                    self.k_end = s // self.nsub + 1
                    self.status, self.reason = "diverged", f"{why} at t = {self.k_end * self.T:.3f} s (agents {bad.tolist()[:8]} of run(s) [0])"
                    break
            self._drain(self.n_steps)
            self.rec_x[self.k_end] = self.X
            self.wall_s = time.time() - t_start
        finally:
            for obj in reversed(keep):
                try:
                    obj.undeclare()
                except Exception:  # noqa: BLE001
                    pass
            sess.close()
        st = {
            "status": self.status,
            "reason": self.reason,
            "k_end": int(self.k_end),
            "wall_s": float(getattr(self, "wall_s", float("nan"))),
            "t_start_wall": t_start,
            "missing_commands": self.missing.tolist(),
            "late_physics_steps": int(self.late_steps),
            "max_lag_s": float(self.max_lag),
            "events": self.events,
            "validator": self.v_cmd.counts(),
        }
        if truth_path is not None:
            p = Path(truth_path)
            np.savez(p, x=self.rec_x[: self.k_end + 1], u=self.rec_u[: self.k_end + 1])
            p.with_suffix(".json").write_text(json.dumps(st))
        return st
