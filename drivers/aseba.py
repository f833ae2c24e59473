"""The Aseba wire protocol, independent of the transport that carries it.

A message is ``len:u16 source:u16 type:u16 payload[len]``, little-endian; ``len`` counts payload
bytes (at most :data:`MAX_PAYLOAD`). Commands to a node carry its id as the first payload word.
See ``docs/thymio-aseba.md`` in the shared docs for the message table.

* :func:`encode` / :class:`FrameReader`: framing. The wire has no sync marker or checksum, so the
  reader judges each header (a bounded length, a type the host can receive, a payload that
  parses for that type) and drops one byte at a time until a frame is plausible again; a frame
  whose tail has not arrived ``stale_s`` after the last bytes (a short read) is dropped with
  all that is held, since the next frame starts after the silence.
* :class:`Description`: a node's description (named variables -> addresses, local events,
  protocol version, sizes), assembled from the messages in any order, fragments included.
* :class:`AsebaLink`: a client over a :class:`Transport`: a reader thread dispatches replies to
  the requests waiting for them (VARIABLES matched to GET_VARIABLES by start and length, first in
  first out), requests and writes are chunked to <= :data:`MAX_CHUNK` words, faults (9006, 9007,
  9009) become :class:`NodeFault` and a transport that fails ends every wait with
  :class:`~robotctl.errors.DriverDisconnected` naming the link.

Every error message names the link (a port path or ``host:port``).
"""

from __future__ import annotations

import concurrent.futures
import logging
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

from robotctl.errors import DriverDisconnected, DriverError, DriverProtocolError, DriverTimeout

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 5  # what we announce; nodes answer with their own
MAX_PAYLOAD = 516  # bytes
MAX_CHUNK = 47  # words per GET/SET_VARIABLES (the firmware cuts replies into chunks of 47)
HOST_ID = 0  # our source id

# Messages from a node.
DESCRIPTION = 0x9000
NAMED_VARIABLE = 0x9001
LOCAL_EVENT = 0x9002
NATIVE_FUNCTION = 0x9003
DISCONNECTED = 0x9004
VARIABLES = 0x9005
ARRAY_ACCESS_OUT_OF_BOUNDS = 0x9006
DIVISION_BY_ZERO = 0x9007
EVENT_EXECUTION_KILLED = 0x9008
NODE_SPECIFIC_ERROR = 0x9009
EXECUTION_STATE_CHANGED = 0x900A
BREAKPOINT_SET_RESULT = 0x900B
NODE_PRESENT = 0x900C
DEVICE_INFO = 0x900D
CHANGED_VARIABLES = 0x900E
# Commands to a node.
GET_DESCRIPTION = 0xA000
SET_BYTECODE = 0xA001
RESET = 0xA002
RUN = 0xA003
PAUSE = 0xA004
STEP = 0xA005
STOP = 0xA006
GET_EXECUTION_STATE = 0xA007
GET_VARIABLES = 0xA00B
SET_VARIABLES = 0xA00C
GET_NODE_DESCRIPTION = 0xA010
LIST_NODES = 0xA011
GET_NODE_DESCRIPTION_FRAGMENT = 0xA015

FAULTS = {
    ARRAY_ACCESS_OUT_OF_BOUNDS: "array access out of bounds",
    DIVISION_BY_ZERO: "division by zero",
    NODE_SPECIFIC_ERROR: "node-specific error",
}
_HEADER = struct.Struct("<HHH")
_Reply = concurrent.futures.Future[tuple[int, ...]]
_FROM_NODE = frozenset(range(DESCRIPTION, CHANGED_VARIABLES + 1))
_COMMANDS = frozenset(range(GET_DESCRIPTION, 0xA100))  # another host's, seen on a shared bus


class NodeFault(DriverError):
    """The node's VM halted on a fault (array access, division by zero...); names node, link."""


