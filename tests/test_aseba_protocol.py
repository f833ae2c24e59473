"""drivers.aseba and drivers.aseba_program without a robot: framing, resynchronisation, reply
matching and chunking (against the instant fake node of tests/aseba_fake.py), and the
assembler's encoding checked word by word against the documented one (docs: thymio-aseba.md)."""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator

import pytest

from drivers import aseba
from drivers.aseba import (
    GET_VARIABLES,
    MAX_CHUNK,
    NODE_PRESENT,
    VARIABLES,
    AsebaLink,
    Description,
    FrameReader,
    Message,
    encode,
)
from drivers.aseba_program import (
    BEAT,
    BLOCK_LENGTH,
    TICKS,
    TOKEN,
    Assembler,
    dead_man_program,
    tick_ms,
    watchdog_ticks,
)
from drivers.thymio_direct import ThymioDirectDriver
from robotctl.errors import (
    DriverDisconnected,
    DriverNotFound,
    DriverProtocolError,
    DriverTimeout,
)
from tests.aseba_fake import ADDRESS, EVENTS, FakeNode, MiniVM, SocketTransport, frame, text
from tests.aseba_fake import VARIABLES as FAKE_VARIABLES


def variables_reply(start: int, values: list[int], source: int = 1) -> bytes:
    return frame(VARIABLES, struct.pack(f"<H{len(values)}h", start, *values), source)


# -- framing -------------------------------------------------------------------------------------
def test_encode_is_little_endian_len_source_type_then_words() -> None:
    assert encode(GET_VARIABLES, [1, 74, 17]) == bytes.fromhex("0600 0000 0ba0 0100 4a00 1100")
    assert encode(0x0000, [-1]) == bytes.fromhex("0200 0000 0000 ffff")
    with pytest.raises(ValueError, match="at most 258 words"):
        encode(GET_VARIABLES, [0] * 259)


def test_reader_takes_frames_split_anywhere() -> None:
    data = variables_reply(74, [1, -2, 3]) + frame(NODE_PRESENT, b"\x05\x00", 7)
    reader = FrameReader()
    got: list[Message] = []
    for i in range(len(data)):
        got += reader.feed(data[i : i + 1], now=0.0)
    assert [(m.source, m.type) for m in got] == [(1, VARIABLES), (7, NODE_PRESENT)]
    assert got[0].words(signed=True) == (74, 1, -2, 3)
    assert reader.dropped == 0 and reader.pending == 0


@pytest.mark.parametrize("garbage", [
    b"\xff" * 9, b"\x01\x02\x03garbage", bytes(range(256)), b"\x05\x00\x01\x00",
    b"\x07\x00\x01\x00\x05\x90",  # a VARIABLES head with an odd length
])
def test_reader_resynchronises_after_garbage(garbage: bytes) -> None:
    good = variables_reply(74, [10, 20])
    reader = FrameReader(accept=lambda source, type_: source == 1)
    got = reader.feed(good + garbage + good + garbage, now=0.0)
    got += reader.feed(good, now=1.0)  # what a stale partial frame held is scanned again
    got += reader.feed(b"", now=2.0)
    assert [m.words(signed=True) for m in got] == [(74, 10, 20)] * 3
    assert reader.dropped >= 1


def test_reader_gives_up_a_short_frame_and_finds_the_next() -> None:
    good = variables_reply(74, [10, 20])
    reader = FrameReader(stale_s=0.2)
    assert reader.feed(good[:-3], now=0.0) == []  # its tail is lost on the line, then silence
    assert reader.feed(b"", now=0.1) == [] and reader.pending == len(good) - 3
    assert reader.feed(b"", now=0.3) == []  # given up
    got = reader.feed(good, now=0.35)
    assert [m.words(signed=True) for m in got] == [(74, 10, 20)]
    # (a short frame followed at once by the next one takes that one's head for its tail: the
    # wire has no checksum; the driver's token check catches what is then misread)


# -- the link over the instant fake node -------------------------------------------------------
@pytest.fixture
def node() -> Iterator[FakeNode]:
    made = FakeNode()
    try:
        yield made
    finally:
        made.close()


@pytest.fixture
def link(node: FakeNode) -> Iterator[AsebaLink]:
    made = AsebaLink(SocketTransport(node.client, "fake:1"))
    try:
        yield made
    finally:
        made.close()


