"""A small Aseba VM assembler and robotctl's on-robot dead-man program written with it.

No Python package compiles AESL, so the program the direct links load (``thymio+serial``,
``thymio+tcp``) is assembled here from the handful of instructions it needs. Encoding (the VM's
``vm.c``): an instruction's top 4 bits are its opcode, the low 12 its argument.

==================  ==========================  ============================================
mnemonic            words                       effect
==================  ==========================  ============================================
``stop``            ``0000``                    end of the event handler
``push.s v``        ``1000 | (v & 0xFFF)``      push v, -2048..2047
``push v``          ``2000, v``                 push any i16
``load a``          ``3000 | a``                push variables[a]
``store a``         ``4000 | a``                pop into variables[a]
``add/sub/mod``     ``8002 / 8003 / 8006``      pop b, pop a, push a op b
``if a OP b``       ``A000 | op, disp``         pop b, pop a; true: pc += 2, false: pc += disp
==================  ==========================  ============================================

(comparison ops: ``0A`` ==, ``0B`` !=, ``0C`` >, ``0D`` >=, ``0E`` <, ``0F`` <=.)

The bytecode starts with the event table ``[2n + 1, (event id, address) x n]``: ``init`` is
0xFFFF, local event ``i`` of the description is ``0xFFFE - i``, user events are 0..0x7FFF.

:func:`dead_man_program` mirrors ``thymio.aesl`` (the D-Bus driver's AESL program): same
``watchdog_ms`` semantics, same packed sensor array, same heartbeat.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from drivers.aseba import Description
from robotctl.errors import DriverProtocolError

INIT = 0xFFFF
OPS = {"<<": 0x0, ">>": 0x1, "+": 0x2, "-": 0x3, "*": 0x4, "/": 0x5, "%": 0x6,
       "==": 0xA, "!=": 0xB, ">": 0xC, ">=": 0xD, "<": 0xE, "<=": 0xF}
BEAT_MS = 50  # heartbeat period (timer1), ms, as thymio.aesl
WHEELS_EVENT = 0  # the user event id of robotctl.wheels(left, right)
# The packed block, relative to the user data start: one GET_VARIABLES reads it all.
PROX, GROUND, SPEED, ACC, BEAT, TOKEN, TICKS = 0, 7, 9, 11, 14, 15, 16
BLOCK_LENGTH = 17  # words
_SOURCES = (("prox.horizontal", 7), ("prox.ground.delta", 2), ("motor.left.speed", 1),
            ("motor.right.speed", 1), ("acc", 3), ("motor.left.target", 1),
            ("motor.right.target", 1), ("timer.period", 2), ("event.args", 2))


class Assembler:
    """Build one bytecode image: handlers added with :meth:`handler`, then :meth:`words`."""

    def __init__(self) -> None:
        self._handlers: list[tuple[int, list[int]]] = []
        self._code: list[int] = []

    # -- instructions (each appends to the handler being written) --------------------------------
    def push(self, value: int) -> None:
        if not -32768 <= value <= 32767:
            raise ValueError(f"push takes an i16, got {value}")
        if -2048 <= value <= 2047:
            self._code.append(0x1000 | (value & 0x0FFF))
        else:
            self._code += [0x2000, value & 0xFFFF]

    def load(self, address: int) -> None:
        self._code.append(0x3000 | _address(address))

    def store(self, address: int) -> None:
        self._code.append(0x4000 | _address(address))

    def op(self, symbol: str) -> None:
        """A binary operation on the two top values (``+``, ``-``, ``%``, ...)."""
        self._code.append(0x8000 | OPS[symbol])

    def stop(self) -> None:
        self._code.append(0x0000)

    def set(self, address: int, value: int) -> None:
        """``variables[address] = value``."""
        self.push(value)
        self.store(address)

    def copy(self, source: int, dest: int, length: int = 1) -> None:
        for i in range(length):
            self.load(source + i)
            self.store(dest + i)

    def if_(self, symbol: str, body: Callable[[], None]) -> None:
        """``if <top-1> symbol <top> then body end``: both values popped, ``body`` emits the
        instructions to run when the comparison holds."""
        if symbol not in ("==", "!=", ">", ">=", "<", "<="):
            raise ValueError(f"not a comparison: {symbol!r}")
        at = len(self._code)
        self._code += [0xA000 | OPS[symbol], 0]
        body()
        self._code[at + 1] = len(self._code) - at  # false: jump past the body

    def handler(self, event: int, body: Callable[[Assembler], None]) -> None:
        """Add the handler of ``event``: ``body(self)`` emits it, ``stop`` is appended."""
        self._code = []
        body(self)
        self.stop()
        self._handlers.append((event, self._code))

    def words(self) -> list[int]:
        """The bytecode image: the event table, then every handler."""
        table_size = 2 * len(self._handlers) + 1
        table, code = [table_size], []
        for event, words in self._handlers:
            table += [event, table_size + len(code)]
            code += words
        return table + code


def _address(address: int) -> int:
    if not 0 <= address <= 0x0FFF:
        raise ValueError(f"a variable address is 0..4095, got {address}")
    return address


@dataclass(frozen=True)
class Layout:
    """Where the program's variables live on one node (addresses from its description)."""

    targets: int  # motor.left.target (motor.right.target follows when ``adjacent``)
    right_target: int
    block: int  # the packed block (BLOCK_LENGTH words of user data)
    bytecode_size: int

    @property
    def adjacent(self) -> bool:
        return self.right_target == self.targets + 1