class Message(NamedTuple):
    """One Aseba message: who sent it, its type and its raw payload bytes."""

    source: int
    type: int
    payload: bytes

    def words(self, signed: bool = False) -> tuple[int, ...]:
        """The payload as 16-bit words (a trailing odd byte is ignored)."""
        n = len(self.payload) // 2
        return struct.unpack_from(f"<{n}{'h' if signed else 'H'}", self.payload)


def encode(type_: int, words: Sequence[int] = (), source: int = HOST_ID) -> bytes:
    """One frame of ``type_`` whose payload is ``words`` (each taken modulo 2**16)."""
    if len(words) * 2 > MAX_PAYLOAD:
        raise ValueError(f"an Aseba payload is at most {MAX_PAYLOAD // 2} words, got {len(words)}")
    payload = struct.pack(f"<{len(words)}H", *(w & 0xFFFF for w in words))
    return _HEADER.pack(len(payload), source, type_) + payload


def _string(payload: bytes, at: int) -> tuple[str, int] | None:
    """The u8-length-prefixed string at ``at`` and the offset after it; None if it overflows."""
    if at >= len(payload) or at + 1 + payload[at] > len(payload):
        return None
    end = at + 1 + payload[at]
    return payload[at + 1 : end].decode("utf-8", "replace"), end


