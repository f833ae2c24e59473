"""robotctl.daemon.sdnotify against real AF_UNIX datagram sockets, as systemd's would be."""

from __future__ import annotations

import doctest
import logging
import os
import socket
import time
import uuid
from collections.abc import Iterator

import pytest

from robotctl.daemon import sdnotify
from robotctl.daemon.sdnotify import Notifier


def _receiver(address: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(2.0)
    return sock


def _received(sock: socket.socket) -> list[bytes]:
    """Every datagram waiting on ``sock`` (none left afterwards)."""
    sock.setblocking(False)
    datagrams = []
    while True:
        try:
            datagrams.append(sock.recv(4096))
        except BlockingIOError:
            return datagrams


@pytest.fixture
def path_socket(tmp_path) -> Iterator[tuple[str, socket.socket]]:
    address = str(tmp_path / "notify")
    with _receiver(address) as sock:
        yield address, sock


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"robotctl-test-{os.getpid()}-{uuid.uuid4().hex}"
    with _receiver("\0" + name) as sock:
        yield "@" + name, sock


def test_helpers_send_one_datagram_each_to_a_path_socket(path_socket):
    address, sock = path_socket
    notifier = Notifier.from_environ({"NOTIFY_SOCKET": address})
    assert notifier.enabled
    assert notifier.ready()
    assert notifier.status("episode 3, step 12, drop rate 0.0%")
    assert notifier.watchdog()
    assert notifier.stopping()
    assert _received(sock) == [
        b"READY=1\n",
        b"STATUS=episode 3, step 12, drop rate 0.0%\n",
        b"WATCHDOG=1\n",
        b"STOPPING=1\n",
    ]


def test_notify_sends_the_fields_in_order_as_one_datagram_to_an_abstract_socket(
        abstract_socket):
    address, sock = abstract_socket
    notifier = Notifier.from_environ({"NOTIFY_SOCKET": address})
    assert notifier.notify(READY=1, STATUS="learning", MAINPID=os.getpid())
    assert _received(sock) == [f"READY=1\nSTATUS=learning\nMAINPID={os.getpid()}\n".encode()]


def test_a_value_cannot_break_the_line_protocol(path_socket):
    address, sock = path_socket
    assert Notifier(address).status("link lost:\nmedulla gone\r\nretrying")
    assert _received(sock) == [b"STATUS=link lost: medulla gone  retrying\n"]


def test_without_notify_socket_nothing_is_sent(path_socket):
    _, sock = path_socket
    for environ in ({}, {"NOTIFY_SOCKET": ""}, {"WATCHDOG_USEC": "1000000"}):
        notifier = Notifier.from_environ(environ)
        assert not notifier.enabled
        assert notifier.ready() is False
        assert notifier.watchdog() is False
        assert notifier.notify(STATUS="x") is False
    assert _received(sock) == []


def test_no_fields_sends_nothing(path_socket):
    address, sock = path_socket
    assert Notifier(address).notify() is False
    assert _received(sock) == []


@pytest.mark.parametrize("address", ["missing", "relative/notify", "vsock:2:1234"])
def test_a_failed_send_returns_false_and_is_logged_once(tmp_path, caplog, address):
    if address == "missing":
        address = str(tmp_path / "no-such-socket")
    notifier = Notifier(address)
    with caplog.at_level(logging.DEBUG, logger="robotctl.daemon.sdnotify"):
        assert notifier.ready() is False
        assert notifier.watchdog() is False
        assert notifier.status("still here") is False
    records = [r for r in caplog.records if r.name == "robotctl.daemon.sdnotify"]
    assert len(records) == 1
    assert records[0].levelno == logging.DEBUG


def test_the_process_environment_is_the_default(monkeypatch, path_socket):
    address, sock = path_socket
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    monkeypatch.setenv("WATCHDOG_USEC", "3000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    notifier = Notifier.from_environ()
    assert notifier.watchdog_interval_s() == 1.5
    assert notifier.ready()
    assert _received(sock) == [b"READY=1\n"]


@pytest.mark.parametrize("environ, expected", [
    ({}, None),
    ({"WATCHDOG_USEC": "10000000"}, 5.0),
    ({"WATCHDOG_USEC": "400000"}, 0.2),
    ({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": "4242"}, 5.0),
    ({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": "4243"}, None),
    ({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": ""}, 5.0),
    ({"WATCHDOG_USEC": ""}, None),
    ({"WATCHDOG_USEC": "0"}, None),
    ({"WATCHDOG_USEC": "-5"}, None),
    ({"WATCHDOG_USEC": "ten"}, None),
    ({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": "me"}, None),
    ({"WATCHDOG_PID": "4242"}, None),
])
def test_watchdog_interval_is_half_the_timeout_for_this_process(environ, expected):
    notifier = Notifier.from_environ({"NOTIFY_SOCKET": "/run/systemd/notify", **environ},
                                     pid=4242)
    assert notifier.watchdog_interval_s() == expected


def test_watchdog_pid_defaults_to_this_process():
    usec = {"WATCHDOG_USEC": "2000000"}
    assert Notifier.from_environ({**usec, "WATCHDOG_PID": str(os.getpid())}) \
        .watchdog_interval_s() == 1.0
    assert Notifier.from_environ({**usec, "WATCHDOG_PID": str(os.getpid() + 1)}) \
        .watchdog_interval_s() is None


def test_the_environment_is_read_once_and_never_written(monkeypatch, path_socket):
    address, sock = path_socket
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    before = dict(os.environ)
    notifier = Notifier.from_environ()
    monkeypatch.delenv("NOTIFY_SOCKET")
    assert notifier.ready()  # the address was taken at construction
    assert dict(os.environ) == {k: v for k, v in before.items() if k != "NOTIFY_SOCKET"}
    assert _received(sock) == [b"READY=1\n"]


def test_repr_shows_the_state():
    assert repr(Notifier(None)) == "Notifier(address=None, watchdog_usec=None, enabled=False)"
    assert "enabled=True" in repr(Notifier("@x", watchdog_usec=5))


def test_a_receiver_that_never_reads_cannot_stall_the_sender(path_socket):
    address, _ = path_socket  # nobody reads: the queue fills, then sends must time out
    notifier = Notifier(address, send_timeout_s=0.05)
    for _ in range(10_000):
        if not notifier.watchdog():
            break
    else:
        pytest.fail("the receiver's queue never filled")
    start = time.monotonic()
    assert notifier.watchdog() is False
    assert time.monotonic() - start < 1.0


def test_module_doctests():
    result = doctest.testmod(sdnotify)
    assert result.attempted > 0
    assert result.failed == 0