def test_list_nodes_and_description(link: AsebaLink) -> None:
    assert link.list_nodes(1.0) == {1: 5}
    desc = link.describe(1, 1.0)
    assert desc.name == "thymio-II" and desc.protocol == 5
    assert desc.variables["prox.horizontal"] == (42, 7)
    assert desc.variables["motor.left.target"] == (57, 1)
    assert desc.user_start == 74 == sum(size for _, size in FAKE_VARIABLES)
    assert desc.local_events == EVENTS
    assert desc.local_event_id("timer0") == 0xFFEF


def test_long_reads_and_writes_are_chunked_to_47_words(link: AsebaLink, node: FakeNode) -> None:
    link.set_variables(1, 100, list(range(120)))
    assert link.get_variables(1, 100, 120, timeout_s=2) == tuple(range(120))
    gets = [w for t, w in node.received if t == GET_VARIABLES]
    sets = [w for t, w in node.received if t == aseba.SET_VARIABLES]
    assert [w[1:] for w in gets] == [(100, 47), (147, 47), (194, 26)]
    assert [len(w) - 2 for w in sets] == [47, 47, 26]
    assert max(w[2] for w in gets) == MAX_CHUNK


def test_replies_are_matched_by_start_and_length(link: AsebaLink) -> None:
    link.set_variables(1, 57, [111, 222])
    a = link.request_variables(1, 57, 1)
    b = link.request_variables(1, 58, 1)
    c = link.request_variables(1, 57, 2)
    assert (a.result(1), b.result(1), c.result(1)) == ((111,), (222,), (111, 222))


def test_a_silent_node_times_out_and_a_closed_one_disconnects(link: AsebaLink,
                                                              node: FakeNode) -> None:
    with pytest.raises(DriverTimeout, match="fake:1: node 9: no reply"):
        link.get_variables(9, 0, 1, timeout_s=0.3)
    node._sock.close()
    with pytest.raises(DriverDisconnected, match="fake:1: link lost"):
        for _ in range(50):
            link.get_variables(1, 0, 1, timeout_s=0.3)


def test_a_fault_message_reaches_the_callback_naming_node_and_link() -> None:
    faults = []
    reader_node = FakeNode()
    link = AsebaLink(SocketTransport(reader_node.client, "fake:2"), on_fault=faults.append)
    try:
        reader_node._sock.sendall(frame(aseba.DIVISION_BY_ZERO, struct.pack("<H", 12)))
        reader_node._sock.sendall(frame(aseba.NODE_SPECIFIC_ERROR, struct.pack("<H", 3)
                                        + text("oops")))
        for _ in range(100):
            if len(faults) == 2:
                break
            link.list_nodes(0.05)
        assert [str(f) for f in faults] == [
            "fake:2: node 1: its program halted on a fault: division by zero at pc 12",
            "fake:2: node 1: its program halted on a fault: node-specific error at pc 3: oops",
        ]
    finally:
        link.close()
        reader_node.close()


def test_description_items_in_order_fill_the_slots() -> None:
    desc = Description()
    desc.add(Message(1, aseba.DESCRIPTION, text("n") + struct.pack("<7H", 5, 100, 32, 200, 2,
                                                                     1, 0)))
    assert desc.missing() == [0, 1, 2]
    desc.add(Message(1, aseba.NAMED_VARIABLE, struct.pack("<H", 3) + text("a")))
    desc.add(Message(1, aseba.LOCAL_EVENT, text("timer0") + text("")))
    desc.add(Message(1, aseba.NAMED_VARIABLE, struct.pack("<H", 2) + text("b")))
    assert desc.complete and desc.variables == {"a": (0, 3), "b": (3, 2)}
    assert desc.user_start == 5 and desc.local_event_id("timer0") == 0xFFFE


# -- the assembler -----------------------------------------------------------------------------
def test_assembler_encodes_as_documented() -> None:
    a = Assembler()

    def body(a: Assembler) -> None:
        a.push(5)       # push.s 5: 1005
        a.push(-1)      # push.s -1: 1FFF
        a.push(3000)    # beyond 12 bits: push 2000, 0BB8
        a.load(57)      # 3039
        a.store(74)     # 404A
        a.op("-")       # 8003
        a.op("%")       # 8006
        a.load(1)
        a.push(0)
        a.if_(">", lambda: a.set(2, 0))  # A00C, disp 4 (2 + push.s + store)

    a.handler(0xFFFF, body)
    assert a.words() == [3, 0xFFFF, 3,
                         0x1005, 0x1FFF, 0x2000, 3000, 0x3039, 0x404A, 0x8003, 0x8006,
                         0x3001, 0x1000, 0xA00C, 4, 0x1000, 0x4002, 0x0000]
    for bad in (lambda: a.push(40000), lambda: a.load(4096), lambda: a.if_("+", lambda: None)):
        with pytest.raises(ValueError):
            bad()