def _parses(type_: int, payload: bytes) -> bool:
    """Whether ``payload`` has the shape a message of ``type_`` has (the resync judge)."""
    n = len(payload)
    if type_ < 0x8000:  # a user event: at most 32 arguments
        return n % 2 == 0 and n <= 64
    if type_ in _COMMANDS:
        return n % 2 == 0 and n >= 2
    if type_ not in _FROM_NODE:
        return False
    if type_ == NODE_PRESENT:
        return n % 2 == 0 and 2 <= n <= 16
    if type_ == VARIABLES:
        return n % 2 == 0 and 4 <= n <= 2 + 2 * (MAX_PAYLOAD // 2 - 1)
    if type_ == DESCRIPTION:
        name = _string(payload, 0)
        return name is not None and n == name[1] + 14
    if type_ == NAMED_VARIABLE:
        name = _string(payload, 2)
        return name is not None and name[1] == n
    if type_ == LOCAL_EVENT:
        name = _string(payload, 0)
        doc = None if name is None else _string(payload, name[1])
        return doc is not None and doc[1] == n
    if type_ == NATIVE_FUNCTION:
        name = _string(payload, 0)
        return name is not None and _string(payload, name[1]) is not None
    if type_ in (ARRAY_ACCESS_OUT_OF_BOUNDS, EXECUTION_STATE_CHANGED):
        return n == 4
    if type_ in (DIVISION_BY_ZERO, EVENT_EXECUTION_KILLED):
        return n == 2
    if type_ == NODE_SPECIFIC_ERROR:
        return n >= 3 and n == 3 + payload[2]
    return n <= MAX_PAYLOAD


class FrameReader:
    """Bytes in, whole plausible messages out; resynchronises after garbage or a short read.

    Args:
        stale_s: bytes held for a frame whose tail has not come this long after they arrived
            are dropped (a short read), s.
        accept: an extra judge of a header, ``accept(source, type)``, e.g. known node ids only.
    """

    def __init__(self, stale_s: float = 0.2,
                 accept: Callable[[int, int], bool] | None = None) -> None:
        self.stale_s = stale_s
        self.accept = accept
        self.dropped = 0  # bytes discarded while resynchronising
        self._buf = bytearray()
        self._waiting_since: float | None = None  # when bytes held last arrived

    def feed(self, data: bytes, now: float | None = None) -> list[Message]:
        """Add ``data`` (possibly empty, to let a stale partial frame expire) and return every
        message now complete. ``now`` is ``time.monotonic()`` unless given."""
        now = time.monotonic() if now is None else now
        buf = self._buf
        out: list[Message] = []
        if buf and self._waiting_since is not None and now - self._waiting_since > self.stale_s:
            # a short read: the frame waiting for its tail will not get it; what is held
            # arrived before the silence, so it is scanned as it is (whole frames in it kept)
            out += self._scan(final=True)
            self.dropped += len(buf)
            buf.clear()
        buf += data
        out += self._scan(final=False)
        if not buf:
            self._waiting_since = None
        elif self._waiting_since is None or data:
            self._waiting_since = now  # held bytes wait for the rest since the last arrival
        return out

    def _scan(self, final: bool) -> list[Message]:
        buf = self._buf
        out: list[Message] = []
        while len(buf) >= 6:
            length, source, type_ = _HEADER.unpack_from(buf)
            if length > MAX_PAYLOAD or not (
                type_ < 0x8000 or type_ in _FROM_NODE or type_ in _COMMANDS
            ) or (self.accept is not None and not self.accept(source, type_)):
                self._drop()
                continue
            if len(buf) < 6 + length:
                if final:
                    self._drop()
                    continue
                break
            payload = bytes(buf[6 : 6 + length])
            if not _parses(type_, payload):
                self._drop()
                continue
            del buf[: 6 + length]
            out.append(Message(source, type_, payload))
        return out

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def _drop(self) -> None:
        del self._buf[:1]
        self.dropped += 1


@dataclass
class Description:
    """A node's description: what its 9000 head announces and the items that followed.

    Attributes:
        name: node name, e.g. ``thymio-II``.
        protocol: the node's protocol version.
        bytecode_size, stack_size, variables_size: VM sizes, words.
        variables: named variable -> (address, size) in words; the address is the sum of the
            sizes of the variables before it.
        local_events: local event names in order; event ``i`` has id ``0xFFFE - i``.
        user_start: the first address after the named variables (user data), words.
    """

    name: str = ""
    protocol: int = 0
    bytecode_size: int = 0
    stack_size: int = 0
    variables_size: int = 0
    counts: tuple[int, int, int] = (0, 0, 0)  # named variables, local events, natives
    items: dict[int, Message] = field(default_factory=dict)  # fragment index -> message
    _kinds: list[Message] = field(default_factory=list)

    @property
    def has_head(self) -> bool:
        return bool(self.counts != (0, 0, 0) or self.name)

    def missing(self) -> list[int]:
        """Fragment indices not received yet (variables, then local events, then natives)."""
        return [i for i in range(sum(self.counts)) if i not in self.items]

    @property
    def complete(self) -> bool:
        return self.has_head and not self.missing()

    def add(self, msg: Message) -> None:
        """Take one description message; items arrive in fragment order after the head, so a
        message fills the first free slot of its kind (its index is implied by the order)."""
        if msg.type == DESCRIPTION:
            name, at = _string(msg.payload, 0) or ("", 0)
            proto, bc, st, var, nv, ne, nn = struct.unpack_from("<7H", msg.payload, at)
            self.name, self.protocol = name, proto
            self.bytecode_size, self.stack_size, self.variables_size = bc, st, var
            self.counts = (nv, ne, nn)
            return
        nv, ne, nn = self.counts
        lo, hi = {NAMED_VARIABLE: (0, nv), LOCAL_EVENT: (nv, nv + ne),
                  NATIVE_FUNCTION: (nv + ne, nv + ne + nn)}[msg.type]
        for i in range(lo, hi):
            if i not in self.items:
                self.items[i] = msg
                return

    @property
    def variables(self) -> dict[str, tuple[int, int]]:
        out: dict[str, tuple[int, int]] = {}
        address = 0
        for i in range(self.counts[0]):
            msg = self.items.get(i)
            if msg is None:
                break
            size = struct.unpack_from("<H", msg.payload)[0]
            name = (_string(msg.payload, 2) or ("", 0))[0]
            out[name] = (address, size)
            address += size
        return out

    @property
    def local_events(self) -> list[str]:
        nv, ne, _ = self.counts
        return [(_string(self.items[i].payload, 0) or ("", 0))[0]
                for i in range(nv, nv + ne) if i in self.items]

    @property
    def user_start(self) -> int:
        return sum(size for _, size in self.variables.values())

    def local_event_id(self, name: str) -> int:
        """The event id of local event ``name`` (``0xFFFE - index``); KeyError if absent."""
        events = self.local_events
        if name not in events:
            raise KeyError(name)
        return 0xFFFE - events.index(name)


class Transport(Protocol):
    """A byte pipe to one Aseba network (a serial port, a TCP connection, a socketpair).

    ``read`` returns what arrived within ``timeout_s`` (b"" if nothing) and raises OSError when
    the link is gone; ``write`` sends everything or raises OSError. ``name`` is the port path or
    ``host:port``, used in every message.
    """

    name: str

    def read(self, timeout_s: float) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class AsebaLink:
    """A client of one Aseba network over ``transport``; see the module docstring.

    Args:
        transport: the byte pipe; closed by :meth:`close`.
        on_message: called on the reader thread with every message not consumed as a reply
            (user events, execution state changes), optional.
        on_fault: called on the reader thread with a NodeFault when a node reports one.
    """

    def __init__(self, transport: Transport, *,
                 on_message: Callable[[Message], None] | None = None,
                 on_fault: Callable[[NodeFault], None] | None = None) -> None:
        self.transport = transport
        self.name = transport.name
        self.on_message = on_message
        self.on_fault = on_fault
        self.nodes: dict[int, int] = {}  # node id -> protocol version, from NODE_PRESENT
        self.node_filter: set[int] | None = None  # once set, frames from other sources are noise
        self.reader = FrameReader(accept=self._accept)
        self.lost: DriverDisconnected | None = None
        self.received = 0  # messages
        self._write_lock = threading.Lock()
        self._lock = threading.Lock()  # the tables below
        self._waiting: dict[tuple[int, int, int], deque[_Reply]] = {}
        self._descriptions: dict[int, Description] = {}
        self._described = threading.Condition(self._lock)
        self._present = threading.Condition(self._lock)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"aseba {self.name}", daemon=True)
        self._thread.start()

    # -- sending ---------------------------------------------------------------------------------
    def send(self, type_: int, words: Sequence[int] = ()) -> None:
        """Send one message; DriverDisconnected if the link is gone."""
        self._check()
        frame = encode(type_, words)
        try:
            with self._write_lock:
                self.transport.write(frame)
        except OSError as e:
            # the same words as a failed read: whichever end notices first, one message
            raise self._lose(f"link lost (unplugged, or the other end closed?): {e}") from e

    def emit(self, event: int, args: Sequence[int] = ()) -> None:
        """Send user event ``event`` (0..0x7FFF) with i16 ``args``."""
        self.send(event, list(args))

    def set_variables(self, node: int, start: int, values: Sequence[int]) -> None:
        """Write ``values`` from address ``start`` on ``node``, in chunks of <= MAX_CHUNK words
        (no acknowledgement exists)."""
        for at in range(0, len(values), MAX_CHUNK):
            self.send(SET_VARIABLES, [node, start + at, *values[at : at + MAX_CHUNK]])

    def set_bytecode(self, node: int, words: Sequence[int], chunk: int = 64) -> None:
        """Copy a program into ``node``'s bytecode memory (the VM resets, halted: RUN starts it)."""
        for at in range(0, len(words), chunk):
            self.send(SET_BYTECODE, [node, at, *words[at : at + chunk]])

    def request_variables(self, node: int, start: int, length: int
                          ) -> concurrent.futures.Future[tuple[int, ...]]:
        """Send one GET_VARIABLES of <= MAX_CHUNK words; a Future of the i16 values."""
        if not 1 <= length <= MAX_CHUNK:
            raise ValueError(f"one GET_VARIABLES reads 1..{MAX_CHUNK} words, got {length}")
        future: concurrent.futures.Future[tuple[int, ...]] = concurrent.futures.Future()
        key = (node, start, length)
        with self._lock:
            self._waiting.setdefault(key, deque()).append(future)
        try:
            self.send(GET_VARIABLES, [node, start, length])
        except DriverError:
            self._forget(key, future)
            raise
        return future

    def get_variables(self, node: int, start: int, length: int, *, timeout_s: float,
                      retry_s: float = 0.12) -> tuple[int, ...]:
        """Read ``length`` words from ``start``: chunks of <= MAX_CHUNK sent back to back, each
        sent again when unanswered for ``retry_s`` (a lost reply); DriverTimeout after
        ``timeout_s`` s."""
        deadline = time.monotonic() + timeout_s
        chunks = [(s, min(MAX_CHUNK, start + length - s))
                  for s in range(start, start + length, MAX_CHUNK)]
        values: dict[int, tuple[int, ...]] = {}
        attempts = 0
        while len(values) < len(chunks):
            attempts += 1
            sent = [(s, n, self.request_variables(node, s, n)) for s, n in chunks
                    if s not in values]
            wait_until = min(deadline, time.monotonic() + retry_s)
            for s, n, future in sent:
                try:
                    values[s] = future.result(max(0.0, wait_until - time.monotonic()))
                except concurrent.futures.TimeoutError:
                    self._forget((node, s, n), future)
            if len(values) < len(chunks) and time.monotonic() >= deadline:
                raise DriverTimeout(
                    f"{self.name}: node {node}: no reply to GET_VARIABLES {start}+{length} "
                    f"within {timeout_s:g} s ({attempts} attempts)"
                )
        return tuple(v for s, _ in chunks for v in values[s])

    # -- discovery -------------------------------------------------------------------------------
    def list_nodes(self, timeout_s: float, *, every_s: float = 1.0, settle_s: float = 0.1
                   ) -> dict[int, int]:
        """LIST_NODES every ``every_s`` until a node answers, then ``settle_s`` more for the
        others; {node id: protocol}; an empty dict if none answered within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.send(LIST_NODES, [PROTOCOL_VERSION])
            asked = time.monotonic()
            with self._present:
                self._present.wait_for(lambda: self.nodes or self.lost is not None,
                                       max(0.0, min(deadline, asked + every_s) - asked))
                self._check()
                if self.nodes:
                    self._present.wait_for(lambda: self.lost is not None, settle_s)
                    return dict(self.nodes)
            if time.monotonic() >= deadline:
                return {}

    def describe(self, node: int, timeout_s: float) -> Description:
        """The description of ``node``: GET_NODE_DESCRIPTION, then (protocol >= 8) one
        GET_NODE_DESCRIPTION_FRAGMENT per item that did not arrive, or the whole again."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            self._descriptions[node] = Description()
        self.send(GET_NODE_DESCRIPTION, [node, PROTOCOL_VERSION])
        while True:
            with self._described:
                desc = self._descriptions[node]
                self._described.wait_for(lambda d=desc: d.complete or self.lost is not None,
                                         max(0.0, min(deadline, time.monotonic() + 0.5)
                                             - time.monotonic()))
                self._check()
                if desc.complete:
                    del self._descriptions[node]
                    return desc
            if time.monotonic() >= deadline:
                raise DriverTimeout(
                    f"{self.name}: node {node}: incomplete description within {timeout_s:g} s "
                    f"(head {'received' if desc.has_head else 'missing'}, "
                    f"{len(desc.missing())} items missing)"
                )
            if desc.has_head and desc.protocol >= 8:
                for index in desc.missing():
                    self.send(GET_NODE_DESCRIPTION_FRAGMENT, [node, PROTOCOL_VERSION, index])
            else:
                with self._lock:
                    self._descriptions[node] = Description()
                self.send(GET_NODE_DESCRIPTION, [node, PROTOCOL_VERSION])

    # -- life ------------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the reader and close the transport. Safe to call twice."""
        self._stopping.set()
        if self._thread is not threading.current_thread():
            self._thread.join(2.0)
        try:
            self.transport.close()
        except OSError as e:
            log.debug("%s: error while closing: %s", self.name, e)
        if self.lost is None:
            self._lose("closed", log_it=False)

    # -- the reader thread ------------------------------------------------------------------------
    def _accept(self, source: int, type_: int) -> bool:
        return self.node_filter is None or source in self.node_filter or type_ in _COMMANDS

    def _serve(self) -> None:
        reader, transport = self.reader, self.transport
        while not self._stopping.is_set():
            try:
                data = transport.read(0.05)
            except OSError as e:
                if not self._stopping.is_set():
                    self._lose(f"link lost (unplugged, or the other end closed?): {e}")
                return
            for msg in reader.feed(data):
                self.received += 1
                try:
                    self._dispatch(msg)
                except Exception:  # a bug in a callback must not kill the reader
                    log.exception("%s: error handling %s", self.name, msg)

    def _dispatch(self, msg: Message) -> None:
        t = msg.type
        if t == VARIABLES:
            words = msg.words(signed=True)
            key = (msg.source, words[0] & 0xFFFF, len(words) - 1)
            future = None
            with self._lock:
                queue = self._waiting.get(key)
                while queue and (future is None or future.done()):
                    future = queue.popleft()  # skipping the ones given up (cancelled)
                if queue is not None and not queue:
                    del self._waiting[key]
            if future is not None and not future.done():
                future.set_result(words[1:])
            return  # unsolicited (another client's, or answered twice): ignored
        if t == NODE_PRESENT:
            with self._present:
                self.nodes[msg.source] = msg.words()[0]
                self._present.notify_all()
            return
        if t in (DESCRIPTION, NAMED_VARIABLE, LOCAL_EVENT, NATIVE_FUNCTION):
            with self._described:
                desc = self._descriptions.get(msg.source)
                if desc is not None and (t == DESCRIPTION or desc.has_head):
                    desc.add(msg)
                    self._described.notify_all()
            return
        if t in FAULTS:
            fault = self._fault(msg)
            log.warning("%s", fault)
            if self.on_fault is not None:
                self.on_fault(fault)
            return
        if self.on_message is not None:
            self.on_message(msg)

    def _fault(self, msg: Message) -> NodeFault:
        words = msg.words()
        detail = f"at pc {words[0]}" if words else ""
        if msg.type == ARRAY_ACCESS_OUT_OF_BOUNDS and len(words) > 1:
            detail += f", index {words[1]}"
        if msg.type == NODE_SPECIFIC_ERROR:
            detail += f": {(_string(msg.payload, 2) or ('', 0))[0]}"
        return NodeFault(f"{self.name}: node {msg.source}: its program halted on a fault: "
                         f"{FAULTS[msg.type]} {detail}".rstrip())

    def _forget(self, key: tuple[int, int, int], future: concurrent.futures.Future) -> None:
        with self._lock:
            queue = self._waiting.get(key)
            if queue is not None and future in queue:
                queue.remove(future)
                if not queue:
                    del self._waiting[key]

    def fail_waiting(self, error: DriverError) -> None:
        """End every wait for a reply with ``error`` (a dead node, a fault)."""
        with self._lock:
            waiting, self._waiting = self._waiting, {}
        for queue in waiting.values():
            for future in queue:
                if not future.done():
                    future.set_exception(error)

    def _lose(self, why: str, log_it: bool = True) -> DriverDisconnected:
        if self.lost is None:
            self.lost = DriverDisconnected(f"{self.name}: {why}")
            if log_it:
                log.info("%s", self.lost)
        with self._lock:
            self._described.notify_all()
            self._present.notify_all()
        self.fail_waiting(self.lost)
        return self.lost

    def _check(self) -> None:
        if self.lost is not None:
            raise DriverDisconnected(str(self.lost))


def check_reply(values: Sequence[int], length: int, what: str) -> None:
    """Raise DriverProtocolError unless ``values`` has ``length`` words."""
    if len(values) != length:
        raise DriverProtocolError(f"{what}: {len(values)} words, expected {length}")
