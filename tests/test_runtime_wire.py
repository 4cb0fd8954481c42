"""The runtime's wire format and inbox (no Zenoh needed): layout, every drop reason, fuzzed bytes."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatform import agent as A
from flatform.runtime import wire
from flatform.runtime.inbox import build_inbox


def _validator():
    # agent 1 of a team of 4 hearing 0 and 2; messages of 6 floats
    return wire.Validator(4, {wire.MSG: 6, wire.HELLO: 0}, {wire.MSG: {0, 2}, wire.HELLO: {0, 2}})


def test_layout_is_the_documented_one():
    data = np.arange(6.0)
    b = wire.encode(wire.MSG, 2, 2, 7, 123.5, data)
    assert len(b) == 32 + 6 * 8 == wire.HEADER.size + 48
    # header fields at their documented offsets, little endian
    assert struct.unpack_from("<H", b, 0)[0] == 0x4654
    assert b[2] == wire.VERSION and b[3] == wire.MSG
    assert struct.unpack_from("<HHQdI", b, 4) == (2, 2, 7, 123.5, 6)
    m = wire.decode(b)
    assert (m.kind, m.sender, m.about, m.seq, m.stamp) == (wire.MSG, 2, 2, 7, 123.5)
    np.testing.assert_array_equal(m.data, data)


def test_every_drop_reason_is_counted():
    v = _validator()
    good = wire.encode(wire.MSG, 0, 0, 5, 1.0, np.ones(6))
    assert v.check(good, 0) is not None
    bad = {
        "short": good[:10],
        "schema": b"\x00\x00" + good[2:],
        "version": good[:2] + bytes([9]) + good[3:],
        "kind": wire.encode(wire.CMD, 0, 0, 6, 1.0, np.ones(6)),
        "size": wire.encode(wire.MSG, 0, 0, 6, 1.0, np.ones(5)),
        "unknown_sender": wire.encode(wire.MSG, 17, 17, 6, 1.0, np.ones(6)),
        "spoofed": wire.encode(wire.MSG, 2, 2, 6, 1.0, np.ones(6)),  # arrives on agent 0's key
        "stale": good,  # replayed: seq 5 again
        "nonfinite": wire.encode(wire.MSG, 0, 0, 6, 1.0, np.array([0, 0, np.nan, 0, 0, 0.0])),
    }
    for reason, buf in bad.items():
        assert v.check(buf, 0) is None, reason
    assert v.check(wire.encode(wire.MSG, 3, 3, 1, 1.0, np.ones(6)), 3) is None  # 3 is in the team, not a neighbour
    c = v.counts()
    assert c["accepted"] == 1
    for reason in bad:
        assert c[reason] == 1, (reason, c)
    assert c["not_neighbour"] == 1
    # a size that lies about the payload
    assert v.check(good[:-8], 0) is None and v.counts()["size"] == 2
    # the next sequence number is accepted again after all that
    assert v.check(wire.encode(wire.MSG, 0, 0, 6, 1.0, np.ones(6)), 0).seq == 6


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 70000))
def test_random_bytes_never_raise(buf, key):
    v = _validator()
    assert v.check(buf, key) is None or v.counts()["accepted"] == 1
    assert sum(v.counts().values()) == 1  # accepted or dropped for one reason, never both


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 31 + 48), st.integers(0, 255))
def test_flipped_byte_of_a_valid_message_never_raises(pos, val):
    v = _validator()
    b = bytearray(wire.encode(wire.MSG, 0, 0, 3, 2.0, np.linspace(0, 1, 6)))
    b[pos] = val
    m = v.check(bytes(b), 0)
    assert m is None or (m.sender == 0 and m.data.shape == (6,) and np.all(np.isfinite(m.data)))


def test_inbox_rows_ages_and_left_out_rows():
    n_nb = 3
    seq = np.array([9, 10, -1])
    msg = np.arange(n_nb * (A.MSG_LEN + 4), dtype=float).reshape(n_nb, -1)
    offs = np.arange(9.0).reshape(3, 3)
    alive = np.array([True, True, True])
    src = np.ones(3, dtype=np.int64)
    inbox = np.zeros((n_nb, A.NB_LEN))
    est = np.zeros((n_nb, 2, 2))
    age = np.zeros(n_nb, dtype=np.int64)
    rows = build_inbox(10, seq, msg, offs, alive, src, 5, inbox, est, age)
    np.testing.assert_array_equal(inbox[0, A.NB_MSG : A.NB_MSG + A.MSG_LEN], msg[0, : A.MSG_LEN])
    np.testing.assert_array_equal(inbox[1, A.NB_OFF : A.NB_OFF + 3], offs[1])
    # the estimate in message seq is c(seq - 1): ages 2 and 1 at period 10
    assert age[0] == 2 and age[1] == 1
    np.testing.assert_array_equal(est[1].ravel(), msg[1, A.MSG_LEN :])
    # the neighbour never heard from has a negative age: left out of (30)
    assert rows == 3 and inbox[0, A.NB_AGE] == 1.0 and inbox[2, A.NB_AGE] < 0
    alive[0] = False  # neighbour 0 died: left out (or negative age)
    rows = build_inbox(10, seq, msg, offs, alive, src, 5, inbox, est, age)
    assert rows == 3 and inbox[0, A.NB_AGE] < 0 and age[0] == -1
    np.testing.assert_array_equal(inbox[1, : A.MSG_LEN], msg[1, : A.MSG_LEN])
    assert age[1] == 1


def test_too_old_estimate_is_not_used():
    seq = np.array([2])
    msg = np.ones((1, A.MSG_LEN + 2))
    age = np.zeros(1, dtype=np.int64)
    build_inbox(20, seq, msg, np.zeros((1, 3)), np.array([True]), np.ones(1, dtype=np.int64), 5, np.zeros((1, A.NB_LEN)), np.zeros((1, 1, 2)), age)
    assert age[0] == -1  # 19 periods old, beyond the 5 the chain model predicts over


@pytest.mark.parametrize("drop", [-0.1, 1.5])
def test_agent_node_refuses_bad_fault_options(drop):
    from flatform.errors import ScenarioError
    from flatform.runtime.agent_node import AgentNode
    from flatform.scenario import get_scenario

    plan = get_scenario("hover-circle").build()
    with pytest.raises(ScenarioError, match="--drop"):
        AgentNode(plan, 1, "t", [], [], drop=drop)
    with pytest.raises(ScenarioError, match="--id"):
        AgentNode(plan, 9, "t", [], [])


def test_cli_bad_runtime_input_is_one_line_exit_2(capsys):
    from flatform.cli import main

    assert main(["agent", "hover-circle", "--id", "9"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--id: agent 9 is not in the team of 4" in err
    assert main(["agent", "hover-circle", "--id", "1", "--set", "feedforward.mode=ideal", "--start-timeout", "1"]) == 2
    assert "feedforward.mode: 'ideal'" in capsys.readouterr().err
    assert main(["launch", "hover-circle", "--out", "/nonexistent-dir/x", "--kill", "two@1"]) == 2
    assert "--kill: AGENT@T" in capsys.readouterr().err
