"""One contract, every transport: virtual, zenoh (two sessions; two processes), CAN (virtual; udp_multicast
across processes), MCAP replay. Blocks sent arrive byte-identical and in order per key, a missing block is
seen as a sequence gap, unsubscribed keys stay out, and shutdown is idempotent. Loopback only.
"""
from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from monitor import wire
from monitor.keys import key_matches
from monitor.transports import SequenceChecker, TransportOperationError, make_transport
from transport_helpers import KEY_X, KEY_Y, free_port, free_udp_port, payload

HERE = Path(__file__).resolve().parent
N_BLOCKS = 40
CAN_IDS = {KEY_X: 0x100, KEY_Y: 0x101}
_counter = iter(range(10**6))


@contextlib.contextmanager
def virtual_link(tmp_path):
    name = f"contract-{next(_counter)}"
    with make_transport("virtual", channel=name) as tx, make_transport("virtual", channel=name) as rx:
        yield tx.send, rx, tx


@contextlib.contextmanager
def zenoh_link(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with make_transport("zenoh", mode="peer", listen=[ep]) as rx, \
            make_transport("zenoh", mode="peer", connect=[ep]) as tx:
        yield tx.send, rx, tx


@contextlib.contextmanager
def can_virtual_link(tmp_path):
    ch = f"contract-can-{next(_counter)}"
    with make_transport("can", interface="virtual", channel=ch, ids=CAN_IDS) as rx, \
            make_transport("can", interface="virtual", channel=ch, ids=CAN_IDS) as tx:
        yield tx.send, rx, tx


@contextlib.contextmanager
def mcap_link(tmp_path):
    """'Sending' records into an MCAP file; the receiver is the replay transport opened on it afterwards."""
    from monitor.io.recording import Recorder

    rec = Recorder(tmp_path / "rec", metadata={"test": "contract"})
    sent = []

    def send(key, data):
        rec.write_raw(key, data)
        sent.append(key)

    class LazyReplay:
        """Opens the replay at the first receive, once everything has been 'sent'."""
        t = None

        def _get(self):
            if self.t is None:
                rec.close()
                self.t = make_transport("mcap", path=str(tmp_path / "rec"))
                for e in self.subs:
                    self.t.subscribe(e)
            return self.t

        subs: list[str] = []

        def subscribe(self, e):
            self.subs.append(e)

        def recv(self, timeout=None):
            return self._get().recv(timeout)

        def shutdown(self):
            self._get().shutdown()

        @property
        def stats(self):
            return self._get().stats

    replay = LazyReplay()
    replay.subs = []
    try:
        yield send, replay, None
    finally:
        rec.close()
        if replay.t is not None:
            replay.t.shutdown()


LINKS = {"virtual": virtual_link, "zenoh": zenoh_link, "can-virtual": can_virtual_link, "mcap-replay": mcap_link}


def receive(rx, n: int, timeout: float = 30.0):
    """Up to ``n`` messages, each waited for at most ``timeout`` s (a deadline: it returns once n came)."""
    out = []
    while len(out) < n:
        m = rx.recv(timeout)
        if m is None:
            break
        out.append(m)
    return out


@pytest.fixture(params=list(LINKS))
def link(request, tmp_path):
    with LINKS[request.param](tmp_path) as trio:
        yield trio


def _ready(tx, key):
    if tx is not None:
        assert tx.wait_ready(key, timeout=30.0)


def test_blocks_arrive_identical_and_in_order(link):
    send, rx, tx = link
    rx.subscribe("plant/site1/pump3/**")
    _ready(tx, KEY_X)
    expected = {KEY_X: [], KEY_Y: []}
    for seq in range(N_BLOCKS):
        for axis, key in enumerate((KEY_X, KEY_Y)):
            p = payload(seq, axis)
            send(key, p)
            expected[key].append(p)
    got = receive(rx, 2 * N_BLOCKS)
    by_key = {KEY_X: [], KEY_Y: []}
    for m in got:
        by_key[m.key].append(m.payload)
    assert by_key[KEY_X] == expected[KEY_X]  # identical bytes, same order
    assert by_key[KEY_Y] == expected[KEY_Y]
    assert rx.recv(0.05) is None  # nothing extra (no duplicates)


def test_sequence_gap_detected(link):
    send, rx, tx = link
    rx.subscribe(KEY_X)
    _ready(tx, KEY_X)
    for seq in range(10):
        if seq != 6:  # block 6 "lost"
            send(KEY_X, payload(seq))
    checker = SequenceChecker()
    got = receive(rx, 9)
    assert len(got) == 9
    gaps = [checker.check(m.key, wire.decode_header(m.payload).seq) for m in got]
    assert gaps == [0] * 6 + [1, 0, 0]
    assert checker.total_gaps == 1


def test_unsubscribed_keys_do_not_arrive(link):
    send, rx, tx = link
    rx.subscribe(KEY_Y)
    _ready(tx, KEY_Y)
    send(KEY_X, payload(0, 0))
    send(KEY_Y, payload(0, 1))
    got = receive(rx, 1)  # Y, sent after X
    got += receive(rx, 1, timeout=0.5)  # and nothing more: a bounded wait for what must not come
    assert [m.key for m in got] == [KEY_Y]


def test_shutdown_is_idempotent_and_final(tmp_path):
    for name, factory in LINKS.items():
        if name == "mcap-replay":
            continue
        with factory(tmp_path) as (send, rx, tx):
            rx.shutdown()
            rx.shutdown()
            with pytest.raises(TransportOperationError):
                rx.recv(0)
            with pytest.raises(TransportOperationError):
                rx.subscribe("plant/**")


def _receiver_then_process(rx, kind: str, options: dict, skip: int | None):
    rx.subscribe("plant/site1/**")
    args = [sys.executable, str(HERE / "transport_helpers.py"), "send", kind, json.dumps(options), str(N_BLOCKS)]
    if skip is not None:
        args.append(str(skip))
    proc = subprocess.Popen(args, stdin=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:  # deadlines for a sender that starts a Python process (and numpy, zenoh) on a loaded machine
        got = receive(rx, 2 * N_BLOCKS - (2 if skip is not None else 0), timeout=60.0)
    finally:
        _, err = proc.communicate(timeout=60)  # closes its stdin: the sender may close its session
    assert proc.returncode == 0, err
    return got


def _check_across(got, skip):
    seqs = [s for s in range(N_BLOCKS) if s != skip]
    assert [m.payload for m in got if m.key == KEY_X] == [payload(s, 0) for s in seqs]
    assert [m.payload for m in got if m.key == KEY_Y] == [payload(s, 1) for s in seqs]
    checker = SequenceChecker()
    for m in got:
        checker.check(m.key, wire.decode_header(m.payload).seq)
    assert checker.gaps == ({KEY_X: 1, KEY_Y: 1} if skip is not None else {})


def test_zenoh_across_two_processes():
    ep = f"tcp/127.0.0.1:{free_port()}"
    with make_transport("zenoh", mode="peer", listen=[ep]) as rx:
        got = _receiver_then_process(rx, "zenoh", {"mode": "client", "connect": [ep]}, skip=13)
    _check_across(got, skip=13)


def test_zenoh_through_a_router_process():
    """A routed setup: router (the zenoh wheel in router mode), a client publisher, a client subscriber."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    with make_transport("zenoh", mode="router", listen=[ep]), \
            make_transport("zenoh", mode="client", connect=[ep]) as rx:
        got = _receiver_then_process(rx, "zenoh", {"mode": "client", "connect": [ep]}, skip=None)
    _check_across(got, skip=None)


def test_can_udp_multicast_across_processes():
    # paced at 5000 frames/s (the 2880 frames take ~0.6 s): the receiving test process shares 2 busy cores
    opts = {"interface": "udp_multicast", "port": free_udp_port(), "multicast_interface": "127.0.0.1",
            "ids": CAN_IDS, "pace_frames_per_s": 5000}
    try:
        rx = make_transport("can", opts)
    except Exception as exc:  # no multicast on this host's loopback
        pytest.skip(f"udp_multicast unavailable: {exc}")
    with rx:
        got = _receiver_then_process(rx, "can", opts, skip=7)
        assert rx.can_stats.frame_gaps == 0  # paced: no frame lost on loopback
    _check_across(got, skip=7)


def test_socketcan_when_available():
    from monitor.transports import TransportInitError

    try:
        t = make_transport("can", interface="socketcan", channel="vcan0", ids=CAN_IDS)
    except TransportInitError as exc:
        pytest.skip(f"no SocketCAN here (FIELD_NOTES: kernel without CAN): {exc}")
    with t, make_transport("can", interface="socketcan", channel="vcan0", ids=CAN_IDS) as rx:
        rx.subscribe("plant/**")
        t.send(KEY_X, payload(0))
        m = rx.recv(2.0)
        assert m is not None and m.payload == payload(0)


def test_key_matching_semantics():
    assert key_matches("plant/**/alert", "plant/s/m/b/alert")
    assert key_matches("plant/*/m/b/accel/*", "plant/s/m/b/accel/x")
    assert not key_matches("plant/*/accel/*", "plant/s/m/b/accel/x")
    assert key_matches("plant/**", "plant")  # ** matches zero chunks, as in zenoh


def test_an_ended_replay_returns_at_once(tmp_path):
    """A replay that has delivered its last message is `finished`, and `recv` returns None at once however
    long the timeout, None included (it used to poll until the timeout: up to 0.1 s of CPU at the end of
    every replay, and for ever without one)."""
    import threading

    from monitor.io.recording import Recorder

    with Recorder(tmp_path / "rec", metadata={"test": "ended"}) as rec:
        rec.write_raw(KEY_X, payload(0))
    with make_transport("mcap", path=str(tmp_path / "rec")) as t:
        t.subscribe("plant/**")
        assert not t.finished and t.recv(5.0) is not None
        got = []
        waiting = threading.Thread(target=lambda: got.extend([t.recv(3600.0), t.recv(None), t.recv(3600.0)]),
                                   daemon=True)
        waiting.start()
        waiting.join(60)  # an hour's timeout, and none: only a replay that knows it has ended returns by now
        assert not waiting.is_alive() and got == [None, None, None] and t.finished
