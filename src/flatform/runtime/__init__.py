"""The decentralized runtime: one process per agent over Zenoh, the same agent step as the simulator.

Modules, one role each: :mod:`~flatform.runtime.wire` (the versioned binary message layout
and its :class:`~flatform.runtime.wire.Validator`), :mod:`~flatform.runtime.net` (Zenoh
locked down, the team's key space, free ports), :mod:`~flatform.runtime.inbox` (agent i's
neighbour rows from what it received), :mod:`~flatform.runtime.agent_node` (``flatform
agent``), :mod:`~flatform.runtime.world` (``flatform world``: the plant in real time) and
:mod:`~flatform.runtime.launch` (``flatform launch``: the processes on loopback, the Result).
Zenoh (the ``runtime`` extra, ``eclipse-zenoh``) is imported only when a session opens.
See docs/RUNTIME.md.
"""

from .launch import launch, runtime_metrics

__all__ = ["launch", "runtime_metrics"]
