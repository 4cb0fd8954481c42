"""The simulator: fixed-step RK4 physics, controllers at their own period, zero-order hold.

Two backends run the same equations:

``numba``  the compiled hot loop of :mod:`flatform.sim._driver` (default; batched over
           agents and runs; ``parallel`` uses both cores for large teams);
``numpy``  a plain-numpy reference built from the public modules (vehicle, formation,
           observer, control). Slow, but independent of the compiled code, and the place
           where a user-written :class:`~flatform.control.base.Controller` runs.
"""

from __future__ import annotations

import math
import os
import time as _time
from typing import Sequence

import numpy as np

from .. import _jit, _memory
from .. import agent as A
from .._progress import Progress
from ..control.base import Controller
from ..errors import ParameterError
from ..results import ExitStatus, Result
from ..scenario import BuiltScenario, Scenario
from . import _driver
from ._layout import LANE_QUANTUM, STATUS_DIVERGED_NONFINITE, STATUS_RUNNING
from .numpy_backend import run_numpy, true_position_derivatives
from .setup import noise_std, team_arrays

__all__ = ["Simulator", "simulate", "simulate_batch", "true_position_derivatives"]


#: teams at least this large use the parallel kernel when sim.parallel = "auto"
PARALLEL_MIN_AGENTS = 256
#: agent physics steps per compiled call (about 0.1-0.2 s of work: progress and Ctrl-C granularity)
CHUNK_AGENT_STEPS = 3_000_000
#: bytes of sensor noise drawn per compiled call
NOISE_CHUNK_BYTES = _memory.NOISE_CHUNK_BYTES
#: bytes of records held in memory between writes when streaming (``Simulator(..., stream_to=...)``)
STREAM_CHUNK_BYTES = 64 << 20
#: refuse a run whose estimated memory (flatform._memory.run_bytes, within 20 % of the measured
#: peak) exceeds this fraction of what the process may still use (MemAvailable, cgroup limit)
RECORD_MEMORY_FRACTION = _memory.MEMORY_FRACTION
#: record sets up to this size are allocated without checking the available memory
RECORD_MEMORY_CHECK_BYTES = 256 * 2**20


