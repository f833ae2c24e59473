"""An instant Aseba node for protocol unit tests and the bench: a fake, answering at once.

:class:`FakeNode` serves one end of a socketpair from a thread with the playground's layout
(variables and local events as asebaplayground 1.6.99 describes its Thymio) and a tiny VM that
runs the subset of bytecode robotctl's program uses, so a load is verified and the heartbeat
beats. It parses frames with its own few lines, independent of drivers.aseba.
"""

from __future__ import annotations

import select
import socket
import struct
import threading
import time

VARIABLES = [("_id", 1), ("event.source", 1), ("event.args", 32), ("_productId", 1),
             ("_fwversion", 2), ("button.backward", 1), ("button.left", 1),
             ("button.center", 1), ("button.forward", 1), ("button.right", 1),
             ("prox.horizontal", 7), ("prox.comm.rx", 1), ("prox.comm.tx", 1),
             ("prox.ground.ambiant", 2), ("prox.ground.reflected", 2), ("prox.ground.delta", 2),
             ("motor.left.target", 1), ("motor.right.target", 1), ("motor.left.speed", 1),
             ("motor.right.speed", 1), ("motor.left.pwm", 1), ("motor.right.pwm", 1),
             ("acc", 3), ("temperature", 1), ("rc5.address", 1), ("rc5.command", 1),
             ("mic.intensity", 1), ("mic.threshold", 1), ("timer.period", 2), ("sd.present", 1)]
EVENTS = ["button.backward", "button.left", "button.center", "button.forward", "button.right",
          "buttons", "prox", "prox.comm", "tap", "acc", "mic", "sound.finished", "temperature",
          "rc5", "motor", "timer0", "timer1"]
ADDRESS = {}
_a = 0
for _name, _size in VARIABLES:
    ADDRESS[_name] = _a
    _a += _size


def frame(type_: int, payload: bytes, source: int = 1) -> bytes:
    return struct.pack("<HHH", len(payload), source, type_) + payload


def text(s: str) -> bytes:
    return bytes([len(s)]) + s.encode()


class MiniVM:
    """Runs push/load/store/binary ops/conditional branches/stop, as vm.c does."""

    def __init__(self, size: int = 586) -> None:
        self.variables = [0] * size
        self.bytecode: list[int] = [0]

    def run(self, event: int) -> None:
        table = self.bytecode[0]
        for i in range(1, table, 2):
            if self.bytecode[i] == event:
                self._execute(self.bytecode[i + 1])
                return

    def _execute(self, pc: int) -> None:
        stack: list[int] = []
        v, code = self.variables, self.bytecode
        for _ in range(10000):
            word = code[pc]
            op, arg = word >> 12, word & 0x0FFF
            if op == 0:
                return
            if op == 1:
                stack.append(arg - 0x1000 if arg & 0x800 else arg)
                pc += 1
            elif op == 2:
                stack.append(struct.unpack("<h", struct.pack("<H", code[pc + 1]))[0])
                pc += 2
            elif op == 3:
                stack.append(v[arg])
                pc += 1
            elif op == 4:
                v[arg] = stack.pop()
                pc += 1
            elif op in (8, 0xA):
                b, a = stack.pop(), stack.pop()
                r = {2: a + b, 3: a - b, 6: a % b if b else 0, 0xA: int(a == b),
                     0xC: int(a > b)}[arg & 0xFF]
                if op == 8:
                    stack.append(r)
                    pc += 1
                else:
                    pc += 2 if r else code[pc + 1]
            else:
                raise ValueError(f"MiniVM: opcode {op:x} at {pc}")
        raise RuntimeError("MiniVM: runaway handler")