def test_event_table_points_at_each_handler() -> None:
    a = Assembler()
    a.handler(0xFFFF, lambda a: a.push(1))
    a.handler(0, lambda a: None)
    a.handler(0xFFEF, lambda a: a.load(3))
    words = a.words()
    assert words[:7] == [7, 0xFFFF, 7, 0, 9, 0xFFEF, 10]
    assert words[7:] == [0x1001, 0x0000, 0x0000, 0x3003, 0x0000]


def fake_description() -> Description:
    desc = Description()
    desc.add(Message(1, aseba.DESCRIPTION, text("thymio-II") + struct.pack(
        "<7H", 5, 1534, 32, 586, len(FAKE_VARIABLES), len(EVENTS), 0)))
    for name, size in FAKE_VARIABLES:
        desc.add(Message(1, aseba.NAMED_VARIABLE, struct.pack("<H", size) + text(name)))
    for name in EVENTS:
        desc.add(Message(1, aseba.LOCAL_EVENT, text(name) + text("")))
    return desc


@pytest.mark.parametrize("watchdog_ms, tick, ticks", [(500, 50, 9), (100, 10, 9),
                                                      (30000, 3000, 9), (1234, 123, 9)])
def test_dead_man_program_counts_down_like_the_aesl_one(watchdog_ms: int, tick: int,
                                                         ticks: int) -> None:
    assert (tick_ms(watchdog_ms), watchdog_ticks(watchdog_ms)) == (tick, ticks)
    words, layout = dead_man_program(fake_description(), watchdog_ms, 4242, "fake")
    vm = MiniVM()
    vm.bytecode = words
    v, block = vm.variables, layout.block
    v[ADDRESS["prox.horizontal"] + 2] = 1234
    vm.run(0xFFFF)
    assert v[block + TOKEN] == 4242 and v[block + 2] == 1234  # init filled the block
    assert v[ADDRESS["timer.period"] : ADDRESS["timer.period"] + 2] == [tick, 50]
    v[ADDRESS["event.args"] : ADDRESS["event.args"] + 2] = [300, -300]
    vm.run(0)  # the wheels event
    assert (v[layout.targets], v[layout.right_target]) == (300, -300)
    assert v[block + TICKS] == ticks
    for _ in range(ticks - 1):
        vm.run(0xFFEF)  # timer0
    assert v[layout.targets] == 300
    vm.run(0xFFEF)
    assert (v[layout.targets], v[layout.right_target]) == (0, 0)
    vm.run(0xFFEF)  # stays at zero, no underflow
    assert v[block + TICKS] == 0
    for _ in range(3):
        vm.run(0xFFEE)  # timer1: the heartbeat
    assert v[block + BEAT] == 3
    assert len(words) < 200 and BLOCK_LENGTH <= MAX_CHUNK


def test_a_node_without_the_thymio_variables_is_refused() -> None:
    desc = fake_description()
    desc.items = {i: m for i, m in desc.items.items() if i != 10}  # no prox.horizontal
    with pytest.raises(DriverProtocolError, match="fake: node 'thymio-II' is not a Thymio II"):
        dead_man_program(desc, 500, 1, "fake")


# -- the driver over the fake node -------------------------------------------------------------
def test_driver_over_an_instant_node(node: FakeNode) -> None:
    drv = ThymioDirectDriver("thymio+tcp://fake", SocketTransport(node.client, "fake:3"),
                             watchdog_ms=300)
    try:
        node.vm.variables[ADDRESS["prox.horizontal"]] = 77
        node.vm.run(0xFFF8)  # the prox event copies it into the block
        s = drv.read()
        assert s.proximity[0] == 77.0
        drv.set_wheels(0.5, -1.0)
        deadline = time.monotonic() + 2
        while node.vm.variables[57:59] != [250, -500]:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        before = sum(t == 0 for t, _ in node.received)
        time.sleep(0.5)  # keep-alive: every watchdog_ms / 3
        assert sum(t == 0 for t, _ in node.received) - before >= 3
        assert node.vm.variables[57:59] == [250, -500]
    finally:
        drv.close()
    assert node.vm.variables[57:59] == [0, 0]


def test_a_node_id_that_does_not_answer_is_not_found(node: FakeNode) -> None:
    with pytest.raises(DriverNotFound, match=r"fake:4: node 5 did not answer \(nodes: 1\)"):
        ThymioDirectDriver("thymio+tcp://fake?node=5", SocketTransport(node.client, "fake:4"),
                           node=5)
