"""Agent i's inbox from the latest messages it received (the :mod:`flatform.agent` ``NB_*`` layout).

The same rows the simulator's kernel gathers (``flatform.sim._driver``), built from what
arrived over the wire: per graph neighbour j (CSR order) its message (``MSG_LEN`` floats),
the offset d_j0 agent i knows from the formation, and the age of the message in control
periods (``NB_AGE``; negative: no usable message, never received or neighbour dead), which
the agent step leaves out of eq. (30), renormalized over the rest; a late message is
treated by the agent's stale policy (``faults.stale_policy``, ``P_STALE``).
"""

from __future__ import annotations

import numpy as np

from .. import agent as A

__all__ = ["build_inbox"]


def build_inbox(
    k: int,
    latest_seq: np.ndarray,
    latest_msg: np.ndarray,
    offsets: np.ndarray,
    alive: np.ndarray,
    est_src: np.ndarray,
    max_age: int,
    inbox: np.ndarray,
    nb_est: np.ndarray,
    nb_age: np.ndarray,
) -> int:
    """Fill agent i's neighbour rows for control period k.

    Parameters
    ----------
    k : int
        This control period.
    latest_seq : ndarray of int64, shape (n_nb,)
        Sequence number (period) of the newest accepted message of each neighbour, -1 if none.
    latest_msg : ndarray, shape (n_nb, MSG_LEN + n_est)
        That message's floats: the measurement part of its period, then the estimate c_j of
        the period before (distributed-reference mode).
    offsets : ndarray, shape (n_nb, 3)
        d_j0 of each neighbour, m.
    alive : ndarray of bool, shape (n_nb,)
        False once the neighbour's liveliness token is gone.
    est_src : ndarray of int64, shape (n_nb,)
        1 where the neighbour is a source of the estimator (``message_sources``).
    max_age : int
        Oldest estimate age the chain model predicts over (``phi_pows`` has max_age + 1).
    inbox : ndarray, shape (n_nb, NB_LEN)
        Output rows.
    nb_est : ndarray, shape (n_nb, n_axes, n_o)
        Output: the estimate parts (distributed-reference mode; size 0 otherwise).
    nb_age : ndarray of int64, shape (n_nb,)
        Output: age of each estimate row, periods; -1 not usable.

    Returns
    -------
    int
        Rows to pass to the step: n_nb (the step takes ``inbox[:rows]``, ``nb_est[:rows]``,
        ``nb_age[:rows]``).
    """
    n_est = nb_est.shape[1] * nb_est.shape[2] if nb_est.ndim == 3 else 0
    r = 0
    for j in range(latest_seq.shape[0]):
        seq = int(latest_seq[j])
        usable = alive[j] and seq >= 0
        inbox[r, A.NB_MSG : A.NB_MSG + A.MSG_LEN] = latest_msg[j, : A.MSG_LEN] if seq >= 0 else 0.0
        inbox[r, A.NB_OFF : A.NB_OFF + 3] = offsets[j]
        inbox[r, A.NB_AGE] = float(k - seq) if usable else -1.0
        if n_est:
            age = k - (seq - 1)  # the estimate in message seq is c_j(seq - 1)
            if usable and est_src[j] and seq >= 1 and age <= max_age:
                nb_est[r] = latest_msg[j, A.MSG_LEN : A.MSG_LEN + n_est].reshape(nb_est.shape[1:])
                nb_age[r] = age
            else:
                nb_age[r] = -1
        elif nb_age.shape[0] > r:
            nb_age[r] = -1
        r += 1
    return r