def tick_ms(watchdog_ms: int) -> int:
    """The countdown's tick, ms: a tenth of ``watchdog_ms``, at least 10 (as thymio.aesl)."""
    return max(10, round(watchdog_ms / 10))


def watchdog_ticks(watchdog_ms: int) -> int:
    """Silent ticks before the motors stop: 0.8 to 0.9 ``watchdog_ms`` after the last command."""
    return max(1, watchdog_ms // tick_ms(watchdog_ms) - 1)


def dead_man_program(desc: Description, watchdog_ms: int, token: int, where: str
                     ) -> tuple[list[int], Layout]:
    """The bytecode of robotctl's on-robot program for the node ``desc`` describes.

    * ``init`` zeroes the targets, sets the timers (``tick_ms``, BEAT_MS), fills the block
      and writes ``token`` into it last (the driver reads it back: the load worked);
    * user event WHEELS_EVENT ``(left, right)`` sets the motor targets and re-arms the
      countdown to ``watchdog_ticks``;
    * ``timer0`` counts down and zeroes the targets when it reaches 0;
    * ``timer1`` advances the heartbeat (``+1 mod 30000`` every BEAT_MS);
    * ``prox``, ``motor``, ``acc`` copy their sensors into the block, so that one
      GET_VARIABLES of BLOCK_LENGTH words reads every sensor, the beat and the token.

    Raises DriverProtocolError (naming ``where``) when the node lacks a variable or an event.
    """
    v = desc.variables
    absent = [name for name, size in _SOURCES if v.get(name, (0, 0))[1] < size]
    events = {}
    for name in ("timer0", "timer1", "prox", "motor", "acc"):
        try:
            events[name] = desc.local_event_id(name)
        except KeyError:
            absent.append(f"event {name}")
    if absent:
        raise DriverProtocolError(
            f"{where}: node {desc.name!r} is not a Thymio II: it lacks {', '.join(absent)}"
        )
    block = desc.user_start
    if block + BLOCK_LENGTH > desc.variables_size:
        raise DriverProtocolError(f"{where}: node {desc.name!r} has no room for the program's "
                                  f"{BLOCK_LENGTH} words of variables")
    left, right = v["motor.left.target"][0], v["motor.right.target"][0]
    timer, args = v["timer.period"][0], v["event.args"][0]
    a = Assembler()

    def stop_motors(a: Assembler) -> None:
        a.set(left, 0)
        a.set(right, 0)

    def init(a: Assembler) -> None:
        stop_motors(a)
        a.set(timer, tick_ms(watchdog_ms))
        a.set(timer + 1, BEAT_MS)
        prox(a)  # the sensors now, not at their events' next turn (prox: 10 Hz)
        motor(a)
        acc(a)
        a.set(block + BEAT, 0)
        a.set(block + TICKS, 0)
        a.set(block + TOKEN, token)

    def wheels(a: Assembler) -> None:
        a.copy(args, left)
        a.copy(args + 1, right)
        a.set(block + TICKS, watchdog_ticks(watchdog_ms))

    def countdown(a: Assembler) -> None:
        def tick() -> None:
            a.load(block + TICKS)
            a.push(1)
            a.op("-")
            a.store(block + TICKS)
            a.load(block + TICKS)
            a.push(0)
            a.if_("==", lambda: stop_motors(a))
        a.load(block + TICKS)
        a.push(0)
        a.if_(">", tick)

    def beat(a: Assembler) -> None:
        a.load(block + BEAT)
        a.push(1)
        a.op("+")
        a.push(30000)
        a.op("%")
        a.store(block + BEAT)

    def prox(a: Assembler) -> None:
        a.copy(v["prox.horizontal"][0], block + PROX, 7)
        a.copy(v["prox.ground.delta"][0], block + GROUND, 2)

    def motor(a: Assembler) -> None:
        a.copy(v["motor.left.speed"][0], block + SPEED)
        a.copy(v["motor.right.speed"][0], block + SPEED + 1)

    def acc(a: Assembler) -> None:
        a.copy(v["acc"][0], block + ACC, 3)

    a.handler(INIT, init)
    a.handler(WHEELS_EVENT, wheels)
    a.handler(events["timer0"], countdown)
    a.handler(events["timer1"], beat)
    a.handler(events["prox"], prox)
    a.handler(events["motor"], motor)
    a.handler(events["acc"], acc)
    words = a.words()
    if len(words) > desc.bytecode_size:
        raise DriverProtocolError(f"{where}: the program ({len(words)} words) does not fit the "
                                  f"node's {desc.bytecode_size} words of bytecode")
    return words, Layout(left, right, block, desc.bytecode_size)