class Simulator:
    """Runs one scenario (or a batch of them as one disjoint team).

    Parameters
    ----------
    scenarios : Scenario, BuiltScenario or a sequence of them
        The scenario(s) to run. A :class:`~flatform.scenario.BuiltScenario` (the plan, from
        ``scenario.build()``) is used as it is; a ``Scenario`` is built once here. A batch
        must share n_agents, timing and recording (they become the ``run`` axis).
    backend : {"numba", "numpy"}, optional
        Overrides ``sim.backend``.
    controller : Controller, optional
        A user controller (numpy backend only) replacing the scenario's law.
    progress : bool or None
        Show a progress bar on a terminal (None: only when stderr is a TTY).
    stream_to : str or os.PathLike, optional
        Write the records to this NetCDF file in chunks of about ``STREAM_CHUNK_BYTES``
        while the run goes (numba backend), so memory no longer grows with the run's
        length; the returned Result then reads the file lazily.
    """

    def __init__(
        self,
        scenarios: Scenario | BuiltScenario | Sequence[Scenario | BuiltScenario],
        backend: str | None = None,
        controller: Controller | None = None,
        progress: bool | None = False,
        stream_to: str | os.PathLike | None = None,
    ) -> None:
        single = isinstance(scenarios, (Scenario, BuiltScenario))
        #: a sequence of scenarios makes a batch: its Result keeps the ``run`` dimension (even of length 1)
        self.batch = not single
        items = [scenarios] if single else list(scenarios)
        if not items:
            raise ParameterError("simulate_batch needs at least one scenario")
        for k, s in enumerate(items):
            if not isinstance(s, (Scenario, BuiltScenario)):
                raise ParameterError(f"scenarios[{k}] is a {type(s).__name__}; pass a Scenario or a BuiltScenario (scenario.build())")
        self.built: list[BuiltScenario] = [s if isinstance(s, BuiltScenario) else s.build() for s in items]
        scs = [b.scenario for b in self.built]
        s0 = scs[0]
        for k, s in enumerate(scs[1:], 1):
            if (
                s.team.n_agents != s0.team.n_agents
                or s.sim.control_period != s0.sim.control_period
                or s.sim.dt_physics != s0.sim.dt_physics
                or s.sim.duration != s0.sim.duration
                or s.sim.record_every != s0.sim.record_every
            ):
                raise ParameterError(
                    f"scenarios[{k}] differs from scenarios[0] in team size or sim timing; a batch "
                    "shares n_agents, duration, dt_physics, control_period and record_every"
                )
        self.scenarios = scs
        self.backend = backend or s0.sim.backend
        if self.backend not in ("numba", "numpy"):
            raise ParameterError(f"backend = {self.backend!r} is unknown; use 'numba' or 'numpy'")
        if controller is not None and self.backend != "numpy":
            raise ParameterError("a user controller runs on the numpy backend; pass backend='numpy'")
        if self.backend == "numpy" and len(scs) > 1:
            raise ParameterError("the numpy backend runs one scenario at a time; use backend='numba' for batches")
        if stream_to is not None and self.backend != "numba":
            raise ParameterError("stream_to writes the records of the numba backend; pass backend='numba' or drop stream_to")
        self.user_controller = controller
        self.progress = progress
        self.stream_to = None if stream_to is None else os.fspath(stream_to)
        sim = s0.sim
        self.n_sub = sim.n_sub
        self.dt = sim.control_period / self.n_sub
        self.dt_ctrl = sim.control_period
        self.n_steps = sim.n_steps
        self.n_agents = s0.team.n_agents
        self.n_runs = len(scs)

    def run(self) -> Result:
        """Run the simulation.

        Returns
        -------
        Result
            States, inputs, guidance, feedforward and estimates on (run, time, agent, ...),
            with the exit status (completed, diverged or interrupted) and its reason.
        """
        if self.backend == "numba":
            return self._run_numba()
        return self._run_numpy()

    # ---------------------------------------------------------------------------------
    def _check_memory(self, N: int) -> None:
        """Refuse a run that would not fit in the memory this process may use (cgroup included)."""
        s0 = self.scenarios[0].sim
        n_rec = (self.n_steps - 1) // s0.record_every + 2
        if self.stream_to is not None:
            n_rec = min(n_rec, max(1, STREAM_CHUNK_BYTES // (N * 8 * _memory.RECORD_FLOATS)))
        noisy = any(bool(np.any(noise_std(b.scenario) > 0)) for b in self.built)
        need = _memory.run_bytes(N, n_rec, s0.record_estimates, self.n_steps, self.n_runs, noise_chunk_bytes=NOISE_CHUNK_BYTES if noisy else 0)
        if need <= RECORD_MEMORY_CHECK_BYTES:
            return  # small runs are not worth reading /proc for
        why = _memory.refusal(need, N, n_rec, self.n_steps, s0.record_every, RECORD_MEMORY_FRACTION)
        if why is not None:
            raise ParameterError(f"{why}, or stream to disk with Simulator(..., stream_to='run.nc')")

    def _run_numba(self):
        """Compiled backend: set up the kernel's arrays, call it in chunks, assemble the Result.

        Memory: records are kept every ``sim.record_every`` control periods only (the
        record arrays hold ``n_steps // record_every + 2`` samples; ``sim.record_estimates
        = false`` drops the feedforward and estimate arrays). Without streaming, a run
        whose records would take more than ``RECORD_MEMORY_FRACTION`` of the available
        memory is refused up front with the fixes named.

        Streaming: with ``Simulator(sc, stream_to="run.nc")`` the records go to that
        NetCDF file in chunks of about ``STREAM_CHUNK_BYTES`` (see
        :mod:`flatform.results.stream`) and the returned Result reads the file lazily, so the
        memory used no longer grows with the run's length.

        Divergence: a single run stops at the control step where an agent fails (its
        records end with the diverged state). In a batch, the failing run is frozen from
        that step on (``FROZEN``: its agents are no longer controlled or integrated and
        their later records, final sample included, are NaN) and the other runs go on, with
        the same bits as alone: the kernel returns at the failure and is called again on the
        rest of the chunk and its noise. The Result holds each run's status, reason and
        ``t_end`` (see :mod:`flatform.results`).
        """
        from ..results import make_result

        n, R = self.n_agents, self.n_runs
        N = n * R
        self._check_memory(N)  # before anything large is allocated (the reference samples first)
        team = team_arrays(self.built, self.n_steps, self.dt_ctrl)
        P, AD, BD, X, indptr_a, indices_a, REF = team.P, team.AD, team.BD, team.X0.copy(), team.indptr, team.indices, team.REF
        U = np.zeros((N, 4))
        U[:, 0] = P[:, A.P_M] * P[:, A.P_G]
        Z = np.zeros((N, 3, 5))
        # the distributed reference estimator's memories and the ring buffer of its messages
        XI = np.zeros((N,) + tuple(team.est_shape))
        RING = np.zeros((team.max_delay + 1, N) + tuple(team.est_shape))
        need_der = np.any(P[:, A.P_FF] == A.FF_IDEAL)
        DER = np.zeros((N if need_der else 0, 5, 3))
        s0 = self.scenarios[0].sim
        rec_every = s0.record_every
        rec_est = s0.record_estimates
        n_rec_total = (self.n_steps - 1) // rec_every + 1 + 1  # + final state
        rec_bytes = N * 8 * (12 + 4 + 3 + (12 + 15 if rec_est else 0))  # one record
        stream_to = self.stream_to
        if stream_to is None:
            cap = n_rec_total
        else:
            from ..results import RecordStream

            cap = max(1, min(n_rec_total, STREAM_CHUNK_BYTES // rec_bytes))  # records held in memory
            stream = RecordStream(stream_to, self)
        REC_X = np.empty((cap, N, 12))
        REC_U = np.empty((cap, N, 4))
        REC_GP = np.empty((cap, N, 3))
        REC_FF = np.empty((cap if rec_est else 1, N, 4, 3))
        REC_Z = np.empty((cap if rec_est else 1, N, 3, 5))
        FAIL = np.zeros(N, dtype=np.int64)
        std = np.stack([noise_std(b.scenario) for b in self.built])  # (R, 12)
        noisy = bool(np.any(std > 0))
        rngs = [np.random.default_rng([b.scenario.sim.seed, 2]) for b in self.built] if noisy else []
        tilt_cos = math.cos(math.radians(s0.tilt_limit_deg))
        par = s0.parallel == "on" or (s0.parallel == "auto" and N >= PARALLEL_MIN_AGENTS)
        kernel = _driver.kernel_for(P, par)
        chunk = max(1, min(self.n_steps, CHUNK_AGENT_STEPS // max(N * self.n_sub, 1)))
        if noisy:
            chunk = max(1, min(chunk, NOISE_CHUNK_BYTES // (N * 12 * 8)))
        if stream_to is not None:
            chunk = max(1, min(chunk, cap * rec_every))  # at most cap records per call
        k = 0
        written = 0  # records in REC_* (since the last flush when streaming)
        flushed = 0  # records already in the stream
        gp_last = ff_last = z_last = None  # last flushed record (streaming)
        status = ExitStatus.COMPLETED
        reason = ""
        # per run of a batch: a diverged run freezes (FROZEN) while the others go on
        FROZEN = np.zeros(N, dtype=np.int64)
        run_status = [ExitStatus.COMPLETED] * R
        run_reason = [""] * R
        run_t_end = [self.n_steps * self.dt_ctrl] * R
        bar = Progress(self.n_steps, self.progress)
        t_wall = _time.perf_counter()

        def flush() -> None:
            nonlocal written, flushed, gp_last, ff_last, z_last
            if written:
                times = np.arange(flushed, flushed + written) * rec_every * self.dt_ctrl
                stream.append(
                    times, REC_X[:written], REC_U[:written], REC_GP[:written], REC_FF[:written] if rec_est else None, REC_Z[:written] if rec_est else None
                )
                gp_last = REC_GP[written - 1].copy()
                if rec_est:
                    ff_last, z_last = REC_FF[written - 1].copy(), REC_Z[written - 1].copy()
                flushed += written
                written = 0

        def why(code: int) -> str:
            return "non-finite state" if code == STATUS_DIVERGED_NONFINITE else f"tilt beyond {s0.tilt_limit_deg} deg"

        try:
            stop = False
            while k < self.n_steps and not stop:
                m = min(chunk, self.n_steps - k)
                if noisy:
                    NOISE = np.concatenate([rngs[r].standard_normal((m, n, 12)) * std[r] for r in range(R)], axis=1)
                else:
                    NOISE = np.zeros((0, N, 12))
                off = 0  # steps of this chunk done (a failure returns early; the rest of its noise is kept)
                while off < m:
                    code, done, nrec = _jit.call_healing(
                        kernel,
                        k,
                        m - off,
                        self.n_sub,
                        self.dt,
                        self.dt_ctrl,
                        X,
                        U,
                        Z,
                        DER,
                        P,
                        indptr_a,
                        indices_a,
                        AD,
                        BD,
                        REF,
                        XI,
                        RING,
                        team.SRC,
                        team.PHI,
                        NOISE[off:] if noisy else NOISE,
                        rec_every,
                        0,
                        REC_X[written:],
                        REC_U[written:],
                        REC_GP[written:],
                        REC_FF[written:] if rec_est else REC_FF,
                        REC_Z[written:] if rec_est else REC_Z,
                        rec_est,
                        tilt_cos,
                        FAIL,
                        n < LANE_QUANTUM,
                        FROZEN,
                    )
                    written += nrec
                    k += done
                    off += done
                    if stream_to is not None:
                        flush()
                    bar.update(k)
                    if code == STATUS_RUNNING:
                        continue
                    bad = np.flatnonzero(FAIL * (1 - FROZEN))
                    if R == 1:
                        status = ExitStatus.DIVERGED
                        reason = f"{why(code)} at t = {k * self.dt_ctrl:.3f} s (agents {[(int(b) % n) for b in bad[:8]]} of run(s) {sorted(set(int(b) // n for b in bad))})"
                        run_status[0], run_reason[0], run_t_end[0] = status, reason, k * self.dt_ctrl
                        stop = True
                        break
                    for r in sorted(set(int(b) // n for b in bad)):
                        mine = bad[bad // n == r]
                        run_status[r] = ExitStatus.DIVERGED
                        run_reason[r] = f"{why(int(FAIL[mine[-1]]))} at t = {k * self.dt_ctrl:.3f} s (agents {[(int(b) % n) for b in mine[:8]]})"
                        run_t_end[r] = k * self.dt_ctrl
                        FROZEN[r * n : (r + 1) * n] = 1
                    if FROZEN.all():
                        stop = True
                        break
        except KeyboardInterrupt:
            status = ExitStatus.INTERRUPTED
            reason = f"interrupted at t = {k * self.dt_ctrl:.3f} s"
            for r in range(R):
                if run_status[r] == ExitStatus.COMPLETED:
                    run_status[r], run_reason[r], run_t_end[r] = status, reason, k * self.dt_ctrl
        except BaseException:
            if stream_to is not None:
                stream.abort()
            raise
        finally:
            bar.close()
        if R > 1 and status != ExitStatus.INTERRUPTED:
            div = [r for r in range(R) if run_status[r] == ExitStatus.DIVERGED]
            if div:
                status = ExitStatus.DIVERGED
                reason = "; ".join(f"run {r}: {run_reason[r]}" for r in div)
        runs = (run_status, run_reason, run_t_end) if R > 1 else None
        if R > 1 and FROZEN.any():  # the final state sample of a frozen run is NaN too
            X = X.copy()
            U = U.copy()
            X[FROZEN != 0] = np.nan
            U[FROZEN != 0] = np.nan
        t_end = k * self.dt_ctrl
        if stream_to is not None:
            # the final state sample (its input row is the last applied input)
            if flushed == 0 or (flushed - 1) * rec_every * self.dt_ctrl != t_end:
                # it has no control update: guidance, feedforward and estimate are held from the last record
                gpl = gp_last.copy() if gp_last is not None else np.full((N, 3), np.nan)
                gpl[FROZEN != 0] = np.nan
                ffl = zl = None
                if rec_est:
                    ffl = ff_last.copy() if ff_last is not None else np.full((N, 4, 3), np.nan)
                    zl = z_last.copy() if z_last is not None else np.full((N, 3, 5), np.nan)
                    ffl[FROZEN != 0] = np.nan
                    zl[FROZEN != 0] = np.nan
                stream.append(np.array([t_end]), X[None], U[None], gpl[None], ffl[None] if rec_est else None, zl[None] if rec_est else None)
            wall = _time.perf_counter() - t_wall
            return stream.finish(status, reason, wall, runs)
        wall = _time.perf_counter() - t_wall
        # final state sample (its input row is the last applied input)
        REC_X[written] = X
        REC_U[written] = U
        # it has no control update: guidance, feedforward and estimate are held from the last record
        # (a frozen run of a batch stays NaN)
        REC_GP[written] = REC_GP[written - 1] if written else np.nan
        if rec_est:
            REC_FF[written] = REC_FF[written - 1] if written else np.nan
            REC_Z[written] = REC_Z[written - 1] if written else np.nan
        if R > 1 and FROZEN.any():
            REC_GP[written][FROZEN != 0] = np.nan
            if rec_est:
                REC_FF[written][FROZEN != 0] = np.nan
                REC_Z[written][FROZEN != 0] = np.nan
        written += 1
        times = np.concatenate([np.arange(written - 1) * rec_every * self.dt_ctrl, [t_end]])
        if written >= 2 and times[-1] == times[-2]:
            times = times[:-1]
            written -= 1
        ff = REC_FF[:written] if rec_est else None
        z = REC_Z[:written] if rec_est else None
        return make_result(
            self,
            times,
            REC_X[:written],
            REC_U[:written],
            REC_GP[:written],
            ff,
            z,
            status,
            reason,
            wall,
            runs,
        )

    # ---------------------------------------------------------------------------------
    def _run_numpy(self) -> Result:
        """Reference backend: see :func:`flatform.sim.numpy_backend.run_numpy`."""
        return run_numpy(self)


def simulate(
    scenario: Scenario | BuiltScenario,
    backend: str | None = None,
    controller: Controller | None = None,
    progress: bool | None = False,
    stream_to: str | os.PathLike | None = None,
) -> Result:
    """Run one scenario.

    Parameters
    ----------
    scenario : Scenario or BuiltScenario
        The scenario, or its plan (``scenario.build()``), built once.
    backend : {"numba", "numpy"}, optional
        Overrides ``sim.backend``.
    controller : Controller, optional
        A user controller (numpy backend only).
    progress : bool or None
        Progress bar on a terminal (None: only when stderr is a TTY).
    stream_to : str or os.PathLike, optional
        Stream the records to this NetCDF file (see :class:`Simulator`).

    Returns
    -------
    Result
        The run's records and exit status.
    """
    return Simulator(scenario, backend=backend, controller=controller, progress=progress, stream_to=stream_to).run()


def simulate_batch(scenarios: Sequence[Scenario | BuiltScenario], progress: bool | None = False) -> Result:
    """Run independent scenarios as one compiled batch (a ``run`` dimension in the result).

    A run that diverges is frozen (NaN records from then on) while the others complete;
    ``result.dataset["exit_status"]`` / ``["exit_reason"]`` / ``["t_end"]`` per run,
    ``result.run(k).status`` for run k, and ``result.status`` is "completed" only if all are.

    Parameters
    ----------
    scenarios : sequence of Scenario or BuiltScenario
        The runs; they share n_agents, duration, dt_physics, control_period and record_every.
    progress : bool or None
        Progress bar on a terminal (None: only when stderr is a TTY).

    Returns
    -------
    Result
        One Result with a ``run`` dimension.
    """
    return Simulator(list(scenarios), backend="numba", progress=progress).run()