class FakeNode:
    """A node answering on one end of a socketpair (``client``: give it to the driver), or on
    ``sock``. It keeps every message it received (``received``) unless ``record`` is False."""

    def __init__(self, node_id: int = 1, sock: socket.socket | None = None) -> None:
        self.node_id = node_id
        self.vm = MiniVM()
        self.running = False
        self.received: list[tuple[int, tuple[int, ...]]] = []  # (type, words)
        if sock is None:
            self.client, self._sock = socket.socketpair()
        else:  # serve a socket made elsewhere (another process's fake)
            self.client, self._sock = None, sock  # type: ignore[assignment]
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-aseba", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stopping.set()
        self._thread.join(2)
        self._sock.close()

    def wait(self) -> None:
        """Serve until the other end closes."""
        self._thread.join()

    def _send(self, type_: int, payload: bytes) -> None:
        self._sock.sendall(frame(type_, payload, self.node_id))

    def _description(self) -> None:
        self._send(0x9000, text("thymio-II") + struct.pack("<7H", 5, 1534, 32, 586,
                                                           len(VARIABLES), len(EVENTS), 0))
        for name, size in VARIABLES:
            self._send(0x9001, struct.pack("<H", size) + text(name))
        for name in EVENTS:
            self._send(0x9002, text(name) + text(""))

    record = True

    def _handle(self, type_: int, words: tuple[int, ...]) -> None:
        if self.record:
            self.received.append((type_, words))
        vm = self.vm
        if type_ == 0xA011:
            self._send(0x900C, struct.pack("<H", 5))
        elif type_ == 0xA010 and words[0] == self.node_id:
            self._description()
        elif type_ == 0xA00B and words[0] == self.node_id:
            start, n = words[1], words[2]
            values = [x & 0xFFFF for x in vm.variables[start : start + n]]
            self._send(0x9005, struct.pack(f"<{n + 1}H", start, *values))
        elif type_ == 0xA00C and words[0] == self.node_id:
            start = words[1]
            for i, w in enumerate(words[2:]):
                vm.variables[start + i] = w - 0x10000 if w & 0x8000 else w
        elif type_ == 0xA001 and words[0] == self.node_id:
            start = words[1]
            vm.bytecode[start : start + len(words) - 2] = list(words[2:])
            self.running = False
        elif type_ == 0xA003 and words[0] == self.node_id:
            self.running = True
            vm.run(0xFFFF)
        elif type_ < 0x8000 and self.running:
            args = ADDRESS["event.args"]
            for i, w in enumerate(words):
                vm.variables[args + i] = w - 0x10000 if w & 0x8000 else w
            vm.run(type_)

    def _serve(self) -> None:
        buf = b""
        self._sock.settimeout(0.01)
        due = [0.0, 0.0]
        while not self._stopping.is_set():
            try:
                data = self._sock.recv(65536)
                if not data:
                    return
                buf += data
            except TimeoutError:
                pass
            except OSError:
                return
            while len(buf) >= 6:
                n, _, t = struct.unpack_from("<HHH", buf)
                if len(buf) < 6 + n:
                    break
                payload, buf = buf[6 : 6 + n], buf[6 + n :]
                self._handle(t, struct.unpack(f"<{n // 2}H", payload[: n // 2 * 2]))
            now = time.monotonic()
            for i, event in enumerate((0xFFEF, 0xFFEE)):
                period = self.vm.variables[ADDRESS["timer.period"] + i]
                if self.running and period > 0 and now >= due[i]:
                    due[i] = now + period / 1000
                    self.vm.run(event)


class SocketTransport:
    """drivers.aseba.Transport over a connected socket (the fake's ``client`` end)."""

    def __init__(self, sock: socket.socket, name: str = "fake") -> None:
        self.name = name
        self._sock = sock
        self._sock.settimeout(None)

    def read(self, timeout_s: float) -> bytes:
        if not select.select([self._sock], [], [], timeout_s)[0]:
            return b""
        data = self._sock.recv(65536)
        if not data:
            raise ConnectionResetError("closed")
        return data

    def write(self, data: bytes) -> None:
        self._sock.sendall(data)

    def close(self) -> None:
        self._sock.close()
